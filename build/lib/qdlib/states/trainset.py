"""Training set of the SVM filter: uniform voltage samples labelled by the Schrodinger solve.

Sampling. The samples are one global stream: row ``i`` of ``n_total`` is the ``d`` uniform
draws ``i * d ... i * d + d - 1`` of ``PCG64(seed)`` (``numpy.random.default_rng(seed)``),
scaled into the voltage box. Shard ``k`` of ``n_shards`` holds rows
``k * n_total // n_shards`` up to (not including) ``(k + 1) * n_total // n_shards``; it jumps
to its first row with ``PCG64.advance`` instead of drawing the rows before it. The samples,
hence the labels, are the same whatever the number of shards.

Labels. Every sample gets its carrier potential on one fixed window around the dots (the
2DEG plane cropped once; ``V(Z) = V_fixed + sum_g Z_g V_g`` by superposition), and is
labelled by :func:`qdlib.states.labels.label_potential`, which keeps the raw quantities (levels,
``p_j``, ``min V``, wells) so that :func:`qdlib.states.labels.labels_from_raw` can relabel the
stored set for other thresholds. The window has the same shape for every sample, so the
kinetic operator (:class:`qdlib.states.schrodinger.GridHamiltonian`, cached by
:func:`qdlib.states.schrodinger.solve_states` per shape and spacing) is built once per process.

Model label. A sample the strict label accepts is also checked for a valid ``N``-site model
(:func:`qdlib.states.labels.check_model`) on the window BO evaluates it on: the nominal geometry
cropped ``hubbard.margin_nm`` beyond the dots (:func:`qdlib.states.window.potential_at_pitch` at the
nominal pitch, which translation returns bit for bit), built here by the same
:func:`potential_window` with that margin. Only strict-accepted samples are checked
(``model_checked``); the others get ``model_valid = 0`` and ``min_projection_weight = NaN``,
so ``label_model = label_strict & model_valid``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from tqdm import tqdm

from qdlib._util import read_only as _read_only
from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.io import Variable, build_dataset
from qdlib.material import Material
from qdlib.states.labels import LabelResult, check_model, label_potential
from qdlib.states.schrodinger import EIGSH_TOL, crop_window
from qdlib.states.sites import DEFAULT_SETTINGS, HubbardSettings, Verdict

__all__ = [
    "PotentialWindow",
    "compute_shard",
    "evaluate_samples",
    "gather",
    "label_settings",
    "potential_window",
    "sample_voltages",
    "shard_rows",
    "trainset_slices",
]

_DEFAULT_MATERIAL = Material()  # frozen, so one shared default instance is safe

# Boolean results of a LabelResult, stored as int8 (NetCDF has no boolean type).
_FLAGS = ("shortcut", "wells_separate", "label_strict", "label_paper")
# Flags of the N-site model check (qdlib.states.labels.check_model), also int8.
_MODEL_FLAGS = ("model_checked", "model_valid", "label_model")

# The variables of a training set: evaluate_samples fills all but the box, which
# compute_shard adds. Coordinates last, as in the files written so far.
_TRAINSET_VARIABLES = {
    "voltage": Variable(("sample", "gate"), "V", "gate voltage"),
    "min_V": Variable(("sample",), "meV", "minimum of the potential energy on the window"),
    "levels": Variable(
        ("sample", "level"),
        "meV",
        "lowest single-particle levels (NaN: settled by the min V shortcut)",
    ),
    "p_j": Variable(
        ("sample", "dot"),
        "1",
        "fraction of the n0-state density within radius_nm of the dot centre",
    ),
    "well_minimum": Variable(
        ("sample", "dot"),
        "meV",
        "lowest local minimum of V within radius_nm of the dot (NaN: no well)",
    ),
    "well_x": Variable(("sample", "dot"), "nm", "x of the well minimum"),
    "well_y": Variable(("sample", "dot"), "nm", "y of the well minimum"),
    "saddle": Variable(
        ("sample", "pair"),
        "meV",
        "lowest pass (minimax V) between the wells of dots j and j + 1",
    ),
    "shortcut": Variable(
        ("sample",), "1", "label settled by min V >= mu without an eigensolve (0/1)"
    ),
    "wells_separate": Variable(
        ("sample",), "1", "every dot has its own well, barriers above min_barrier_meV (0/1)"
    ),
    "label_strict": Variable(("sample",), "1", "accepted: paper criteria and separate wells (0/1)"),
    "label_paper": Variable(
        ("sample",), "1", "accepted: paper criteria p > p0 and E_n0 <= mu (0/1)"
    ),
    "model_checked": Variable(
        ("sample",), "1", "N-site model checked, exactly where label_strict is 1 (0/1)"
    ),
    "model_valid": Variable(
        ("sample",),
        "1",
        "checked and the N-site model holds (wells fitted, projection weights at least "
        "hubbard_min_projection_weight); 0 where not checked (0/1)",
    ),
    "min_projection_weight": Variable(
        ("sample",),
        "1",
        "smallest weight of a dot's s-orbital in the span of the N lowest states "
        "(NaN: not checked, or the wells failed first)",
    ),
    "label_model": Variable(
        ("sample",), "1", "accepted: strict label and a valid N-site model (0/1)"
    ),
    "sample": Variable(("sample",), "1", "global sample index"),
    "gate": Variable(("gate",), "1", "sampled gate name"),
    "level": Variable(("level",), "1", "level number, ascending"),
    "dot": Variable(("dot",), "1", "dot number along the chain"),
    "pair": Variable(("pair",), "1", "pair of dots j and j + 1"),
    "dot_x": Variable(("dot",), "nm", "x of the dot centre"),
    "dot_y": Variable(("dot",), "nm", "y of the dot centre"),
    "voltage_low": Variable(("gate",), "V", "lower end of the sampled box"),
    "voltage_high": Variable(("gate",), "V", "upper end of the sampled box"),
}
# Non-index coordinates (build_dataset makes them data variables).
_DOT_CENTRES = ["dot_x", "dot_y"]


def shard_rows(n_total: int, shard: int, n_shards: int) -> range:
    """Global row indices of shard ``shard`` of ``n_shards`` in a stream of ``n_total`` rows.

    Shards are contiguous and their sizes differ by at most one.

    Raises
    ------
    ValueError
        If ``n_shards`` is not in ``[1, n_total]`` (no shard may be empty) or ``shard`` is
        not in ``[0, n_shards)``.
    """
    if not (isinstance(n_total, int | np.integer) and n_total >= 1):
        raise ValueError(f"n_total must be an integer >= 1, got {n_total!r}")
    if not (isinstance(n_shards, int | np.integer) and 1 <= n_shards <= n_total):
        raise ValueError(f"n_shards must be an integer in [1, n_total={n_total}], got {n_shards!r}")
    if not (isinstance(shard, int | np.integer) and 0 <= shard < n_shards):
        raise ValueError(f"shard must be an integer in [0, {n_shards}), got {shard!r}")
    return range(shard * n_total // n_shards, (shard + 1) * n_total // n_shards)


def sample_voltages(
    n_total: int,
    bounds_V: ArrayLike,
    *,
    seed: int,
    shard: int = 0,
    n_shards: int = 1,
) -> np.ndarray:
    """Shard ``shard`` of ``n_total`` voltage vectors uniform in a box.

    Parameters
    ----------
    n_total
        Rows in the whole (all shards) stream.
    bounds_V
        ``(d, 2)`` lower and upper voltage of each gate in V, ``low < high``.
    seed
        Seed of the stream, an integer >= 0.
    shard, n_shards
        Which contiguous part of the stream to return (see :func:`shard_rows`).

    Returns
    -------
    numpy.ndarray
        ``(len(shard_rows(n_total, shard, n_shards)), d)`` voltages in V: rows of the same
        global stream for any ``n_shards``.
    """
    bounds = _bounds(bounds_V)
    if not (isinstance(seed, int | np.integer) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rows = shard_rows(n_total, shard, n_shards)
    d = bounds.shape[0]
    bit_generator = np.random.PCG64(int(seed))
    # Generator.random takes exactly one 64-bit PCG64 draw per double, so skipping
    # rows.start * d draws lands on this shard's first row.
    bit_generator.advance(rows.start * d)
    u = np.random.Generator(bit_generator).random((len(rows), d))
    low, high = bounds[:, 0], bounds[:, 1]
    return low + (high - low) * u


@dataclass(frozen=True, eq=False)
class PotentialWindow:
    """Carrier potential on a fixed window as an affine function of some gate voltages.

    ``V(Z) = offset_meV + sum_g Z_g per_volt_meV[g]`` in meV, ``Z`` the voltages (V) of
    ``gates`` in that order, the other gates held at their fixed voltages.

    Attributes
    ----------
    gates
        Names of the varied gates.
    offset_meV
        ``(ny, nx)`` potential with the varied gates at 0 V and the others at their fixed
        voltages, meV.
    per_volt_meV
        ``(len(gates), ny, nx)`` potential per volt on each varied gate, meV/V.
    x_nm, y_nm
        ``(nx,)``, ``(ny,)`` node coordinates of the window, nm.
    fixed_voltages_V
        Voltages (V) of the gates held fixed.
    """

    gates: tuple[str, ...]
    offset_meV: np.ndarray
    per_volt_meV: np.ndarray
    x_nm: np.ndarray
    y_nm: np.ndarray
    fixed_voltages_V: Mapping[str, float]

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return (self.y_nm.size, self.x_nm.size)

    @property
    def spacing_nm(self) -> float:
        """Node spacing ``h`` in nm."""
        return float(self.x_nm[1] - self.x_nm[0])

    def potential_meV(self, voltages_V: ArrayLike) -> np.ndarray:
        """``(ny, nx)`` potential in meV for the ``(len(gates),)`` voltages ``voltages_V``."""
        z = np.asarray(voltages_V, dtype=float)
        if z.shape != (len(self.gates),):
            raise ValueError(
                f"expected {len(self.gates)} voltages for gates {list(self.gates)}, "
                f"got shape {z.shape}"
            )
        # An explicit elementwise sum in fixed order (not BLAS, whose blocking may depend
        # on memory alignment) keeps V bit-identical wherever a sample is evaluated.
        V = self.offset_meV.copy()
        for zg, field in zip(z, self.per_volt_meV, strict=True):
            V += zg * field
        return V

    def potential(self, voltages_V: ArrayLike) -> xr.DataArray:
        """:meth:`potential_meV` as a ``("y", "x")`` DataArray with coordinates in nm."""
        return xr.DataArray(
            self.potential_meV(voltages_V),
            dims=("y", "x"),
            coords={"y": self.y_nm, "x": self.x_nm},
            attrs={"units": "meV", "long_name": "carrier potential energy at the 2DEG"},
        )


def potential_window(
    unit: xr.Dataset,
    *,
    window_gates: Sequence[str],
    centres_nm: ArrayLike,
    window_margin_nm: float | tuple[float, float] = 120.0,
    fixed_voltages: Mapping[str, float] | None = None,
    material: Material = _DEFAULT_MATERIAL,
) -> PotentialWindow:
    """Crop the unit potentials to the window around the dots, once for many samples.

    Parameters
    ----------
    unit
        Unit potentials: ``phi`` (gate, y, x) in V/V and ``phi0`` (y, x) in V at the 2DEG,
        coordinates in nm (see :func:`qdlib.electrostatics.unit_potentials.unit_potentials`).
    window_gates
        Gates whose voltages are sampled, in the order of the voltage columns.
    centres_nm
        ``(N, 2)`` dot centres ``(x, y)`` in nm.
    window_margin_nm
        Margin of the window beyond the outermost centres, nm, one value or
        ``(along x, along y)`` (see :func:`qdlib.states.schrodinger.crop_window`).
    fixed_voltages
        Voltage (V) of every gate of ``unit`` not in ``window_gates``.
    material
        Fixes the carrier sign.

    Raises
    ------
    ValueError
        If a gate name is unknown, repeated, both sampled and fixed, or a gate of ``unit``
        has no voltage.
    """
    all_gates = [str(g) for g in unit["gate"].values]
    window = [str(g) for g in window_gates]
    fixed = {str(g): float(v) for g, v in (fixed_voltages or {}).items()}
    if not window:
        raise ValueError("window_gates is empty")
    if len(set(window)) != len(window):
        raise ValueError(f"window_gates has repeated names: {window}")
    unknown = sorted((set(window) | set(fixed)) - set(all_gates))
    if unknown:
        raise ValueError(f"unknown gate names {unknown}; the unit potentials have {all_gates}")
    both = sorted(set(window) & set(fixed))
    if both:
        raise ValueError(f"gates {both} are both sampled (window_gates) and fixed_voltages")
    missing = [g for g in all_gates if g not in window and g not in fixed]
    if missing:
        raise ValueError(
            f"no voltage for gates {missing}: add them to window_gates or fixed_voltages"
        )
    if not all(np.isfinite(v) for v in fixed.values()):
        raise ValueError(f"fixed_voltages must be finite, got {fixed}")

    planes = unit[["phi", "phi0"]]
    fixed_vector = {g: fixed.get(g, 0.0) for g in all_gates}
    full = potential_energy_meV(planes, fixed_vector, material=material)
    cropped = crop_window(full, np.asarray(centres_nm, dtype=float), window_margin_nm)
    planes = planes.sel(x=cropped["x"], y=cropped["y"])
    # phi0 = 0 makes potential_energy_meV return exactly q phi_g per volt on gate g.
    linear = planes.assign(phi0=xr.zeros_like(planes["phi0"]))
    per_volt = np.stack(
        [
            potential_energy_meV(
                linear, {other: float(other == g) for other in all_gates}, material=material
            ).values
            for g in window
        ]
    )
    offset = potential_energy_meV(planes, fixed_vector, material=material).values
    return PotentialWindow(
        gates=tuple(window),
        offset_meV=_read_only(offset),
        per_volt_meV=_read_only(per_volt),
        x_nm=_read_only(cropped["x"].values),
        y_nm=_read_only(cropped["y"].values),
        fixed_voltages_V=fixed,
    )


def evaluate_samples(
    unit: xr.Dataset,
    voltages: ArrayLike,
    *,
    window_gates: Sequence[str],
    centres_nm: ArrayLike,
    window_margin_nm: float | tuple[float, float] = 120.0,
    fixed_voltages: Mapping[str, float] | None = None,
    material: Material = _DEFAULT_MATERIAL,
    n0: int = 6,
    p0: float = 0.05,
    radius_nm: float = 50.0,
    mu_meV: float = -150.0,
    min_barrier_meV: float = 0.0,
    tol: float = EIGSH_TOL,
    hubbard: HubbardSettings = DEFAULT_SETTINGS,
    sample_index: ArrayLike | None = None,
    progress: bool = False,
) -> xr.Dataset:
    """Label voltage samples and keep the raw quantities behind the labels.

    Parameters
    ----------
    unit
        Unit potentials, see :func:`potential_window`.
    voltages
        ``(n, len(window_gates))`` gate voltages in V, one row a sample.
    window_gates, centres_nm, window_margin_nm, fixed_voltages, material
        The window and the voltages of the other gates, see :func:`potential_window`.
    n0, p0, radius_nm, mu_meV, min_barrier_meV, tol
        Label parameters, see :func:`qdlib.states.labels.label_potential` (``radius_nm`` and
        ``min_barrier_meV`` in nm and meV).
    hubbard
        How the ``N``-site model of a strict-accepted sample is checked
        (:func:`qdlib.states.labels.check_model`): ``method``, ``n_shell``, ``fd_order``,
        ``min_projection_weight``, and ``margin_nm``, the model's window.
    sample_index
        ``(n,)`` global indices of the rows (default ``0 ... n - 1``); the ``sample``
        coordinate, by which :func:`gather` orders shards.
    progress
        Show a tqdm progress bar on stderr.

    Returns
    -------
    xarray.Dataset
        Dims ``sample``, ``gate``, ``level``, ``dot``, ``pair`` (consecutive dots):
        ``voltage`` (V), ``min_V``, ``levels`` (NaN when the shortcut settled the label),
        ``well_minimum``, ``saddle`` (meV), ``well_x``, ``well_y`` (nm), ``p_j``, and the
        int8 flags ``shortcut``, ``wells_separate``, ``label_strict``, ``label_paper``,
        ``model_checked``, ``model_valid``, ``label_model`` and ``min_projection_weight``
        (see the module docstring); the dot centres as coordinates ``dot_x``, ``dot_y``
        (nm). Every variable and coordinate has ``units`` and ``long_name``; the label
        parameters, the model settings (``hubbard_*``), the window and the fixed voltages
        (JSON) are attributes.
    """
    window, model_window = _windows(
        unit, window_gates=window_gates, centres_nm=centres_nm, fixed_voltages=fixed_voltages,
        material=material, margins_nm=(window_margin_nm, hubbard.margin_nm),
    )
    Z, centres, index = _checked_samples(voltages, window, centres_nm, n0, sample_index)
    rows = _LabelRows.empty(len(Z), int(n0), len(centres))
    for i in tqdm(
        range(len(Z)),
        desc="trainset: labels",
        unit="sample",
        file=sys.stderr,
        mininterval=2.0,
        disable=not progress,
    ):
        r = label_potential(
            window.potential(Z[i]),
            centres,
            material=material,
            n0=n0,
            p0=p0,
            radius_nm=radius_nm,
            mu_meV=mu_meV,
            min_barrier_meV=min_barrier_meV,
            tol=tol,
        )
        rows.put(i, r)
        if r.label_strict:
            check = check_model(
                model_window.potential(Z[i]), centres, material=material, settings=hubbard
            )
            rows.put_model(i, check)
    data = {
        "voltage": Z,
        **rows.data(),
        "sample": index.astype(np.int64),
        "gate": list(window.gates),
        "level": np.arange(1, n0 + 1),
        "dot": np.arange(len(centres)),
        "pair": np.arange(len(centres) - 1),
        "dot_x": centres[:, 0],
        "dot_y": centres[:, 1],
    }
    labels = {"n0": int(n0), "p0": float(p0), "radius_nm": float(radius_nm),
              "mu_meV": float(mu_meV), "min_barrier_meV": float(min_barrier_meV),
              "eigsh_tol": float(tol)}
    attrs = labels | _window_attrs(window, window_margin_nm, hubbard, material)
    return build_dataset(_TRAINSET_VARIABLES, data, attrs=attrs).set_coords(_DOT_CENTRES)


def _windows(
    unit: xr.Dataset,
    *,
    window_gates: Sequence[str],
    centres_nm: ArrayLike,
    fixed_voltages: Mapping[str, float] | None,
    material: Material,
    margins_nm: tuple[float | tuple[float, float], float],
) -> tuple[PotentialWindow, PotentialWindow]:
    """The labels' window and the ``N``-site model's (the same one when the margins agree)."""
    label_margin, model_margin = margins_nm

    def at(margin: float | tuple[float, float]) -> PotentialWindow:
        return potential_window(unit, window_gates=window_gates, centres_nm=centres_nm,
                                window_margin_nm=margin, fixed_voltages=fixed_voltages,
                                material=material)

    window = at(label_margin)
    same = np.all(np.broadcast_to(np.asarray(label_margin, dtype=float), (2,)) == model_margin)
    return window, (window if same else at(model_margin))


def _checked_samples(
    voltages: ArrayLike,
    window: PotentialWindow,
    centres_nm: ArrayLike,
    n0: int,
    sample_index: ArrayLike | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``voltages`` as ``(n, gates)``, the ``(N, 2)`` centres and the ``(n,)`` sample index,
    checked."""
    Z = np.asarray(voltages, dtype=float)
    if Z.ndim != 2 or Z.shape[1] != len(window.gates):
        raise ValueError(
            f"voltages must have shape (n, {len(window.gates)}) for gates "
            f"{list(window.gates)}, got {Z.shape}"
        )
    if not np.all(np.isfinite(Z)):
        raise ValueError("voltages contain NaN or inf")
    if not (isinstance(n0, int | np.integer) and n0 >= 1):
        raise ValueError(f"n0 must be an integer >= 1, got {n0!r}")
    centres = np.asarray(centres_nm, dtype=float)
    if centres.shape[0] < 2:
        raise ValueError(f"centres_nm needs at least 2 dots, got shape {centres.shape}")
    n = Z.shape[0]
    index = np.arange(n) if sample_index is None else np.asarray(sample_index)
    if index.shape != (n,) or not np.issubdtype(index.dtype, np.integer):
        raise ValueError(f"sample_index must be {n} integers, got {index.dtype} {index.shape}")
    if np.unique(index).size != n:
        raise ValueError("sample_index has repeated values")
    return Z, centres, index


