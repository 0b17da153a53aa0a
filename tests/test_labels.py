"""Tight-binding labels on analytic potentials (meV, default material)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose, assert_array_equal

from qdlib.hubbard.model import hubbard_parameters
from qdlib.material import Material
from qdlib.states import labels
from qdlib.states.labels import check_model, find_wells, label_potential, labels_from_raw
from qdlib.states.lcho import WellError
from qdlib.states.schrodinger import solve_states
from qdlib.states.sites import HubbardSettings, InvalidModel, judge, site_model

H_NM = 5.0
X_NM = np.arange(-150.0, 150.0 + H_NM / 2, H_NM)  # 61 x 41 nodes
Y_NM = np.arange(-100.0, 100.0 + H_NM / 2, H_NM)
XX, YY = np.meshgrid(X_NM, Y_NM)
CENTRES = [(-50.0, 0.0), (50.0, 0.0)]
MU = -150.0


def field(V: np.ndarray, x: np.ndarray = X_NM, y: np.ndarray = Y_NM) -> xr.DataArray:
    return xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x}, attrs={"units": "meV"})


def gauss(cx: float, cy: float = 0.0, *, depth: float = 400.0, s: float = 25.0) -> np.ndarray:
    return -depth * np.exp(-((XX - cx) ** 2 + (YY - cy) ** 2) / (2 * s**2))


def stadium(bump_meV: float = 0.0) -> np.ndarray:
    """Flat-bottomed well at -400 meV along y = 0, |x| <= 50 nm: one well under both centres."""
    d2 = np.maximum(np.abs(XX) - 50.0, 0.0) ** 2 + YY**2
    return -400.0 + 0.5 * d2 + bump_meV * np.exp(-(XX**2) / (2 * 10.0**2))


DOUBLE = gauss(-50) + gauss(50)


# A plaquette of four wells, 100 nm apart, numbered row by row (qdlib.layouts.arrays): top row 0, 1.
SQUARE = [(-50.0, 50.0), (50.0, 50.0), (-50.0, -50.0), (50.0, -50.0)]
LATTICE = [(0, 1), (2, 3), (0, 2), (1, 3)]  # qdlib.layouts.arrays.array_bonds((2, 2))


def test_a_plaquette_is_judged_on_its_lattice_bonds():
    four = sum(gauss(x, y) for x, y in SQUARE)
    w = find_wells(field(four), SQUARE, bonds=LATTICE)
    assert_array_equal(w.bonds, LATTICE)
    assert_allclose(w.saddle_meV, w.saddle_meV[0], rtol=1e-12)  # C4: one pass height
    assert w.separate()
    # The left column's wells joined by a trough, lowest midway: one well under dots 0, 2.
    left = np.hypot(XX + 50.0, np.maximum(np.abs(YY) - 50.0, 0.0))
    joined = (-400.0 * np.exp(-(left**2) / (2 * 25.0**2)) + gauss(-50, 0, depth=20, s=30)
              + gauss(50, 50) + gauss(50, -50))
    assert not find_wells(field(joined), SQUARE, bonds=LATTICE).separate()
    # Read as a chain 0-1-2-3 the merged pair (0, 2) is never compared: the wrong verdict.
    assert find_wells(field(joined), SQUARE).separate()
    r = label_potential(field(joined), SQUARE, bonds=LATTICE)
    assert not r.label_strict and not r.wells_separate
    # A dot outside every bond still needs its well.
    three = SQUARE[:3]
    no_third = gauss(*SQUARE[0]) + gauss(*SQUARE[1])
    assert not find_wells(field(no_third), three, bonds=[(0, 1)]).separate()
    with pytest.raises(ValueError, match="bonds must pair two different dots"):
        find_wells(field(four), SQUARE, bonds=[(0, 4)])


def test_symmetric_double_well_is_accepted():
    r = label_potential(field(DOUBLE), CENTRES)
    assert r.label_strict and r.label_paper and r.label
    assert not r.shortcut and r.wells_separate
    # Six states, three per well, all deep below mu: half the density in each disc.
    assert r.levels_meV.shape == (6,)
    assert r.levels_meV[-1] < MU - 150
    assert_allclose(r.p_j, [0.5, 0.5], atol=1e-3)
    assert_allclose(r.p, np.prod(r.p_j))
    assert_allclose(r.min_V_meV, DOUBLE.min())


def test_wells_and_saddle_of_symmetric_double_well():
    w = find_wells(field(DOUBLE), CENTRES)
    assert_allclose(w.position_nm, CENTRES)  # the wells' tails barely shift the minima
    assert_allclose(w.minimum_meV, DOUBLE[20, [20, 40]])
    # By symmetry the lowest pass is the origin, where V(0, y) is lowest.
    assert_allclose(w.saddle_meV, [DOUBLE[20, 30]])
    assert_allclose(w.barrier_meV, DOUBLE[20, 30] - DOUBLE[20, 20])
    assert w.separate() and not w.separate(min_barrier_meV=300.0)


def test_saddle_follows_an_off_axis_pass():
    """A wall along x = 0 with a gap at y = +40 nm: the pass is the gap, not the segment."""
    wall = 300.0 * (np.abs(XX) <= 5.0) * (np.abs(YY - 40.0) > 10.0)
    V = DOUBLE + wall
    w = find_wells(field(V), CENTRES)
    # Every crossing visits the column x = 0, where only the gap is open: the pass is the
    # lowest gap node on that column.
    gap = (XX == 0.0) & (np.abs(YY - 40.0) <= 10.0)
    assert_allclose(w.saddle_meV, [V[gap].min()], rtol=1e-14)
    segment_max = V[20, 20:41].max()  # the straight segment between the minima: the wall
    assert segment_max > w.saddle_meV[0] + 200.0


def test_saddle_uses_the_4_connected_couplings_of_the_hamiltonian():
    """A two-node wall whose gaps touch only diagonally does not open a pass."""
    wall = (XX == 0.0) | (XX == 5.0)
    gaps = ((XX == 0.0) & (YY == 40.0)) | ((XX == 5.0) & (YY == 45.0))
    V = DOUBLE + 300.0 * (wall & ~gaps)
    w = find_wells(field(V), CENTRES)
    assert w.saddle_meV[0] > V[gaps].max() + 200.0


def test_p_j_is_the_disc_fraction_of_the_mean_density():
    """Checked with a radius that cuts through the density (R = 15 nm, l ~ 7 nm)."""
    r = label_potential(field(DOUBLE), CENTRES, radius_nm=15.0)
    res = solve_states(field(DOUBLE), n_states=6)
    density = np.mean(res.states**2, axis=0) * H_NM**2
    expected = [density[(XX - cx) ** 2 + (YY - cy) ** 2 <= 15.0**2].sum() for cx, cy in CENTRES]
    assert_allclose(r.p_j, expected, rtol=1e-10)
    assert 0.3 < r.p_j[0] < 0.49  # the disc cuts the p-like excited states


def test_single_well_is_rejected():
    r = label_potential(field(gauss(-50)), CENTRES)
    assert not r.label_strict and not r.label_paper
    assert r.p_j[1] < 1e-6 and r.p < 0.05
    assert np.isnan(r.wells.minimum_meV[1]) and not r.wells_separate


def test_double_well_above_mu_is_rejected_by_the_shortcut():
    V = -100.0 + 0.1 * DOUBLE  # min V = -140 meV >= mu
    r = label_potential(field(V), CENTRES)
    assert r.shortcut and not r.label_strict and not r.label_paper
    assert np.all(np.isnan(r.levels_meV)) and np.all(np.isnan(r.p_j))
    assert r.wells_separate  # the potential quantities are kept even when not solved


def test_double_well_whose_sixth_level_is_above_mu_is_rejected():
    V = gauss(-50, depth=170.0) + gauss(50, depth=170.0)  # min V -170 meV < mu
    r = label_potential(field(V), CENTRES)
    assert not r.shortcut and r.wells_separate
    assert r.levels_meV[0] < MU < r.levels_meV[-1]
    assert r.p > 0.05
    assert not r.label_strict and not r.label_paper


def test_shortcut_agrees_with_the_full_computation_just_above_mu():
    V = field(DOUBLE - DOUBLE.min() + MU + 0.01)  # min V = mu + 0.01 meV
    short = label_potential(V, CENTRES)
    assert short.shortcut
    full = solve_states(V, n_states=6)
    assert full.energies_meV[0] > MU
    density = np.sum(full.states**2, axis=0) * H_NM**2 / 6
    p_j = [density[(XX - cx) ** 2 + (YY - cy) ** 2 <= 50.0**2].sum() for cx, cy in CENTRES]
    assert_allclose(p_j, [0.5, 0.5], atol=1e-3)  # the full solve would pass (a)...
    strict, paper = labels_from_raw(full.energies_meV, p_j, short.min_V_meV, short.wells_separate)
    # ...and fails (b), as the shortcut says without solving.
    assert (bool(strict), bool(paper)) == (short.label_strict, short.label_paper) == (False, False)


def test_well_far_from_its_centre_at_the_window_edge_is_rejected():
    r = label_potential(field(gauss(-50) + gauss(140)), CENTRES)
    assert not r.label_strict and not r.label_paper
    assert r.p_j[1] < 1e-6  # the density sits 90 nm from the second centre
    assert np.isnan(r.wells.minimum_meV[1])


@pytest.mark.parametrize(
    ("bottom", "centre"),
    [((150.0, 0.0), (120.0, 0.0)), ((160.0, 0.0), (120.0, 0.0)), ((50.0, 100.0), (50.0, 70.0))],
    ids=["on-x-edge", "beyond-x-edge", "on-y-edge"],
)
def test_well_cut_by_the_window_edge_is_rejected_by_strict(bottom, centre):
    """The second well's bottom is on or past the edge: its states are pressed on the wall.

    The density can still sit within R of the centre (the paper label may accept: it does
    for the bottom on the x edge), but there is no interior minimum, so no well of its own.
    """
    r = label_potential(field(gauss(-50) + gauss(*bottom)), [(-50.0, 0.0), centre])
    assert not r.label_strict and not r.wells_separate
    assert np.isnan(r.wells.minimum_meV[1])
    if bottom == (150.0, 0.0):
        assert r.label_paper and r.p_j[1] > 0.4


def test_centre_outside_the_window_is_rejected():
    r = label_potential(field(DOUBLE), [(-50.0, 0.0), (200.0, 0.0)])
    assert not r.label_strict and not r.label_paper
    assert r.p_j[1] < 1e-12 and np.isnan(r.wells.position_nm[1]).all()


@pytest.mark.parametrize(
    "V",
    [stadium(), gauss(-30, s=30.0) + gauss(30, s=30.0)],
    ids=["flat-bottom", "one-minimum-between"],
)
def test_merged_double_well_rejected_by_strict_accepted_by_paper(V):
    r = label_potential(field(V), CENTRES)
    assert r.label_paper and not r.label_strict
    assert not r.label  # strict is the default
    assert label_potential(field(V), CENTRES, strict=False).label
    assert not r.wells_separate
    assert_allclose(r.wells.barrier_meV, [0.0], atol=0)


def test_small_barrier_separates_unless_below_min_barrier():
    V = stadium(bump_meV=3.0)
    r = label_potential(field(V), CENTRES)
    assert r.label_strict and r.label_paper
    # Pass at the bump top x = 0; minima at the plateau ends x = +-50 nm, where the bump's
    # tail is 3 exp(-12.5) meV.
    assert_allclose(r.wells.position_nm, CENTRES)
    assert_allclose(r.wells.barrier_meV, [V[20, 30] - V[20, 20]], rtol=1e-12)
    assert_allclose(r.wells.barrier_meV, [3.0], rtol=1e-5)
    r5 = label_potential(field(stadium(bump_meV=3.0)), CENTRES, min_barrier_meV=5.0)
    assert r5.label_paper and not r5.label_strict


def test_three_dots_use_the_product_of_the_fractions():
    x = np.arange(-200.0, 200.0 + H_NM / 2, H_NM)
    X, Y = np.meshgrid(x, Y_NM)
    V = sum(-400.0 * np.exp(-((X - c) ** 2 + Y**2) / (2 * 25.0**2)) for c in (-100, 0, 100))
    centres = [(-100.0, 0.0), (0.0, 0.0), (100.0, 0.0)]
    # n0 = 9 fills shells 0 and 1 of every dot (n0 = 6 would fill the middle one more).
    r = label_potential(field(V, x=x), centres, n0=9, p0=0.01)
    assert r.p_j.shape == (3,) and r.wells.saddle_meV.shape == (2,)
    assert_allclose(r.p_j, [1 / 3, 1 / 3, 1 / 3], atol=1e-3)
    assert r.label_strict
    # Even a perfect chain has p = N^-N: 0.037 for N = 3, below the paper's p0 = 0.05.
    assert not label_potential(field(V, x=x), centres, n0=9).label_paper


# ----------------------------------------------------------------- the N-site model label

def test_symmetric_double_well_holds_the_two_site_model():
    c = check_model(field(DOUBLE), CENTRES)
    assert c.valid and c.reason == ""
    assert c.projection_weight.shape == (2,) and np.all(c.projection_weight > 0.99)
    assert c.min_projection_weight == c.projection_weight.min()


def test_dot_detuned_past_its_orbital_spacing_passes_strict_but_holds_no_model():
    """The right well 30 meV shallower, more than the 25 meV s-p spacing: the two lowest states
    are the left dot's s- and p-orbitals. The wells are separate, the levels deep below mu and
    the density shared (p = 0.83 x 0.17), so the strict label accepts; there is no two-site
    model, and BO's construction refuses it."""
    V = field(gauss(-50) + gauss(50, depth=370.0))
    r = label_potential(V, CENTRES)
    assert r.label_strict and r.label_paper
    s_left, p_left, right = r.levels_meV[0], r.levels_meV[1], r.levels_meV[3]
    assert right - s_left > p_left - s_left > 20.0  # the right s-level is above the left p
    c = check_model(V, CENTRES)
    assert not c.valid and "lowest states" in c.reason
    assert c.projection_weight[0] > 0.99 and c.projection_weight[1] < 1e-6
    assert c.min_projection_weight < 0.9
    with pytest.raises(InvalidModel) as info:
        site_model(V, CENTRES, material=Material()).require()
    assert info.value.verdict.reason == c.reason


