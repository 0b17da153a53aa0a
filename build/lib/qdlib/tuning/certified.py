"""Targets on what the device does: a trial judged on its effective model.

A study whose :attr:`~qdlib.tuning.loss.Targets.model` is ``"effective"`` aims its ``t`` and
``U`` targets at the one-band model fitted to the device's many-body levels
(:mod:`qdlib.hubbard.certificate`), not at the single-particle model the search runs on. The
single-particle pipeline still drives the search: a trial whose single-particle ``|t|`` on
every targeted bond (and ``U`` on every dot, with a ``U`` target) lies within a factor
:attr:`Certifier.band` of its target is certified, and its :class:`~qdlib.tuning.loss.
Evaluation` then carries the effective ``t``, ``U`` and ``J``; the others keep their
single-particle values. So every trial the study can count as on target is certified (the
band is wider than any tolerance), and a trial far away costs no CI. Everything is a
function of the trial's point: a resumed study evaluates the same way.

Newton steps (:mod:`qdlib.tuning.refine`) take the certified residual of their base trial
and the Jacobian of the uncertified probe: the card's Jacobian. The residuals are logarithms
(``ln(t/t~)``), and ``ln t_eff - ln t_card`` varies slowly with the gates, so the card's
log-Jacobian is the effective one's to that variation and the steps converge as before, at the
cost of one CI a step instead of one a probe (an array's CI costs seconds).

A certified trial where no one-band model holds (an orbital excitation among the spin levels
or below the charge gap, :func:`qdlib.hubbard.effective.one_band_verdict`) is not accepted:
its ``invalid_reason`` names the level, and no such trial is ever a hit.

``J`` of a certified trial: for two dots the device's own singlet-triplet splitting; for
larger arrays the singlet-triplet splitting of each bond's two-site effective model (its
``e``, ``t``, ``U``, ``V`` and ``X``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import xarray as xr

from qdlib.hubbard.certificate import Certificate, ManyBodySettings, certify
from qdlib.hubbard.lattice_model import extended_hubbard
from qdlib.hubbard.manybody import spin_gap_meV
from qdlib.hubbard.model import HubbardParameters
from qdlib.material import Material
from qdlib.tuning.loss import Evaluation, Targets

__all__ = ["DEFAULT_BAND", "Certifier"]

DEFAULT_BAND = 2.0
"""Certify a trial whose single-particle values lie within this factor of the targets."""


@dataclass(frozen=True)
class Certifier:
    """Certifies the trials near a study's targets (module docstring).

    Attributes
    ----------
    settings
        The many-body certificate's settings.
    targets
        The study's targets (on the effective model).
    band
        Factor around the targets within which a trial is certified, > 1.
    """

    settings: ManyBodySettings
    targets: Targets
    band: float = DEFAULT_BAND

    def __post_init__(self) -> None:
        if not self.band > 1:
            raise ValueError(f"band must be > 1, got {self.band!r}")
        if self.targets.model != "effective":
            raise ValueError("a Certifier serves targets on the effective model")

    def near(self, t_meV: np.ndarray, U_meV: np.ndarray) -> bool:
        """Every targeted ``|t|`` (and ``U``, with a ``U`` target) within the band."""
        aimed = np.isfinite(self.targets.t_meV)
        ratios = [np.abs(np.asarray(t_meV, dtype=float))[aimed] / self.targets.t_meV[aimed]]
        if self.targets.U_meV is not None:
            ratios.append(np.asarray(U_meV, dtype=float) / self.targets.U_meV)
        r = np.concatenate(ratios)
        return bool(np.all((r > 1 / self.band) & (r < self.band)))

    def evaluation(
        self,
        ev: Evaluation,
        potential: xr.DataArray,
        params: HubbardParameters,
        bonds: tuple[np.ndarray, np.ndarray],
        *,
        material: Material,
        fd_order: int,
        invalid_decision: float,
    ) -> Evaluation:
        """``ev`` (accepted, single-particle) certified if :meth:`near`, else as it is.

        ``bonds`` are the index arrays of ``ev``'s bonds; ``invalid_decision`` the decision a
        trial with no one-band model gets (the SVM's own for a two-dot window; a negative
        margin for a lattice, whose decision is its validity)."""
        if not (ev.accepted and self.near(ev.t_meV, ev.U_meV)):
            return ev
        cert = certify(potential, params, material=material, fd_order=fd_order,
                       settings=self.settings)
        if not cert.one_band.holds:
            return Evaluation(
                accepted=False,
                decision=invalid_decision,
                invalid_reason=f"no one-band model: {cert.one_band.reason}",
                projection_weight=ev.projection_weight,
                voltages_V=ev.voltages_V,
                certified=True,
            )
        model = cert.effective.model
        return replace(ev, t_meV=model.t_meV[bonds], U_meV=model.U_meV,
                       J_meV=_exchange(cert, bonds), certified=True)


def _exchange(cert: Certificate, bonds: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    if cert.n_sites == 2:
        return np.array([spin_gap_meV(cert.device)])
    model = cert.effective.model
    J = []
    for i, j in zip(*bonds, strict=True):
        pair = np.ix_([i, j], [i, j])
        two = extended_hubbard(model.h_meV[pair], model.U_meV[[i, j]], model.V_meV[pair],
                               model.X_meV[pair])
        J.append(spin_gap_meV(two.levels(2)))
    return np.array(J)