@dataclass(eq=False)
class _LabelRows:
    """The raw quantities and flags of :func:`evaluate_samples`, filled one sample a row."""

    levels: np.ndarray
    p_j: np.ndarray
    min_V: np.ndarray
    well_min: np.ndarray
    well_pos: np.ndarray
    saddle: np.ndarray
    flags: dict[str, np.ndarray]
    model: dict[str, np.ndarray]
    min_weight: np.ndarray

    @classmethod
    def empty(cls, n: int, n0: int, n_dots: int) -> _LabelRows:
        return cls(
            levels=np.full((n, n0), np.nan),
            p_j=np.full((n, n_dots), np.nan),
            min_V=np.empty(n),
            well_min=np.empty((n, n_dots)),
            well_pos=np.empty((n, n_dots, 2)),
            saddle=np.empty((n, n_dots - 1)),
            flags={name: np.empty(n, dtype=np.int8) for name in _FLAGS},
            model={name: np.zeros(n, dtype=np.int8) for name in _MODEL_FLAGS},
            min_weight=np.full(n, np.nan),
        )

    def put(self, i: int, r: LabelResult) -> None:
        """Row ``i``: what the labels measured."""
        self.levels[i], self.p_j[i], self.min_V[i] = r.levels_meV, r.p_j, r.min_V_meV
        self.well_min[i] = r.wells.minimum_meV
        self.well_pos[i] = r.wells.position_nm
        self.saddle[i] = r.wells.saddle_meV
        for name in _FLAGS:
            self.flags[name][i] = getattr(r, name)

    def put_model(self, i: int, check: Verdict) -> None:
        """Row ``i`` of a strict-accepted sample: its ``N``-site model check."""
        self.model["model_checked"][i] = 1
        self.model["model_valid"][i] = self.model["label_model"][i] = check.valid
        self.min_weight[i] = check.min_projection_weight

    def data(self) -> dict[str, np.ndarray]:
        return {
            "min_V": self.min_V,
            "levels": self.levels,
            "p_j": self.p_j,
            "well_minimum": self.well_min,
            "well_x": self.well_pos[..., 0],
            "well_y": self.well_pos[..., 1],
            "saddle": self.saddle,
            **self.flags,
            **self.model,
            "min_projection_weight": self.min_weight,
        }