def test_detuning_below_the_orbital_spacing_keeps_the_model():
    c = check_model(field(gauss(-50) + gauss(50, depth=380.0)), CENTRES)
    assert c.valid and np.all(c.projection_weight > 0.99)


def test_missing_well_is_an_invalid_model_without_weights():
    c = check_model(field(gauss(-50)), CENTRES)
    assert not c.valid and "no local minimum" in c.reason
    assert np.all(np.isnan(c.projection_weight)) and np.isnan(c.min_projection_weight)


def test_model_check_uses_the_settings_threshold():
    """One flat-bottomed well under both centres: each centre's s-orbital keeps 0.66 of its
    weight in the two lowest states."""
    V = field(stadium())
    assert not check_model(V, CENTRES).valid  # the default 0.9
    c = check_model(V, CENTRES, settings=HubbardSettings(min_projection_weight=0.5))
    assert c.valid and 0.5 < c.min_projection_weight < 0.9


def test_model_check_propagates_numerical_and_input_errors(monkeypatch):
    with pytest.raises(ValueError) as info:
        check_model(field(np.where(XX > 140.0, np.nan, DOUBLE)), CENTRES)
    assert not isinstance(info.value, WellError)

    def fail(*args, **kwargs):
        raise np.linalg.LinAlgError("eigh did not converge")

    monkeypatch.setattr(labels, "site_model", fail)
    with pytest.raises(np.linalg.LinAlgError):
        check_model(field(DOUBLE), CENTRES)


