"""The simulator card of a pick: the Hubbard model a device tuned there simulates, and how to
steer it (the virtual-gate matrix).

For the picked voltages and pitch(es) of a study or chain (or of an array on its lattice: ``t``
on the given ``bonds``, the design as drawn), :func:`simulator_card` recomputes the model once
more and collects what a user of the simulator needs: the gate voltages, ``e_i``,
``t`` per bond, ``U_i``, the exchange ``J`` of each pair by exact diagonalisation of its two-site
model (:mod:`qdlib.hubbard.exchange`), ``hbar w`` and the projection weight per dot, the detuning,
the lowest ``2N + 2`` single-particle levels of the grid Hamiltonian (does the ``N``-site model
hold: are levels ``N+1...`` well above the ``N`` lowest?), and the Jacobian of the model
parameters in the tuned gate voltages (:func:`virtual_gate_matrix`).

Jacobian. ``d e_i / d V_g`` are the first-order lever arms ``<w_i| q phi_g |w_i>``
(:func:`qdlib.hubbard.levels.onsite_levels`); ``d t_ij / d V_g`` and ``d U_i / d V_g`` are central
differences of the full pipeline with a step of ``step_V`` (one-sided at the edge of the
voltage box or of the region with a valid model, NaN where neither neighbour has one), ``U``
from the deterministic Fourier
quadrature (a vegas estimate's noise, ~0.3 % of ``U``, would swamp a millivolt difference).
Inverting its plunger-barrier block gives the virtual gates that move one parameter at a time.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr

from qdlib import io
from qdlib.electrostatics.pitch import realisation
from qdlib.hubbard.certificate import MAX_SITES, Certificate, ManyBodySettings, certify
from qdlib.hubbard.model import HubbardParameters
from qdlib.hubbard.screening import DeviceElectrostatics
from qdlib.io import Variable
from qdlib.states.labels import chain_bonds
from qdlib.states.lcho import WellError
from qdlib.states.schrodinger import solve_states
from qdlib.tuning.loss import Targets
from qdlib.tuning.many_body_card import many_body_card, many_body_dataset
from qdlib.tuning.physics import DotArray

__all__ = ["DEFAULT_STEP_V", "card_dataset", "parameter_names", "simulator_card",
           "virtual_gate_matrix"]

DEFAULT_STEP_V = 1e-3
"""Central-difference step of the Jacobian's ``t`` and ``U`` rows (V)."""


def parameter_names(
    n_dots: int, bonds: Sequence[tuple[int, int]] | None = None
) -> list[str]:
    """Rows of the virtual-gate matrix: ``e0 ... e{N-1}``, ``t{i}{j}`` per bond (default a
    chain's, ``t01 ... t{N-2}{N-1}``; ``t{i}_{j}`` beyond ten dots), ``U0 ... U{N-1}``."""
    sep = "_" if n_dots > 10 else ""
    pairs = chain_bonds(n_dots).tolist() if bonds is None else bonds
    return (
        [f"e{i}" for i in range(n_dots)]
        + [f"t{i}{sep}{j}" for i, j in pairs]
        + [f"U{i}" for i in range(n_dots)]
    )


def _bonds(n_dots: int, bonds: Sequence[tuple[int, int]] | None) -> np.ndarray:
    """``(n_bond, 2)`` dot pairs: ``bonds``, or a chain's."""
    return chain_bonds(n_dots) if bonds is None else np.asarray(bonds, dtype=int).reshape(-1, 2)