def _window_attrs(
    window: PotentialWindow,
    window_margin_nm: float | tuple[float, float],
    hubbard: HubbardSettings,
    material: Material,
) -> dict[str, Any]:
    """The model settings, the window and the material, as a training set records them."""
    margin = np.broadcast_to(np.asarray(window_margin_nm, dtype=float), (2,))
    return {
        "hubbard_method": hubbard.method,
        "hubbard_n_shell": int(hubbard.n_shell),
        "hubbard_fd_order": int(hubbard.fd_order),
        "hubbard_margin_nm": float(hubbard.margin_nm),
        "hubbard_min_projection_weight": float(hubbard.min_projection_weight),
        "window_margin_x_nm": float(margin[0]),
        "window_margin_y_nm": float(margin[1]),
        "window_x_nm": [float(window.x_nm[0]), float(window.x_nm[-1])],
        "window_y_nm": [float(window.y_nm[0]), float(window.y_nm[-1])],
        "spacing_nm": window.spacing_nm,
        "fixed_voltages_V": json.dumps(window.fixed_voltages_V, sort_keys=True),
        "effective_mass": material.effective_mass,
        "eps_r": material.eps_r,
        "carrier": material.carrier,
    }


MODEL_CHECK_KEYS = ("method", "n_shell", "fd_order", "margin_nm", "min_projection_weight")
"""The ``hubbard`` keys the training set's model label reads
(:func:`qdlib.states.labels.check_model`): the settings of ``U`` do not relabel it."""