POTENTIALS = {
    "double": DOUBLE,
    "shallow": gauss(-50, depth=170.0) + gauss(50, depth=170.0),
    "above-mu": -100.0 + 0.1 * DOUBLE,
    "stadium": stadium(),
    "bumped-stadium": stadium(bump_meV=3.0),
    "single": gauss(-50),
}


@pytest.mark.parametrize(
    ("p0", "mu_meV", "n_accepted"),
    [(0.05, -150.0, 2), (0.3, -150.0, 0), (0.2, -360.0, 1), (0.05, -400.0, 0)],
)
def test_relabelling_from_raw_equals_fresh_evaluation(p0, mu_meV, n_accepted):
    base = [label_potential(field(V), CENTRES) for V in POTENTIALS.values()]
    strict, paper = labels_from_raw(
        np.stack([r.levels_meV for r in base]),
        np.stack([r.p_j for r in base]),
        np.array([r.min_V_meV for r in base]),
        np.array([r.wells_separate for r in base]),
        p0=p0,
        mu_meV=mu_meV,
    )
    fresh = [label_potential(field(V), CENTRES, p0=p0, mu_meV=mu_meV) for V in POTENTIALS.values()]
    assert_array_equal(strict, [r.label_strict for r in fresh])
    assert_array_equal(paper, [r.label_paper for r in fresh])
    assert np.count_nonzero(strict) == n_accepted  # the thresholds do change the labels


