"""The pitch methods measured against the design re-solved at the pitch.

:func:`pitch_validation` computes ``t`` at off-knot pitches by translation, by moved gates and
by the splined re-placed solves, each against a direct Poisson solve of the gates re-placed
there (``t / t_replaced - 1``), with the LCHO against the grid eigenvectors.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib.electrostatics.pitch import (
    PITCH_REALISATION,
    MovedGates,
    PitchStack,
)
from qdlib.electrostatics.potential import Voltages, voltage_vector
from qdlib.io import Variable, build_dataset
from qdlib.layouts.shapes import model_gate_names
from qdlib.material import Material
from qdlib.states.sites import DEFAULT_SETTINGS, METHODS, HubbardSettings, site_model
from qdlib.states.window import potential_at_pitch
from qdlib.tables.sweeps import (
    CHAIN_COORDS,
    bond_elements,
    chain_centres,
    positive_1d,
    table_settings,
)

__all__ = [
    "pitch_validation",
]


_EXACT_VARIABLES = {
    "t": Variable(
        ("realisation", "source", "pitch", "bond"), "meV", "hopping t between dots k and k+1"
    ),
    "t_rel_error": Variable(
        ("compared", "pitch", "bond"),
        "1",
        "relative error of t (the settings' method) against the direct re-placed solve: "
        "t / t_replaced - 1",
    ),
    "lcho_error": Variable(
        ("realisation", "pitch", "bond"), "1",
        "relative error of the LCHO t: t_lcho / t_grid - 1",
    ),
    "realisation": Variable(
        ("realisation",), "1",
        "pitch realised by translation, by each gate's potential moved with it (moved), by "
        "the splined re-placed solves (interpolated), or by the design re-solved at that "
        "pitch (replaced, the reference)",
    ),
    "compared": Variable(("compared",), "1", "pitch method compared with the direct solve"),
    "projection_weight": Variable(
        ("realisation", "source", "pitch", "dot"), "1",
        "weight of the dot's s-orbital in the N lowest states",
    ),
    "valid": Variable(
        ("realisation", "source", "pitch"), "1", "the N-site model holds (1) or not (0)"
    ),
    "source": Variable(("source",), "1", "eigenvector source (method)"),
    **CHAIN_COORDS,
}
"""The variables of :func:`pitch_validation`."""


def pitch_validation(
    unit_at_pitch: Callable[[float], xr.Dataset],
    voltages: Voltages,
    pitches_nm: ArrayLike,
    *,
    nominal_pitch_nm: float,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    stack: PitchStack | None = None,
) -> xr.Dataset:
    """Validate the pitch methods against the design re-solved at each pitch (model chain).

    For each pitch ``a``, ``t`` of every bond from (i) the nominal potential translated to
    ``a``, (ii) the nominal solve with every gate's unit potential moved with its gate
    (:class:`qdlib.electrostatics.pitch.MovedGates`), (iii) with ``stack``, its splined solves at
    ``a``
    (:class:`qdlib.electrostatics.pitch.PitchStack`; ``a`` should be no knot of it, or (iii) is (iv)
    itself) and (iv) the potential of the design re-solved with its gates re-placed at
    ``a``, each with the ``lcho`` and the ``grid`` method, at the same voltages.

    Parameters
    ----------
    unit_at_pitch
        ``a -> unit potentials`` of the model design at pitch ``a`` (nm), e.g. a closure
        re-solving Poisson for ``qdlib.layouts.shapes.model_design(grid, pitch_nm=a)``. Its gates
        must be the model chain's ``B0 P0 ... B{N}``; the dots sit at
        ``x_j = (j - (N - 1)/2) a``, ``y = 0``.
    voltages
        Gate voltages (V), as in :func:`potential_at_pitch`.
    pitches_nm
        ``(n_pitch,)`` pitches to compare (nm).
    nominal_pitch_nm
        Pitch ``a_nom`` whose potential is translated (nm).
    material
        As in :func:`qdlib.tables.sweeps.table_vs_pitch`.
    settings
        Its ``n_shell``, ``fd_order`` and ``margin_nm`` (the window); both methods are run,
        ``method`` chooses the one of ``t_rel_error``.
    stack
        The design's stack of re-placed solves; ``None``: translation only.

    Returns
    -------
    xarray.Dataset
        ``t`` (realisation, source, pitch, bond) with realisation ``translation``, ``moved``,
        ``interpolated`` (with a stack) and ``replaced`` (the reference) and source (the ``method``
        of :func:`qdlib.hubbard.model.hubbard_parameters`; a dim cannot be named ``method``, which
        :meth:`xarray.DataArray.sel` reserves) ``lcho`` / ``grid``; ``t_rel_error`` = ``t /
        t_replaced - 1`` (compared, pitch, bond) in ``settings.method``, compared the methods but
        ``replaced``; ``lcho_error`` = ``t_lcho / t_grid - 1`` (realisation, pitch, bond); every
        dot's ``projection_weight`` and ``valid``. A point below ``settings.min_projection_weight``
        or without the dots' wells is NaN, with its reason in the ``failures`` attribute.
    """
    margin_nm = settings.margin_nm
    pitches = positive_1d(pitches_nm, "pitches_nm")
    nominal = unit_at_pitch(float(nominal_pitch_nm))
    gates = tuple(str(g) for g in nominal["gate"].values)
    n = (len(gates) - 1) // 2
    if n < 2 or gates != model_gate_names(n):
        raise ValueError(f"unit_at_pitch must return a model chain of >= 2 dots, got {gates}")
    if stack is not None and stack.gates != list(gates):
        raise ValueError(f"the stack's gates {stack.gates} are not the design's {list(gates)}")
    methods = ("translation", "moved", *(("interpolated",) if stack is not None else ()),
               "replaced")
    t = np.full((len(methods), 2, pitches.size, n - 1), np.nan)
    weight = np.full((len(methods), 2, pitches.size, n), np.nan)
    valid = np.zeros((len(methods), 2, pitches.size), dtype=bool)
    failures = []
    nominal_centres = chain_centres(n, nominal_pitch_nm)
    moved_gates = MovedGates(nominal, nominal_centres)
    for p, a in enumerate(pitches):
        sources = {
            "translation": (nominal, float(a)),
            "moved": (moved_gates, float(a)),
            "interpolated": (stack, float(a)),
            "replaced": (unit_at_pitch(float(a)), None),
        }
        for i, name in enumerate(methods):
            unit, pitch = sources[name]
            moved = potential_at_pitch(
                unit,
                voltages,
                centres_nm=nominal_centres if name != "replaced" else chain_centres(n, a),
                material=material,
                pitch_nm=pitch,
                margin_nm=margin_nm,
            )
            for m, method in enumerate(METHODS):
                model = site_model(moved.potential, moved.centres_nm, material=material,
                                   settings=settings, method=method)
                if model.dots is not None:
                    weight[i, m, p] = model.dots.projection_weight
                if not model.verdict.valid:
                    failures.append(f"{name}, {method}, pitch {a} nm: {model.verdict.reason}")
                    continue
                valid[i, m, p] = True
                t[i, m, p] = bond_elements(model.dots.t_meV)
    chosen = t[:, METHODS.index(settings.method)]
    data = {
        "t": t,
        "t_rel_error": chosen[:-1] / chosen[-1] - 1,
        "lcho_error": t[:, 0] / t[:, 1] - 1,
        "projection_weight": weight,
        "valid": valid,
        "realisation": list(methods),
        "compared": list(methods[:-1]),
        "source": list(METHODS),
        "pitch": pitches,
        "bond": np.arange(n - 1),
        "dot": np.arange(n),
    }
    attrs = table_settings(settings, method="lcho, grid") | {
        "error_method": settings.method,
        "pitch_realisation": "; ".join(
            f"{name}: {PITCH_REALISATION[name]}" for name in ("translation", "moved")
        ) + ("; interpolated: the stack's spline at pitches that are not its knots"
             if stack is not None else "") + "; replaced: the design re-solved at the pitch",
        "stack_pitches_nm": [] if stack is None else stack.pitches_nm.tolist(),
        "nominal_pitch_nm": float(nominal_pitch_nm),
        "voltages_V": voltage_vector(gates, voltages).tolist(),
        "gates": list(gates),
        "failures": "; ".join(failures),
    }
    return build_dataset(_EXACT_VARIABLES, data, attrs=attrs)
