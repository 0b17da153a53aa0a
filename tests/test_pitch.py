"""Pitch by re-placed gates: the stack's knots, its spline, and the BO's pitch box.

The analytic references are the synthetic model chain of ``tests/test_hubbard.py`` (Gaussian
gates at any pitch: the "re-placed" potential is known everywhere) and, for the issue's claim,
Poisson solves of the model design with its gates re-placed at each pitch.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose
from test_hubbard import MAT, PITCH, Z0, chain_stack, fixed_chain

from qdlib.electrostatics.pitch import PitchStack, at_pitch, read_units
from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.unit_potentials import at_nodes_of, unit_potentials
from qdlib.hubbard.model import hubbard_parameters
from qdlib.layouts.design import pitch_designs
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.heterostructure import Heterostructure
from qdlib.layouts.pitches import PitchPlan, stack_pitches
from qdlib.layouts.shapes import model_design
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch
from qdlib.tuning.physics import DotArray

KNOTS = [60.0, 65.0, 70.0, 75.0, 80.0, 85.0]
FOURIER = HubbardSettings(coulomb="fourier", n_shell=6)


def test_knots_span_the_box_and_hold_the_nominal_pitch() -> None:
    assert stack_pitches([90.0, 130.0], 105.0, 10.0) == (90.0, 100.0, 105.0, 110.0, 120.0, 130.0)
    assert stack_pitches([90.0, 130.0], 105.0, 15.0) == (90.0, 105.0, 120.0, 130.0)
    assert stack_pitches([95.0, 115.0], 105.0, 10.0) == (95.0, 105.0, 115.0)
    # The nominal pitch is always a knot: what pitch None means, the design itself.
    assert stack_pitches([90.0, 100.0], 105.0, 10.0) == (90.0, 100.0, 105.0)
    assert stack_pitches([100.0, 100.0], 105.0, 10.0) == (100.0, 105.0)  # a fixed pitch
    assert stack_pitches([105.0, 105.0], 105.0, 10.0) == (105.0,)
    # A grid knot within s/4 of the nominal would amplify the solves' noise: dropped.
    assert stack_pitches([90.0, 130.0], 100.5, 10.0) == (90.0, 100.5, 110.0, 120.0, 130.0)
    assert stack_pitches([90.0, 130.0], 131.0, 10.0) == (90.0, 100.0, 110.0, 120.0, 131.0)
    for bounds, spacing in (([0.0, 100.0], 10.0), ([110.0, 100.0], 10.0), ([90.0, 130.0], 0.0)):
        with pytest.raises(ValueError, match="pitch"):
            stack_pitches(bounds, 105.0, spacing)


def test_a_model_design_names_its_knots() -> None:
    spec = {"kind": "model", "pitch_nm": 105.0}
    bo = {"pitch_method": "replaced", "pitch_bounds_nm": [95.0, 115.0], "pitch_spacing_nm": 10.0}
    assert pitch_designs("m", spec, bo) == {95.0: "m-p0", 105.0: "m", 115.0: "m-p2"}
    assert pitch_designs("m", spec, bo | {"pitch_method": "translation"}) == {}
    assert pitch_designs("m", {"kind": "image"}, bo) == {}  # drawn gates stay where drawn
    assert pitch_designs("m", spec, bo | {"pitch_bounds_nm": [105.0, 105.0]}) == {}
    assert pitch_designs("m", spec, bo | {"pitch_bounds_nm": [100.0, 100.0]}) == {
        100.0: "m-p0", 105.0: "m"}  # a fixed pitch away from the nominal is solved there
    assert pitch_designs("m", spec, None) == {}


def test_the_stack_is_its_solves_at_the_knots_and_smooth_between() -> None:
    stack = chain_stack(KNOTS)
    for a in KNOTS:
        unit, centres = stack.at(a)
        assert np.array_equal(unit["phi"].values, fixed_chain(a)["phi"].values)  # bit for bit
        assert_allclose(centres, [[-a / 2, 0.0], [a / 2, 0.0]], atol=0)
    # Between knots: the centres are linear in a, which the spline keeps.
    assert_allclose(stack.at(72.3)[1], [[-36.15, 0.0], [36.15, 0.0]], atol=1e-12)
    # A cubic spline: halving the knot spacing cuts the error at the midpoints by more than 10
    # (16 for a smooth cubic; a linear interpolation would give 4). Measured from 10 nm to
    # 5 nm and 2.5 nm: 8.1e-3, 4.6e-4, 2.9e-5 V/V.
    errors = []
    for step in (10.0, 5.0):
        knots = np.arange(60.0, 90.0 + step / 2, step)
        coarse = chain_stack(knots)
        mids = 0.5 * (knots[1:] + knots[:-1])
        errors.append(max(
            float(np.abs(coarse.at(a)[0]["phi"] - fixed_chain(a)["phi"]).max()) for a in mids
        ))
    assert errors[0] / errors[1] > 10
    assert errors[1] < 1e-3  # of phi's 0.3 V/V peaks


def test_the_stack_refuses_what_it_cannot_give() -> None:
    stack = chain_stack(KNOTS)
    with pytest.raises(ValueError, match="outside the solved pitches"):
        stack.at(59.0)
    with pytest.raises(ValueError, match="differ between bonds"):
        stack.at([65.0, 70.0])
    assert_allclose(stack.at([65.0, 65.0])[1], stack.at(65.0)[1])  # one pitch for all is one
    with pytest.raises(ValueError, match="share gates and grid"):
        PitchStack.from_solves([60.0, 70.0], [fixed_chain(60.0), fixed_chain(70.0).isel(x=[0, 1])],
                               [[[-30, 0], [30, 0]], [[-35, 0], [35, 0]]], nominal_pitch_nm=70.0)
    with pytest.raises(ValueError, match="increasing"):
        PitchStack(stack.units.isel(pitch=[0]))
    with pytest.raises(ValueError, match="nominal_pitch_nm"):
        PitchStack(stack.units.assign_attrs(nominal_pitch_nm=None).drop_attrs())


def test_at_pitch_with_a_stack_or_one_geometry(tmp_path) -> None:
    stack = chain_stack(KNOTS)
    unit, centres, left = at_pitch(stack, [[-35.0, 0.0], [35.0, 0.0]], None)
    assert left is None and unit.attrs["pitch_nm"] == PITCH  # None: the nominal pitch
    assert_allclose(centres, [[-35.0, 0.0], [35.0, 0.0]])
    one = fixed_chain(PITCH)
    same, centres, left = at_pitch(one, [[-35.0, 0.0], [35.0, 0.0]], 72.0)
    assert same is one and left == 72.0  # translation is left to translate_pitch
    stack.units.to_netcdf(tmp_path / "stack.nc")  # the synthetic chain has no CF attrs
    again = read_units(tmp_path / "unit.nc", tmp_path / "stack.nc")
    assert isinstance(again, PitchStack) and again.nominal_pitch_nm == PITCH
    assert_allclose(again.at(71.0)[0]["phi"], stack.at(71.0)[0]["phi"], rtol=1e-12)


def test_a_dot_array_with_a_stack_is_the_re_placed_chain() -> None:
    """Every pitch-dependent quantity of a study (window, on-site energies, lever arms)
    comes from the stack: at a knot it is the direct solve's exactly."""
    stack = chain_stack(KNOTS)
    nominal = fixed_chain(PITCH)
    gates = [str(g) for g in nominal["gate"].values]
    dots = DotArray(unit=nominal, tuned=tuple(gates), fixed_V={},
                    centres_nm=np.array([[-35.0, 0.0], [35.0, 0.0]]), bounds_V=(-1.0, 1.0),
                    material=MAT, hubbard=FOURIER, stack=stack)
    z = [Z0[g] for g in gates]
    direct = fixed_chain(80.0)
    w = potential_at_pitch(direct, Z0, centres_nm=[[-40.0, 0.0], [40.0, 0.0]], material=MAT,
                           margin_nm=FOURIER.margin_nm)
    ref = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT, settings=FOURIER)
    hp = dots.hubbard_at(z, 80.0)
    assert_allclose(hp.t_meV, ref.t_meV, rtol=1e-12)
    on = dots.onsite_at(z, 80.0)
    moved = DotArray(unit=direct, tuned=tuple(gates), fixed_V={},
                     centres_nm=np.array([[-40.0, 0.0], [40.0, 0.0]]), bounds_V=(-1.0, 1.0),
                     material=MAT, hubbard=FOURIER)
    assert_allclose(on.arms_meV_per_V, moved.onsite_at(z, None).arms_meV_per_V, rtol=1e-10)
    assert_allclose(dots.hubbard_at(z, None).t_meV, dots.hubbard_at(z, PITCH).t_meV, rtol=0)
    with pytest.raises(ValueError, match="stack's gates"):
        DotArray(unit=nominal.isel(gate=[0, 1, 2, 3]), tuned=tuple(gates[:4]), fixed_V={},
                 centres_nm=dots.centres_nm, bounds_V=(-1.0, 1.0), stack=stack)