def virtual_gate_matrix(
    dots: DotArray,
    tuned_V: Sequence[float],
    pitch_nm: float | Sequence[float] | None,
    *,
    n_dots: int | None = None,
    step_V: float = DEFAULT_STEP_V,
    bonds: Sequence[tuple[int, int]] | None = None,
) -> np.ndarray:
    """``(2N + n_bond, n_tuned)`` Jacobian ``d (e, t, U) / d V`` (meV/V), rows
    :func:`parameter_names` (``bonds`` default a chain's), columns ``dots.tuned`` (module
    docstring)."""
    v = np.asarray(tuned_V, dtype=float)
    n = len(dots.centres_nm) if n_dots is None else int(n_dots)
    pairs = tuple(_bonds(n, bonds).T)
    deterministic = dots.deterministic()
    jac = np.empty((2 * n + len(pairs[0]), len(dots.tuned)))
    jac[:n] = deterministic.onsite_at(v, pitch_nm, n_dots=n, gates=dots.tuned).arms_meV_per_V
    low, high = dots.bounds_V

    def model_row(w: np.ndarray) -> np.ndarray | None:
        try:
            hp = deterministic.hubbard_at(w, pitch_nm, n_dots=n)
        except WellError:  # a pick at the edge of the valid region: that side has no model
            return None
        return np.concatenate([hp.t_meV[pairs], hp.U_meV])

    centre = model_row(v)
    for g in range(len(dots.tuned)):
        # Central where the box and the model allow, one-sided at a bound of the box or of
        # the valid region; NaN where neither neighbour holds a model.
        points = [(v[g], centre)]
        for end in (min(v[g] + step_V, high), max(v[g] - step_V, low)):
            w = v.copy()
            w[g] = end
            points.append((end, model_row(w)))
        valid = [(x, row) for x, row in points if row is not None]
        sides = valid[1:] if len(valid) == 3 else valid
        if len(sides) < 2 or sides[0][0] == sides[1][0]:
            jac[n:, g] = np.nan
            continue
        (x0, r0), (x1, r1) = sides[:2]
        jac[n:, g] = (r0 - r1) / (x0 - x1)
    return jac


def _pitch_method(dots: DotArray, pitch_nm: float | Sequence[float] | None, n: int) -> str:
    """``"as drawn"``, or how :func:`qdlib.electrostatics.pitch.realisation` realises a pitch the
    design was not drawn with (translating a design at its own pitch is the design as drawn)."""
    if pitch_nm is None:
        return "as drawn"
    drawn = np.diff(dots.centres_nm[:n, 0])
    same = np.allclose(np.broadcast_to(np.asarray(pitch_nm, dtype=float), drawn.shape), drawn)
    return "as drawn" if dots.stack is None and same else realisation(dots.units)