def test_relabelling_a_shortcut_sample_above_its_min_V_raises():
    r = label_potential(field(-100.0 + 0.1 * DOUBLE), CENTRES)
    with pytest.raises(ValueError, match="need an eigensolve"):
        labels_from_raw(r.levels_meV, r.p_j, r.min_V_meV, r.wells_separate, mu_meV=-100.0)


def test_results_are_read_only_numbers():
    r = label_potential(field(DOUBLE), CENTRES)
    with pytest.raises(ValueError):
        r.levels_meV[0] = 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"centres_nm": [(0.0, 0.0)]}, "N >= 2"),
        ({"centres_nm": [0.0, 1.0, 2.0]}, "shape"),
        ({"centres_nm": [(0.0, np.nan), (1.0, 0.0)]}, "NaN"),
        ({"n0": 0}, "n0"),
        ({"p0": 1.5}, "p0"),
        ({"radius_nm": 0.0}, "radius_nm"),
        ({"min_barrier_meV": -1.0}, "min_barrier_meV"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    args = {"centres_nm": CENTRES, **kwargs}
    with pytest.raises(ValueError, match=match):
        label_potential(field(DOUBLE), **args)


def test_the_verdict_applies_the_floor_once_and_reports_the_margin():
    low = judge([0.95, 0.89], 0.9)
    assert not low.valid and low.margin == pytest.approx(-0.01)
    assert "dot(s) [1]" in low.reason and "min_projection_weight = 0.9" in low.reason
    high = judge([0.95, 0.91], 0.9)
    assert high.valid and high.reason == "" and high.margin == pytest.approx(0.01)
    assert judge([0.1, 0.2], 0.0).valid  # floor 0: the check is off
    assert not judge([0.95, np.nan], 0.9).valid  # a weight not computed is no weight above it


def test_a_missing_well_is_a_verdict_not_an_error():
    model = site_model(field(gauss(-50)), CENTRES, material=Material())
    assert model.dots is None and model.oscillators == ()
    v = model.verdict
    assert not v.valid and not v.weighed and np.isnan(v.margin)
    with pytest.raises(InvalidModel) as info:
        model.require()
    assert info.value.verdict is v and info.value.projection_weight is None


def test_a_valid_model_carries_its_verdict_into_the_hubbard_parameters():
    V = field(DOUBLE)
    model = site_model(V, CENTRES, material=Material())
    hp = hubbard_parameters(V, centres_nm=CENTRES, material=Material(),
                            settings=HubbardSettings(coulomb="fourier"))
    assert model.verdict.valid and hp.verdict.valid
    np.testing.assert_array_equal(hp.verdict.projection_weight, model.dots.projection_weight)
    assert hp.verdict.margin == pytest.approx(hp.projection_weight.min() - 0.9)
