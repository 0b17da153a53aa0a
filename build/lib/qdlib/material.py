"""Material constants and the effective atomic units the quantum solvers work in.

With effective mass ``m* = effective_mass * m_e`` and relative permittivity ``eps_r``:

- effective Bohr radius ``a_B* = eps_r / m* x 0.0529177 nm``,
- effective Rydberg ``Ry* = 13.6057 eV x m* / eps_r^2``.

In these units the single-particle Hamiltonian is ``H = -nabla^2 + V / Ry*``, the Coulomb
energy between two carriers is ``2 / r`` and a 2D oscillator of energy ``hbar w = W Ry*``
has length ``l = sqrt(2 / W) a_B*``. For the default ``m* = 0.06``, ``eps_r = 16``:
``a_B* = 14.111 nm`` and ``Ry* = 3.1888 meV``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

BOHR_RADIUS_NM = 0.0529177210544  # CODATA 2022
RYDBERG_MEV = 13605.693122990  # CODATA 2022

Carrier = Literal["electron", "hole"]


@dataclass(frozen=True)
class Material:
    """Effective-mass material of the 2DEG.

    Parameters
    ----------
    effective_mass
        ``m* / m_e`` (dimensionless), > 0.
    eps_r
        Relative permittivity used for the carrier-carrier Coulomb interaction, > 0.
    carrier
        ``"electron"`` (charge ``-e``) or ``"hole"`` (charge ``+e``). It fixes the sign of
        the potential energy ``V = q phi``.
    """

    effective_mass: float = 0.06
    eps_r: float = 16.0
    carrier: Carrier = "electron"

    def __post_init__(self) -> None:
        if not self.effective_mass > 0:
            raise ValueError(f"effective_mass must be > 0, got {self.effective_mass!r}")
        if not self.eps_r > 0:
            raise ValueError(f"eps_r must be > 0, got {self.eps_r!r}")
        if self.carrier not in ("electron", "hole"):
            raise ValueError(f"carrier must be 'electron' or 'hole', got {self.carrier!r}")

    @property
    def bohr_radius_nm(self) -> float:
        """Effective Bohr radius ``a_B*`` in nm."""
        return self.eps_r / self.effective_mass * BOHR_RADIUS_NM

    @property
    def rydberg_meV(self) -> float:
        """Effective Rydberg ``Ry*`` in meV."""
        return RYDBERG_MEV * self.effective_mass / self.eps_r**2

    @property
    def charge_sign(self) -> int:
        """Sign of the carrier charge in units of ``e``: -1 for electrons, +1 for holes."""
        return -1 if self.carrier == "electron" else 1

    @classmethod
    def from_config(cls, cfg: dict) -> Material:
        """Build from the ``material`` block of the configuration."""
        return cls(
            effective_mass=float(cfg.get("effective_mass", 0.06)),
            eps_r=float(cfg.get("eps_r", 16.0)),
            carrier=cfg.get("carrier", "electron"),
        )