def trainset_slices(config: Mapping[str, Any]) -> dict[str, Any]:
    """What a training set is made of in ``config``, as its provenance records it: the
    ``trainset`` block, the label criteria (the choice of SVM label aside: every label is
    stored), the model check's ``hubbard`` keys (:data:`MODEL_CHECK_KEYS`) and the seed."""
    return {
        "trainset": config["trainset"],
        "labels": {k: v for k, v in config["labels"].items() if k != "label"},
        "hubbard": {k: config["hubbard"][k] for k in MODEL_CHECK_KEYS},
        "seed": config["seed"],
    }


def label_settings(labels: Mapping[str, Any]) -> dict[str, Any]:
    """The label keywords of :func:`evaluate_samples` from the ``labels`` config block."""
    return {
        "n0": int(labels["n0"]),
        "p0": float(labels["p0"]),
        "radius_nm": float(labels["radius_nm"]),
        "mu_meV": float(labels["mu_meV"]),
        "min_barrier_meV": float(labels["min_barrier_meV"]),
    }


def compute_shard(
    unit: xr.Dataset,
    *,
    n_total: int,
    bounds_V: ArrayLike,
    seed: int,
    shard: int = 0,
    n_shards: int = 1,
    window_gates: Sequence[str],
    centres_nm: ArrayLike,
    **evaluate_kwargs,
) -> xr.Dataset:
    """Sample shard ``shard`` of the stream and label it: one Snakemake job's work.

    Parameters
    ----------
    unit
        Unit potentials.
    n_total, bounds_V, seed, shard, n_shards
        The stream and this shard of it, see :func:`sample_voltages`; ``bounds_V`` is
        ``(len(window_gates), 2)`` in V.
    window_gates, centres_nm
        See :func:`potential_window`.
    **evaluate_kwargs
        The other keyword arguments of :func:`evaluate_samples`.

    Returns
    -------
    xarray.Dataset
        As :func:`evaluate_samples`, with the global ``sample`` indices of the shard, the
        box as ``voltage_low``/``voltage_high`` (gate) and ``seed``, ``n_total`` attributes.
    """
    if "sample_index" in evaluate_kwargs:
        raise ValueError("compute_shard sets sample_index itself")
    bounds = _bounds(bounds_V)
    if bounds.shape[0] != len(window_gates):
        raise ValueError(
            f"bounds_V has {bounds.shape[0]} rows for {len(window_gates)} window gates"
        )
    Z = sample_voltages(n_total, bounds, seed=seed, shard=shard, n_shards=n_shards)
    rows = shard_rows(n_total, shard, n_shards)
    ds = evaluate_samples(
        unit,
        Z,
        window_gates=window_gates,
        centres_nm=centres_nm,
        sample_index=np.arange(rows.start, rows.stop),
        **evaluate_kwargs,
    )
    box = {"voltage_low": bounds[:, 0], "voltage_high": bounds[:, 1]}
    ds.update(build_dataset(_TRAINSET_VARIABLES, box))
    ds.attrs.update(seed=int(seed), n_total=int(n_total))
    return ds