def simulator_card(
    dots: DotArray,
    tuned_V: Sequence[float],
    pitch_nm: float | Sequence[float] | None,
    *,
    targets: Targets,
    n_dots: int | None = None,
    step_V: float = DEFAULT_STEP_V,
    electrostatics: DeviceElectrostatics | None = None,
    bonds: Sequence[tuple[int, int]] | None = None,
    diagonals: Sequence[tuple[int, int]] = (),
    manybody: ManyBodySettings | None = None,
) -> tuple[dict[str, Any], xr.Dataset]:
    """The card (JSON-able dict) and its Dataset (the potential, levels, matrix).

    ``bonds`` (default a chain's ``(j, j + 1)``) are the pairs whose ``t`` and ``J`` the card
    gives, with ``pitch_nm`` ``None``: a 2D array on its lattice, as drawn. Keys:
    ``voltages_V`` (every gate), ``pitch_nm`` (per bond: the pitch, or the bond's length as
    drawn), ``pitch_method`` (``"as drawn"``, ``"replaced"``: the gates re-placed at the
    pitch, or ``"translation"``), ``bonds`` (the dot pairs), ``diagonals`` and
    ``t_diagonal_meV`` (the next-nearest pairs given, an array's), ``e_meV``, ``t_meV`` (per
    bond),
    ``U_meV``, ``U_screened_meV`` and ``U_screened_parts_meV`` (``bare``, ``stack``, ``metal``
    per dot: :mod:`qdlib.hubbard.screening`, in ``electrostatics``; ``None`` without it),
    ``J_meV`` (per bond, two-site exact), ``hbar_omega_meV`` (per dot, the two
    principal axes), ``projection_weight``, ``detuning_meV``, ``levels_meV`` (``2N + 2``
    lowest, grid), ``meets_targets``, ``t_rel_error``, ``U_rel_error`` (on the model
    ``targets_on`` names: ``"card"``, or ``"effective"``, the certificate's, never met where no
    one-band model holds), ``virtual_gates`` (``gates``, ``parameters``,
    ``matrix_meV_per_V``), and ``many_body``: the many-body certificate at half filling
    (:mod:`qdlib.tuning.many_body_card`) with ``manybody`` settings and at most
    :data:`~qdlib.hubbard.certificate.MAX_SITES` dots, else ``None`` (``many_body_note`` says
    why).

    Raises
    ------
    qdlib.states.lcho.WellError
        If the pick holds no valid model (it is then not a simulator).
    """
    v = np.asarray(tuned_V, dtype=float)
    n = len(dots.centres_nm) if n_dots is None else int(n_dots)
    pairs = _bonds(n, bonds)
    ends = tuple(pairs.T)
    window = dots.window_at(v, pitch_nm, n)
    if pitch_nm is None:
        pitches = np.linalg.norm(np.diff(window.centres_nm[pairs], axis=1)[:, 0], axis=-1)
    else:
        pitches = np.broadcast_to(np.asarray(pitch_nm, dtype=float), (len(pairs),))
    hp = dots.hubbard_at(v, pitch_nm, n_dots=n)
    levels = solve_states(
        window.potential,
        material=dots.material,
        n_states=2 * n + 2,
        fd_order=dots.hubbard.fd_order,
    )
    t = hp.t_meV[ends]
    cert = _certificate(dots, window.potential, hp, manybody)
    met, t_rel, U_rel, det = _judged(targets, hp, cert, ends)
    matrix = virtual_gate_matrix(dots, v, pitch_nm, n_dots=n, step_V=step_V, bonds=pairs)
    screened = None
    if electrostatics is not None:
        # The nominal design's electrostatics, each orbital moved back under its own gates.
        # At another pitch its neighbours' metal stays where the nominal design has it: an
        # approximation (measured against re-placed metal in docs/design.md, "U in the
        # device's electrostatics").
        screened = electrostatics.screened_U(
            hp.orbitals, hp.x_nm, hp.y_nm, material=dots.material,
            shift_nm=dots.centres_nm[:n] - window.centres_nm,
        )
    arrays = card_dataset(window.potential, levels.energies_meV, matrix, list(dots.tuned),
                          parameter_names(n, pairs.tolist()), pairs)
    many_body, note = None, "not asked for (no manybody settings)"
    if manybody is not None and n > MAX_SITES:
        note = f"{n} dots: the certificate covers arrays of up to {MAX_SITES}"
    if cert is not None:
        many_body, note = many_body_card(cert, pairs), ""
        arrays = arrays.merge(many_body_dataset(cert, pairs))
    card = {
        "voltages_V": dots.voltages(v),
        "pitch_nm": pitches,
        "pitch_method": _pitch_method(dots, pitch_nm, n),
        "bonds": pairs,
        "diagonals": np.asarray(diagonals, dtype=int).reshape(-1, 2),
        "t_diagonal_meV": hp.t_meV[tuple(np.asarray(diagonals, dtype=int).reshape(-1, 2).T)],
        "e_meV": hp.e_meV,
        "t_meV": t,
        "U_meV": hp.U_meV,
        "U_screened_meV": None if screened is None else screened.U_meV,
        "U_screened_parts_meV": None if screened is None else {
            "bare": screened.bare_meV, "stack": screened.stack_meV, "metal": screened.metal_meV,
        },
        "J_meV": hp.J_meV[ends],
        "hbar_omega_meV": [[o.hbar_wu_meV, o.hbar_wv_meV] for o in hp.oscillators],
        "projection_weight": hp.projection_weight,
        "detuning_meV": det,
        "levels_meV": levels.energies_meV,
        "meets_targets": met,
        "targets_on": targets.model,
        "t_rel_error": t_rel,
        "U_rel_error": U_rel,
        "virtual_gates": {
            "gates": list(dots.tuned),
            "parameters": parameter_names(n, pairs.tolist()),
            "matrix_meV_per_V": matrix,
            "jacobian": "e: first-order lever arms; t, U: central differences "
            f"(step {step_V} V, Fourier U)",
        },
        "many_body": many_body,
        "many_body_note": note,
    }
    return io.jsonable(card), arrays