def test_a_study_searches_only_the_pitches_it_can_realise() -> None:
    stack = chain_stack(KNOTS)
    plan = PitchPlan(method="replaced", bounds_nm=(62.0, 84.0))
    assert plan.search_box(105.0, stack.bounds_nm) == (62.0, 84.0)
    # No stack (an image or GDSII layout): the pitch as drawn, no parameter of the study.
    assert plan.search_box(105.0, None) == (105.0, 105.0)
    assert replace(plan, method="translation").search_box(105.0, None) == (62.0, 84.0)
    with pytest.raises(ValueError, match="beyond the design's solved pitches"):
        replace(plan, bounds_nm=(55.0, 84.0)).search_box(105.0, stack.bounds_nm)
    with pytest.raises(ValueError, match="pitch_method"):
        PitchPlan(method="moved")


def test_the_pitch_plan_solves_only_model_designs_under_replaced() -> None:
    bo = {"pitch_method": "replaced", "pitch_bounds_nm": [90.0, 130.0], "pitch_spacing_nm": 10.0}
    plan = PitchPlan.from_config(bo)
    assert plan.knots("model", 105.0) == stack_pitches([90.0, 130.0], 105.0, 10.0)
    assert plan.knots("image", 105.0) == ()
    assert PitchPlan.from_config(bo | {"pitch_method": "translation"}).knots("model", 105.0) == ()
    assert replace(plan, bounds_nm=(105.0, 105.0)).knots("model", 105.0) == ()  # one pitch


