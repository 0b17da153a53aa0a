"""Pitch by translation of the single-dot strips of a nominal potential."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose, assert_array_equal

from qdlib.electrostatics.translation import translate_pitch
from qdlib.material import Material
from qdlib.states.lcho import dot_hamiltonian, fit_oscillators

MAT = Material()
H = 4.0  # nm


def gaussian_wells(
    centres_x: list[float],
    *,
    depths_meV: list[float] | None = None,
    sigma_nm: float = 25.0,
    tilt_meV_per_nm: float = 0.0,
    half_x: float = 200.0,
    half_y: float = 80.0,
) -> xr.DataArray:
    """``-sum_j D_j exp(-|r - c_j|^2 / 2 s^2) + tilt x`` (meV) on a grid of spacing H."""
    x = np.arange(-half_x, half_x + H / 2, H)
    y = np.arange(-half_y, half_y + H / 2, H)
    X, Y = np.meshgrid(x, y)
    depths = depths_meV or [20.0] * len(centres_x)
    V = tilt_meV_per_nm * X
    for cx, d in zip(centres_x, depths, strict=True):
        V = V - d * np.exp(-((X - cx) ** 2 + Y**2) / (2 * sigma_nm**2))
    return xr.DataArray(
        V, dims=("y", "x"), coords={"y": y, "x": x}, attrs={"units": "meV", "long_name": "V"}
    )


def centres(xs: list[float]) -> np.ndarray:
    return np.column_stack([xs, np.zeros(len(xs))])


def max_step(V: xr.DataArray) -> float:
    return float(np.max(np.abs(np.diff(V.values, axis=1))))


def hopping(V: xr.DataArray, c: np.ndarray) -> float:
    fit = fit_oscillators(V, c, material=MAT)
    return float(dot_hamiltonian(V, fit, material=MAT, source="grid").t_meV[0, 1])


# ------------------------------------------------------------------------ identity, exactness


@pytest.mark.parametrize("xs", [[-40.0, 40.0], [-90.0, -10.0, 75.0]])
def test_nominal_pitch_is_the_identity(xs: list[float]) -> None:
    V = gaussian_wells(xs, tilt_meV_per_nm=0.01)
    out = translate_pitch(V, centres(xs), np.diff(xs))
    assert_array_equal(out.potential.values, V.values)  # bit for bit
    assert_array_equal(out.centres_nm, centres(xs))
    assert out.potential.attrs == V.attrs
    assert out.potential.dims == ("y", "x")


def test_nominal_pitch_is_the_identity_for_any_centres() -> None:
    """Centres off the grid (an image design's, given to 0.1 nm): the new centres and joins
    then carry round-off, and a' = a must still give the nominal potential bit for bit."""
    rng = np.random.default_rng(0)
    for _ in range(40):
        xs = np.sort(rng.uniform(-150.0, 150.0, 3).round(1))
        if np.min(np.diff(xs)) < 40.0:
            continue
        V = gaussian_wells(xs.tolist(), depths_meV=[20.0, 26.0, 14.0], half_x=260.0,
                           tilt_meV_per_nm=0.02)
        out = translate_pitch(V, centres(xs.tolist()), np.diff(xs))
        assert_array_equal(out.potential.values, V.values)


def test_whole_step_shifts_copy_columns() -> None:
    """a = a_nom + 2h: each strip moves one node; the gap holds the barrier-top column."""
    V = gaussian_wells([-40.0, 40.0], depths_meV=[20.0, 17.0])
    out = translate_pitch(V, centres([-40.0, 40.0]), 80.0 + 2 * H).potential.values
    i0 = int(np.flatnonzero(V.x.values == 0.0)[0])  # the nominal midpoint is a node
    v = V.values
    assert_array_equal(out[:, : i0 - 1], v[:, 1:i0])
    assert_array_equal(out[:, i0 - 1 : i0 + 2], np.repeat(v[:, i0 : i0 + 1], 3, axis=1))
    assert_array_equal(out[:, i0 + 2 :], v[:, i0 + 1 : -1])


def test_window_does_not_move_with_the_outer_strips() -> None:
    """a = a_nom - 2h: the outer strips move inward by h; the edge column is held."""
    V = gaussian_wells([-40.0, 40.0])
    out = translate_pitch(V, centres([-40.0, 40.0]), 80.0 - 2 * H).potential
    assert_array_equal(out.x.values, V.x.values)
    assert_array_equal(out.y.values, V.y.values)
    for edge, inner in ((0, 1), (-1, -2)):
        assert_array_equal(out.values[:, edge], V.values[:, edge])
        assert_array_equal(out.values[:, inner], V.values[:, edge])


# ------------------------------------------------------------------------------- continuity


@pytest.mark.parametrize("pitch", [61.3, 73.0, 80.0 + 0.37 * H, 97.9, 131.0])
def test_symmetric_join_is_continuous(pitch: float) -> None:
    """Mirror-symmetric barrier: cut and hold both join without a step."""
    V = gaussian_wells([-40.0, 40.0])
    out = translate_pitch(V, centres([-40.0, 40.0]), pitch).potential
    # Sub-grid shifts sample the slope at other phases: 1 % slack, far below any jump.
    assert max_step(out) <= max_step(V) * 1.01
    # At the join (x = 0) the steps are those of the nominal barrier top, not a jump.
    join = int(np.searchsorted(V.x.values, 0.0))
    top = np.abs(np.diff(V.values, axis=1))[:, join - 5 : join + 5]
    steps = np.abs(np.diff(out.values, axis=1))[:, join - 1 : join + 1]
    assert np.all(steps <= top.max(axis=1, keepdims=True) * 1.01 + 1e-12)
    # The barrier top (value at the new midpoint, x = 0) is held for a > a_nom.
    if pitch > 80.0:
        assert_allclose(out.sel(x=0.0).values, V.sel(x=0.0).values, rtol=0, atol=1e-12)


@pytest.mark.parametrize("pitch", [55.0, 66.6, 79.0])
def test_asymmetric_cut_jumps_at_most_by_the_removed_variation(pitch: float) -> None:
    """A tilted, unequal pair: the step at the join is bounded by what the cut removed."""
    c = centres([-40.0, 40.0])
    V = gaussian_wells([-40.0, 40.0], depths_meV=[22.0, 15.0], tilt_meV_per_nm=0.03)
    out = translate_pitch(V, c, pitch).potential
    x = V.x.values
    removed = V.values[:, (x >= -40.0 + pitch / 2 - H) & (x <= 40.0 - pitch / 2 + H)]
    bound = np.max(removed.max(axis=1) - removed.min(axis=1))
    steps = np.abs(np.diff(out.values, axis=1))
    # Away from the join the steps are those of the shifted strips.
    join = np.searchsorted(x, 0.0)
    assert np.max(steps[:, join - 1 : join + 1]) <= bound + max_step(V)
    assert np.max(np.delete(steps, [join - 1, join], axis=1)) <= max_step(V) * 1.01


def test_widened_gap_is_continuous_for_any_barrier() -> None:
    V = gaussian_wells([-40.0, 40.0], depths_meV=[22.0, 15.0], tilt_meV_per_nm=0.03)
    out = translate_pitch(V, centres([-40.0, 40.0]), 103.7).potential
    assert max_step(out) <= max_step(V) * 1.01


def test_mirror_symmetric_chain_stays_symmetric_with_joins_on_nodes() -> None:
    """Three dots, the middle one deeper: each barrier is lopsided, the whole is mirror
    symmetric. At a = 80 and 88 nm the joins fall on nodes (x = +-40, +-44 nm); each must take
    the mean of its two strips, not the strip on one side (which made the two bonds of a
    symmetric 3-dot model chain differ, docs/design.md "Chains")."""
    xs = [-100.0, 0.0, 100.0]
    V = gaussian_wells(xs, depths_meV=[20.0, 26.0, 20.0], half_x=260.0)
    for pitch in (80.0, 81.3, 88.0):
        out = translate_pitch(V, centres(xs), pitch).potential.values
        assert_allclose(out, out[:, ::-1], rtol=0, atol=1e-9)


def test_a_node_is_continuous_in_pitch_as_a_join_crosses_it() -> None:
    """A lopsided, tilted chain cut to smaller pitches: as ``a_0`` sweeps 85 -> 95 nm the
    first join moves across nodes. Every node must move by no more than the strips' shift
    allows, ``|dV/dx| da`` per step, with no jump where a node changes strip."""
    xs = [-100.0, 0.0, 100.0]
    V = gaussian_wells(xs, depths_meV=[20.0, 26.0, 14.0], tilt_meV_per_nm=0.02, half_x=260.0)
    pitches = np.linspace(85.0, 95.0, 401)
    frames = np.array([translate_pitch(V, centres(xs), [a, 90.0]).potential.values
                       for a in pitches])
    step = np.abs(np.diff(frames, axis=0)).max()
    assert step <= 2.0 * max_step(V) / H * (pitches[1] - pitches[0])


# ------------------------------------------------------------------------------------ physics


def test_hopping_falls_monotonically_with_pitch() -> None:
    """Sub-grid pitch steps (0.45 h): |t| strictly decreasing, no staircase, no plateau."""
    xs = [-40.0, 40.0]
    V = gaussian_wells(xs)
    pitches = 80.0 + H * np.arange(-6, 10) * 0.45
    t = []
    for a in pitches:
        out = translate_pitch(V, centres(xs), a)
        t.append(hopping(out.potential, out.centres_nm))
    t = np.abs(t)
    assert np.all(np.diff(t) < 0), t
    assert_allclose(t[6], abs(hopping(V, centres(xs))), rtol=1e-12)  # a = a_nom
    # Smooth in a: second differences stay far below first differences.
    assert np.max(np.abs(np.diff(np.log(t), 2))) < 0.2 * np.min(np.abs(np.diff(np.log(t))))


def test_chain_with_one_pitch_a_bond() -> None:
    xs = [-90.0, -10.0, 75.0]
    V = gaussian_wells(xs, half_x=260.0)
    out = translate_pitch(V, centres(xs), [70.3, 101.1])
    new = out.centres_nm
    assert_allclose(np.diff(new[:, 0]), [70.3, 101.1], rtol=1e-12)
    assert_allclose(new[:, 0].mean(), np.mean(xs), atol=1e-12)  # centroid kept
    assert_array_equal(new[:, 1], 0.0)
    # Each well moved rigidly with its dot.
    fit_old = fit_oscillators(V, centres(xs), material=MAT)
    fit_new = fit_oscillators(out.potential, new, material=MAT)
    for o, n, d in zip(fit_old, fit_new, new[:, 0] - xs, strict=True):
        assert_allclose(n.x_nm - o.x_nm, d, atol=0.05 * H)
        assert_allclose(n.hbar_wu_meV, o.hbar_wu_meV, rtol=2e-2)
    # Near each new centre the potential is the nominal one, shifted.
    for c_new, c_old in zip(new[:, 0], xs, strict=True):
        near = V.sel(x=slice(c_old - 12, c_old + 12))
        moved = out.potential.interp(x=near.x.values + (c_new - c_old), method="cubic")
        assert_allclose(moved.values, near.values, atol=2e-3 * 20.0)


# -------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("pitch", "match"),
    [
        (-10.0, "finite and > 0"),
        (0.0, "finite and > 0"),
        (np.nan, "finite and > 0"),
        (35.0, "overlap"),  # below half the nominal 80 nm
        ([80.0, 80.0], "one pitch or 1"),
        (420.0, "outside the window"),
    ],
)
def test_bad_pitch_raises(pitch: object, match: str) -> None:
    V = gaussian_wells([-40.0, 40.0])
    with pytest.raises(ValueError, match=match):
        translate_pitch(V, centres([-40.0, 40.0]), pitch)  # type: ignore[arg-type]


def test_bad_centres_or_potential_raise() -> None:
    V = gaussian_wells([-40.0, 40.0])
    with pytest.raises(ValueError, match="increasing"):
        translate_pitch(V, centres([40.0, -40.0]), 80.0)
    with pytest.raises(ValueError, match="N >= 2"):
        translate_pitch(V, centres([0.0]), 80.0)
    with pytest.raises(ValueError, match="finite"):
        translate_pitch(V, [[-40.0, np.nan], [40.0, 0.0]], 80.0)
    with pytest.raises(ValueError, match="NaN"):
        translate_pitch(V.where(V.x < 100), centres([-40.0, 40.0]), 80.0)
    with pytest.raises(ValueError, match="min_pitch_fraction"):
        translate_pitch(V, centres([-40.0, 40.0]), 80.0, min_pitch_fraction=0.0)