def _certificate(dots: DotArray, potential: xr.DataArray, hp: HubbardParameters,
                 manybody: ManyBodySettings | None) -> Certificate | None:
    if manybody is None or len(hp.e_meV) > MAX_SITES:
        return None
    return certify(potential, hp, material=dots.material, fd_order=dots.hubbard.fd_order,
                   settings=manybody)


def _judged(
    targets: Targets, hp: HubbardParameters, cert: Certificate | None,
    ends: tuple[np.ndarray, np.ndarray],
) -> tuple[bool, np.ndarray, float, float]:
    """Whether the pick meets ``targets``, with its ``t`` and ``U`` errors and detuning: on
    the card's model, or on the certificate's effective one (never met where no one-band
    model holds)."""
    t, U = hp.t_meV[ends], hp.U_meV
    if targets.model == "effective":
        if cert is None:
            raise ValueError("targets on the effective model need the many-body certificate "
                             "(manybody settings, at most 4 dots)")
        t, U = cert.effective.model.t_meV[ends], cert.effective.model.U_meV
    t_rel, U_rel, det = targets.errors(t[None, :], U[None, :], hp.e_meV[None, :])
    holds = cert is None or targets.model == "card" or cert.one_band.holds
    met = holds and bool(targets.met(np.array([True]), t_rel, U_rel, det)[0])
    return met, t_rel[0], float(U_rel[0]), float(det[0])


_CARD_VARIABLES = {
    "pick_potential": Variable(("y", "x"), "meV", "carrier potential energy at the pick"),
    "pick_levels": Variable(("level",), "meV", "lowest single-particle levels at the pick"),
    "virtual_gates": Variable(
        ("parameter", "gate"), "meV/V", "Jacobian d(e, t, U)/dV of the pick (virtual gates)"
    ),
    "x": Variable(("x",), "nm", "x of the Schrodinger window"),
    "y": Variable(("y",), "nm", "y of the Schrodinger window"),
    "level": Variable(("level",), "1", "single-particle level"),
    "parameter": Variable(("parameter",), "1", "Hubbard parameter (e_i, t_ij, U_i)"),
    "gate": Variable(("gate",), "1", "tuned gate name"),
    "bond_dots": Variable(("bond", "end"), "1", "the two dots of each bond of the card"),
}


def card_dataset(
    potential: xr.DataArray,
    levels_meV: np.ndarray,
    matrix: np.ndarray,
    gates: list[str],
    parameters: list[str],
    bonds: np.ndarray,
) -> xr.Dataset:
    """The card's arrays as a Dataset to merge into a study's (dims ``y``, ``x``, ``level``,
    ``parameter``, ``gate``, and ``bond``, ``end`` of the ``(n_bond, 2)`` dot pairs
    ``bonds``)."""
    V = potential.transpose("y", "x")
    data = {
        "pick_potential": V.values,
        "pick_levels": np.asarray(levels_meV, dtype=float),
        "virtual_gates": matrix,
        "x": V["x"].values,
        "y": V["y"].values,
        "level": np.arange(len(levels_meV)),
        "parameter": parameters,
        "gate": gates,
        "bond_dots": np.asarray(bonds, dtype=int).reshape(-1, 2),
    }
    return io.build_dataset(_CARD_VARIABLES, data)