def _layers():
    from conftest import _paper_layers

    return _paper_layers(60.0)


DEFAULT_KNOTS = (90.0, 100.0, 105.0, 110.0, 120.0, 130.0)  # config/config.yaml's stack
OFF_NODE = (97.3, 107.3)  # gate edges between the Poisson grid's nodes


@pytest.fixture(scope="module")
def replaced_solves() -> dict[float, tuple[xr.Dataset, np.ndarray]]:
    """The model design solved with its gates re-placed at the default stack's pitches and two
    pitches between them, on a small box: Poisson at 2.5 nm laterally (the default
    refinement), kept at the 5 nm nodes (~1.5 s a solve)."""
    grid = LateralGrid.from_size(5.0, (400.0, 240.0))
    fine = LateralGrid.from_size(2.5, (400.0, 240.0))
    layers = Heterostructure(_layers(), "gates", 70.0).grid(5.0)
    out = {}
    for a in (*DEFAULT_KNOTS, *OFF_NODE):
        unit = unit_potentials(PoissonProblem(model_design(fine, pitch_nm=a), layers))
        out[a] = (at_nodes_of(unit, grid), model_design(grid, pitch_nm=a).dot_centres_nm)
    return out


def test_the_spline_of_re_placed_solves_is_a_direct_solve_between_them(replaced_solves) -> None:
    """The issue's claim for the default stack (10 nm apart and the nominal 105 nm): splined
    at 97.3 and 107.3 nm against the design re-solved there. Unit potentials within 0.5 % of
    their peak (measured 0.18 %, 0.16 %), t within 2 % (+1.5 % and +0.8 % at |t| = 0.61 and
    1.5 meV, 97.3 nm; +1.9 % and +1.2 % at 0.056 and 0.38 meV, 107.3 nm), while translating
    the 105 nm solve misses by 28-54 %. Knots 5 nm apart give the same errors to 0.02 %:
    they are the direct solve's own gate edges between the Poisson nodes, not the spline's.
    """
    stack = PitchStack.from_solves(DEFAULT_KNOTS, [replaced_solves[a][0] for a in DEFAULT_KNOTS],
                                   [replaced_solves[a][1] for a in DEFAULT_KNOTS],
                                   nominal_pitch_nm=105.0)
    settings = HubbardSettings(coulomb="fourier", margin_nm=80.0)
    nominal = replaced_solves[105.0]
    for a in OFF_NODE:
        direct, centres = replaced_solves[a]
        unit, at = stack.at(a)
        assert_allclose(at, centres, atol=1e-9)
        peak = float(np.abs(direct["phi"]).max())
        assert float(np.abs(unit["phi"] - direct["phi"]).max()) < 5e-3 * peak, a
        for b1 in (0.6, 0.72):
            voltages = {"B0": -2.0, "P0": 1.2, "B1": b1, "P1": 1.2, "B2": -2.0}
            t = {}
            for name, source, pitch in (("stack", stack, a), ("direct", direct, None),
                                        ("translation", nominal[0], a)):
                w = potential_at_pitch(source, voltages, centres_nm=nominal[1] if name !=
                                       "direct" else centres, material=MAT, pitch_nm=pitch,
                                       margin_nm=80.0)
                t[name] = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                                             settings=settings).t_meV[0, 1]
            assert abs(t["stack"] / t["direct"] - 1) < 0.02, (a, b1, t)
            assert abs(t["translation"] / t["direct"] - 1) > 0.2, (a, b1, t)