def gather(shards: Sequence[xr.Dataset]) -> xr.Dataset:
    """Concatenate shards along ``sample``, ordered by the global sample index.

    Raises
    ------
    ValueError
        If there are no shards, the shards differ in variables, attributes (label
        parameters, window, seed), gates, levels, dots or box, share a sample index, or,
        with an ``n_total`` attribute, do not cover ``0 ... n_total - 1`` exactly.
    """
    shards = list(shards)
    if not shards:
        raise ValueError("no shards to gather")
    first = shards[0]
    for k, ds in enumerate(shards[1:], start=1):
        if set(ds.variables) != set(first.variables):
            raise ValueError(
                f"shard {k} has variables {sorted(map(str, ds.variables))}, shard 0 has "
                f"{sorted(map(str, first.variables))}"
            )
        if not _attrs_equal(ds.attrs, first.attrs):
            diff = sorted(
                key
                for key in set(ds.attrs) | set(first.attrs)
                if not _attrs_equal({key: ds.attrs.get(key)}, {key: first.attrs.get(key)})
            )
            raise ValueError(f"shard {k} differs from shard 0 in attributes {diff}")
        for name, var in first.variables.items():
            if "sample" not in var.dims and not var.equals(ds.variables[name]):
                raise ValueError(f"shard {k} differs from shard 0 in {name!r}")
    index = np.concatenate([ds["sample"].values for ds in shards])
    if np.unique(index).size != index.size:
        raise ValueError("shards overlap: a sample index occurs in more than one shard")
    if "n_total" in first.attrs:
        n_total = int(first.attrs["n_total"])
        if index.size != n_total or index.min() != 0 or index.max() != n_total - 1:
            raise ValueError(
                f"shards hold {index.size} of the n_total = {n_total} samples: a shard is "
                "missing or foreign"
            )
    out = xr.concat(
        shards,
        dim="sample",
        data_vars="minimal",
        coords="minimal",
        compat="equals",
        join="exact",
        combine_attrs="override",
    )
    return out.sortby("sample")


def _bounds(bounds_V: ArrayLike) -> np.ndarray:
    b = np.asarray(bounds_V, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(f"bounds_V must have shape (d, 2), got {b.shape}")
    if not np.all(np.isfinite(b)) or not np.all(b[:, 0] < b[:, 1]):
        raise ValueError(f"bounds_V needs finite low < high in every row, got {b.tolist()}")
    return b


def _attrs_equal(a: Mapping, b: Mapping) -> bool:
    if set(a) != set(b):
        return False
    # NetCDF round trips turn lists into arrays and Python scalars into NumPy ones.
    return all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)
