"""Warm-start points of a study, from the training set (qdlib.tuning.warm_start)."""

import numpy as np
import pytest
import xarray as xr

from qdlib.tuning.space import PITCH
from qdlib.tuning.warm_start import chain_warm_start, tunnel_barrier_meV, warm_start_points

GATES = ["B0", "P0", "B1", "P1", "B2"]


def trainset(well_minimum, saddle, label) -> xr.Dataset:
    n = len(label)
    return xr.Dataset(
        {
            "voltage": (("sample", "gate"), np.arange(5 * n, dtype=float).reshape(n, 5) / 100),
            "well_minimum": (("sample", "dot"), np.asarray(well_minimum, dtype=float)),
            "saddle": (("sample", "pair"), np.asarray(saddle, dtype=float)),
            "label_strict": ("sample", np.asarray(label, dtype=np.int8)),
        },
        coords={"gate": GATES},
    )


def test_barrier_is_the_pass_above_the_deeper_well():
    wells = [[-10.0, -4.0], [-3.0, -3.0], [np.nan, -5.0]]
    ds = trainset(wells, [[-1.0], [2.0], [np.nan]], [1, 1, 0])
    # 9 meV above the deeper (-10) well, though only 3 above the shallower one; no well: inf
    np.testing.assert_array_equal(tunnel_barrier_meV(ds), [9.0, 5.0, np.inf])


def test_three_dot_barrier_is_the_highest_pair():
    ds = xr.Dataset(
        {
            "well_minimum": (("sample", "dot"), [[-10.0, -8.0, -9.0]]),
            "saddle": (("sample", "pair"), [[-2.0, -6.0]]),
        }
    )
    np.testing.assert_array_equal(tunnel_barrier_meV(ds), [8.0])


def test_warm_start_draws_only_low_barrier_accepted_samples():
    n = 100
    barrier = np.linspace(1.0, 100.0, n)[::-1]  # sample 99 has the lowest barrier
    label = np.ones(n, dtype=int)
    label[::3] = 0
    ds = trainset(np.stack([-barrier, -barrier], axis=1), np.zeros((n, 1)), label)
    accepted = np.flatnonzero(label == 1)
    lowest = set(accepted[np.argsort(barrier[accepted])[:7]].tolist())  # ceil(0.1 * 66)
    for seed in range(5):
        points = warm_start_points(
            ds, n=4, label="strict", pitch_nm=105.0, seed=seed, lowest_barrier_fraction=0.1
        )
        assert len(points) == 4
        rows = {round(p["B0"] * 100) // 5 for p in points}
        assert rows <= lowest and len(rows) == 4
        assert all(p[PITCH] == 105.0 for p in points)
        assert [p["P1"] - p["B0"] for p in points] == pytest.approx([0.03] * 4)
    again = warm_start_points(ds, n=4, label="strict", pitch_nm=105.0, seed=3,
                              lowest_barrier_fraction=0.1)
    assert again == warm_start_points(ds, n=4, label="strict", pitch_nm=105.0, seed=3,
                                      lowest_barrier_fraction=0.1)
    # fraction 1 draws from every accepted sample; never a rejected one
    rows = {
        round(p["B0"] * 100) // 5
        for seed in range(20)
        for p in warm_start_points(ds, n=10, label="strict", pitch_nm=1.0, seed=seed)
    }
    assert rows <= set(accepted.tolist()) and len(rows) > 40


def test_warm_start_keeps_at_least_n_candidates_and_checks_fraction():
    ds = trainset(np.full((10, 2), -5.0), np.zeros((10, 1)), np.ones(10))
    points = warm_start_points(ds, n=6, label="strict", pitch_nm=1.0, seed=0,
                               lowest_barrier_fraction=0.01)
    assert len(points) == 6
    assert warm_start_points(ds, n=0, label="strict", pitch_nm=1.0, seed=0) == []
    with pytest.raises(ValueError, match="lowest_barrier_fraction"):
        warm_start_points(ds, n=2, label="strict", pitch_nm=1.0, seed=0,
                          lowest_barrier_fraction=0.0)


class PlungerAboveBarriers:
    """Stand-in SVM: accepts windows whose plungers exceed both neighbouring barriers."""

    def decision_function(self, windows, gates=None):
        B0, P0, B1, P1, B2 = np.asarray(windows).T
        return np.minimum.reduce([P0 - B0, P0 - B1, P1 - B1, P1 - B2])


def test_chain_warm_start_steps():
    rng = np.random.default_rng(0)
    n = 200
    ds = trainset(-rng.uniform(1, 50, (n, 2)), np.zeros((n, 1)), rng.integers(0, 2, n))
    ds["voltage"].values[:] = rng.uniform(-2, 2, (n, 5))
    start = chain_warm_start(ds, PlungerAboveBarriers().decision_function, n=5, label="strict",
                             pitch_nm=105.0, seed=7, lowest_barrier_fraction=0.5)
    chain_V = np.array([-1.0, 1.0, 0.5, 1.2, -1.5, 0.0, 0.0])  # B0 P0 B1 P1 B2 P2 B3
    step0 = start(0, chain_V, np.array([105.0, 105.0]))
    assert len(step0) == 5 and all(set(p) == {*GATES, PITCH} for p in step0)
    # step 0: among the 10 lowest-barrier accepted samples with B2 closest to B1
    accepted_rows = np.flatnonzero(ds["label_strict"].values == 1)
    barrier = tunnel_barrier_meV(ds)[accepted_rows]
    low = accepted_rows[np.argsort(barrier)[: int(np.ceil(0.5 * accepted_rows.size))]]
    V = ds["voltage"].values
    closest = low[np.argsort(np.abs(V[low, 4] - V[low, 2]))[:10]]
    assert {tuple(p[g] for g in GATES) for p in step0} <= {tuple(V[r]) for r in closest}
    step1 = start(1, chain_V, np.array([98.0, 105.0]))
    assert len(step1) == 5
    # first the mirror image of bond 0 about dot 1: P2 = P0, B3 = B0, a_1 = a_0
    assert step1[0] == {"P2": 1.0, "B3": -1.0, PITCH: 98.0}
    samples = ds["voltage"].values
    accepted = ds["label_strict"].values == 1
    for p in step1[1:]:
        assert set(p) == {"P2", "B3", PITCH} and p[PITCH] == 98.0  # the bond before
        row = np.flatnonzero((samples[:, 3] == p["P2"]) & (samples[:, 4] == p["B3"]))
        assert row.size == 1 and accepted[row[0]]
        window = [[*chain_V[2:5], p["P2"], p["B3"]]]
        assert PlungerAboveBarriers().decision_function(window)[0] > 0
    assert start(1, chain_V, np.array([98.0, 105.0])) == step1  # seeded