def test_balanced_samples_draw_both_labels_without_repeats() -> None:
    from qdlib.tables.svm_pitch import balanced_samples

    label = np.zeros(50, dtype=np.int8)
    label[[3, 7, 11]] = 1
    trainset = xr.Dataset({"voltage": (("sample", "gate"), np.arange(100.0).reshape(50, 2)),
                           "label_strict": ("sample", label)})
    z = balanced_samples(trainset, label="strict", n=5, seed=0)
    rows = (z[:, 0] / 2).astype(int)
    assert len(z) == 8 and len(set(rows)) == 8  # all 3 accepted, 5 of the rejected
    assert set(rows[label[rows] == 1]) == {3, 7, 11}
    assert np.array_equal(z, balanced_samples(trainset, label="strict", n=5, seed=0))


def test_on_a_finer_poisson_grid_the_spline_is_the_direct_solve(replaced_solves) -> None:
    """Where the spline and the direct solve differ at 2.5 nm (116.2 nm: gate edges between
    the Poisson nodes), the difference is the direct solve's: with Poisson at 1.25 nm the
    stack splined at 116.2 nm is within 1 % of the design re-solved there (measured +0.41 %
    and +0.53 % at |t| = 0.051 and 0.0033 meV), while the 2.5 nm direct solve is 4.6 % and
    6.2 % below it, and the 2.5 nm spline 1.3 % and 1.9 % (measured 2026-12-23; ~45 s of
    Poisson)."""
    grid = LateralGrid.from_size(5.0, (400.0, 240.0))
    layers = Heterostructure(_layers(), "gates", 70.0).grid(5.0)

    def solve(a: float, refine: int) -> xr.Dataset:
        fine = LateralGrid.from_size(5.0 / refine, (400.0, 240.0))
        return at_nodes_of(unit_potentials(PoissonProblem(model_design(fine, pitch_nm=a),
                                                          layers)), grid)

    a = 116.2
    centres = [replaced_solves[k][1] for k in DEFAULT_KNOTS]
    stacks = {
        2: PitchStack.from_solves(DEFAULT_KNOTS, [replaced_solves[k][0] for k in DEFAULT_KNOTS],
                                  centres, nominal_pitch_nm=105.0),
        4: PitchStack.from_solves(DEFAULT_KNOTS, [solve(k, 4) for k in DEFAULT_KNOTS], centres,
                                  nominal_pitch_nm=105.0),
    }
    direct = {2: solve(a, 2), 4: solve(a, 4)}
    at = model_design(grid, pitch_nm=a).dot_centres_nm
    settings = HubbardSettings(coulomb="fourier", margin_nm=80.0)

    def t_of(source, pitch, dots, b1: float) -> float:
        voltages = {"B0": -2.0, "P0": 1.2, "B1": b1, "P1": 1.2, "B2": -2.0}
        w = potential_at_pitch(source, voltages, centres_nm=dots, material=MAT, pitch_nm=pitch,
                               margin_nm=80.0)
        return hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                                  settings=settings).t_meV[0, 1]

    for b1 in (0.6, 0.72):
        reference = t_of(direct[4], None, at, b1)
        assert abs(t_of(stacks[4], a, centres[2], b1) / reference - 1) < 0.01, b1
        coarse_direct = t_of(direct[2], None, at, b1) / reference - 1
        coarse_spline = t_of(stacks[2], a, centres[2], b1) / reference - 1
        assert coarse_direct < -0.03 and abs(coarse_spline) < abs(coarse_direct), b1
