"""Small synthetic datasets shaped like the workflow's, for the figure tests."""

from __future__ import annotations

import numpy as np
import xarray as xr

from qdlib.material import Material
from qdlib.states.svm import VoltageFilter
from qdlib.tuning.loss import PENALTY, loss

GATES = ["B0", "P0", "B1", "P1", "B2"]
ROLES = ["barrier", "plunger", "barrier", "plunger", "barrier"]
CENTRES = np.array([[-50.0, 0.0], [50.0, 0.0]])
X_NM = np.arange(-150.0, 150.1, 10.0)
Y_NM = np.arange(-80.0, 80.1, 10.0)
MATERIAL = Material()


def nm(dim: str, values: np.ndarray) -> tuple:
    return (dim, values, {"units": "nm", "long_name": dim})


def design_dataset() -> xr.Dataset:
    X, Y = np.meshgrid(X_NM, Y_NM)
    gate_x = [-100.0, -50.0, 0.0, 50.0, 100.0]
    cov = []
    for gx, role in zip(gate_x, ROLES, strict=True):
        if role == "plunger":
            cov.append((np.hypot(X - gx, Y) <= 30).astype(float))
        else:
            cov.append(((np.abs(X - gx) <= 7.5) & (np.abs(Y) <= 60)).astype(float))
    z = np.arange(0.0, 131.0, 5.0)
    z_mid = 0.5 * (z[1:] + z[:-1])
    eps = np.select([z_mid < 30, z_mid < 70], [1.0, 10.0], 16.0)
    one = {"units": "1", "long_name": "x"}
    return xr.Dataset(
        {
            "coverage": (("gate", "y", "x"), np.array(cov), one),
            "role": ("gate", np.array(ROLES, dtype=object), one),
            "dot_centre_nm": (("dot", "xy"), CENTRES, {"units": "nm", "long_name": "c"}),
            "eps_r": ("z_mid", eps, one),
            "layer_top_nm": ("layer", [0.0, 30.0, 40.0, 70.0], one),
            "layer_thickness_nm": ("layer", [30.0, 10.0, 30.0, 60.0], one),
            "layer_eps_r": ("layer", [1.0, 10.0, 10.0, 16.0], one),
        },
        coords={"gate": GATES, "x": nm("x", X_NM), "y": nm("y", Y_NM), "z": nm("z", z),
                "z_mid": nm("z_mid", z_mid), "dot": [0, 1], "xy": ["x", "y"],
                "layer": ["vacuum", "gates", "spacer", "well"]},
        attrs={"gate_layer": "gates", "two_deg_depth_nm": 70.0},
    )


def unit_potentials() -> xr.Dataset:
    """Gaussian lever-arm maps: each gate raises phi under itself."""
    X, Y = np.meshgrid(X_NM, Y_NM)
    gate_x = [-100.0, -50.0, 0.0, 50.0, 100.0]
    phi = np.array([0.3 * np.exp(-((X - gx) ** 2 + Y**2) / (2 * 35.0**2)) for gx in gate_x])
    attrs = {"units": "V/V", "long_name": "phi"}
    return xr.Dataset(
        {"phi": (("gate", "y", "x"), phi, attrs),
         "phi0": (("y", "x"), np.zeros(X.shape), {"units": "V", "long_name": "phi0"})},
        coords={"gate": GATES, "x": nm("x", X_NM), "y": nm("y", Y_NM)},
    )


def double_well_potential() -> xr.DataArray:
    """Symmetric quartic double well (meV) with minima at x = +-50 nm, 5 nm grid."""
    x, y = np.arange(-120.0, 120.1, 5.0), np.arange(-60.0, 60.1, 5.0)
    V = 40.0 * ((x[None, :] / 50.0) ** 2 - 1) ** 2 + 0.02 * y[:, None] ** 2 - 300.0
    return xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x}, attrs={"units": "meV"})


def voltage_filter() -> VoltageFilter:
    """An SVM on GATES accepting where both plungers exceed 1 V."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 2, (300, 5))
    y = ((X[:, 1] > 1.0) & (X[:, 3] > 1.0)).astype(int)
    return VoltageFilter(C_grid=[10.0], gamma_grid=[0.5], class_weight_grid=["balanced"]).fit(
        X, y, gates=GATES)


def learning_curve(sizes: list[int]) -> xr.Dataset:
    n = len(sizes)
    one = {"units": "1", "long_name": "score"}
    scores = {k: ("train_size", np.linspace(0.5, 0.95, n), one)
              for k in ("accuracy", "rejection_success", "acceptance_success", "precision",
                        "balanced_accuracy")}
    return xr.Dataset(
        {**scores, "accepted_fraction": ("train_size", np.linspace(0.05, 0.02, n), one),
         "true_accepted_fraction": ((), 0.02, one)},
        coords={"train_size": sizes}, attrs={"n_test": 100},
    )


def study(accepted: np.ndarray, seed: int = 0) -> xr.Dataset:
    """A study dataset like study_dataset: t grows towards the 0.5 meV target."""
    rng = np.random.default_rng(seed)
    n = len(accepted)
    V = rng.uniform(-1, 2, (n, 5))
    t = np.where(accepted, 0.5 * 10 ** (-3 * rng.random(n)), np.nan)
    f = np.where(accepted, loss(np.nan_to_num(t), 0.5), PENALTY)
    best = int(np.argmin(f))
    return xr.Dataset(
        {"voltage": (("trial", "gate"), V), "pitch": ("trial", rng.uniform(95, 115, n)),
         "accepted": ("trial", accepted.astype(np.int8)), "t": (("trial", "bond"), t[:, None]),
         "loss": ("trial", f), "t_target": ("bond", [0.5]),
         "voltage_low": ("gate", np.full(5, -1.0)), "voltage_high": ("gate", np.full(5, 2.0)),
         "pitch_low": 95.0, "pitch_high": 115.0},
        coords={"trial": np.arange(n), "iteration": ("trial", np.arange(1, n + 1)),
                "gate": GATES, "bond": [0]},
        attrs={"study_name": "s-penalty-s0", "mode": "penalty", "sampler": "gp",
               "selected_trial": best},
    )


def chain(n_trials: int, accepted: bool, polish: bool = False) -> xr.Dataset:
    """Two bond steps of a 3-dot chain, and with ``polish`` the polish study after them."""
    gates = ["B0", "P0", "B1", "P1", "B2", "P2", "B3"]
    n_step = 3 if polish else 2
    rng = np.random.default_rng(1)
    shape = (n_step, n_trials, 2)
    t = rng.uniform(0.01, 0.5, shape) if accepted else np.full(shape, np.nan)
    free = np.array([[1, 1, 1, 1, 0, 0, 0], [0, 0, 0, 0, 0, 1, 1], [1, 0, 1, 0, 1, 1, 1]],
                    dtype=np.int8)[:n_step]
    tied_to = np.array([[-1, -1, -1, -1, 2, 1, 0], [-1] * 7, [-1] * 7])[:n_step]
    return xr.Dataset(  # step 0: B2 = B1, P2 = P0, B3 = B0
        {"t": (("step", "trial", "bond"), t),
         "accepted": (("step", "trial"), np.full((n_step, n_trials), int(accepted), np.int8)),
         "polish": ("step", np.array([0, 0, 1][:n_step], dtype=np.int8)),
         "free": (("step", "gate"), free), "tied_to": (("step", "gate"), tied_to),
         "n_trials": ("step", [n_trials] * n_step),
         "selected": ("step", [0, 1, 2][:n_step]), "t_target": ("bond", [0.3, 0.3]),
         "final_t": ("bond", t[-1, 1])},
        coords={"step": np.arange(n_step), "trial": np.arange(n_trials), "gate": gates,
                "bond": [0, 1], "dot": [0, 1, 2]},
        attrs={"within_tolerance": 0},
    )
