"""Poisson solver against analytic references, conservation of structure and its own baseline."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from numpy.testing import assert_allclose

from qdlib.electrostatics.poisson import PoissonConvergenceError, PoissonProblem
from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.electrostatics.unit_potentials import at_nodes_of, unit_potentials
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.heterostructure import Heterostructure, Layer
from qdlib.layouts.shapes import model_design, shapes_design

# ---------------------------------------------------------------- Davies-Larkin-Sukhorukov

DEPTH = 50.0  # nm, depth d of the 2DEG below the pinned surface


def _g(u, v, d):
    return np.arctan2(u * v, d * np.sqrt(u**2 + v**2 + d**2)) / (2 * np.pi)


def dls_rectangle(x, y, d, left=-30.0, right=30.0, bottom=-30.0, top=30.0):
    """Potential per volt at depth d below a rectangular gate in a pinned surface (JAP 77, 4504)."""
    return (
        _g(x - left, y - bottom, d)
        + _g(x - left, top - y, d)
        + _g(right - x, y - bottom, d)
        + _g(right - x, top - y, d)
    )


def test_dls_reference_values():
    # The reference function itself: the closed form of Davies, Larkin & Sukhorukov,
    # J. Appl. Phys. 77, 4504 (1995), for the 60 x 60 nm gate at depth 50 nm.
    assert_allclose(dls_rectangle(0.0, 0.0, DEPTH), 0.1705497446, rtol=1e-9)
    assert_allclose(dls_rectangle(30.0, 0.0, DEPTH), 0.1293408555, rtol=1e-9)
    assert_allclose(dls_rectangle(60.0, 0.0, DEPTH), 0.0632121204, rtol=1e-9)


def _dls_solve(h: float) -> tuple[np.ndarray, np.ndarray]:
    """One quadrant (the Neumann walls at x = 0 and y = 0 are the mirror planes) of a
    60 x 60 nm gate in a pinned, homogeneous surface; side walls 4 d, depth 5 d."""
    side = 200.0
    axis = np.arange(0.0, side + h / 2, h)
    grid = LateralGrid(axis, axis.copy())
    design = shapes_design(
        grid,
        [dict(name="G", role="plunger", shape="rectangle", x_nm=[-30.0, 30.0], y_nm=[-30.0, 30.0])],
        dot_centres_nm=[[0.0, 0.0]],
    )
    stack = Heterostructure(
        (Layer("surface", 0.0, 1.0), Layer("bulk", 250.0, 1.0)), "surface", DEPTH
    ).grid(h)
    phi = PoissonProblem(design, stack).solve(np.array([1.0])).phi[stack.k_2deg]
    probe = [int(np.argmin(np.abs(axis - v))) for v in (0.0, 30.0, 60.0)]
    return phi[0, probe], dls_rectangle(axis[probe], 0.0, DEPTH)


def test_dls_accuracy_and_second_order_convergence():
    coarse, _ = _dls_solve(10.0)
    mid, _ = _dls_solve(5.0)
    fine, exact = _dls_solve(2.5)
    peak = exact[0]
    # Within 1 % of peak on the finest grid (the finite box costs ~0.5 %).
    assert np.max(np.abs(fine - exact)) < 0.01 * peak
    # O(h^2): successive differences shrink by ~4 (the box error cancels in them).
    ratio = (coarse - mid) / (mid - fine)
    assert np.all(ratio > 3.0) and np.all(ratio < 5.5), ratio


# ---------------------------------------------------------------- gates inside the volume


def _buried_gate_phi(h: float) -> np.ndarray:
    """Potential at the 2DEG below a thick gate whose edges fall at arbitrary sub-cell
    positions (33.3 and 21.7 nm are on no grid), in the paper's kind of stack."""
    axis = np.arange(0.0, 160.0 + h / 2, h)
    grid = LateralGrid(axis, axis.copy())
    design = shapes_design(
        grid,
        [dict(name="G", role="plunger", shape="rectangle", x_nm=[-33.3, 33.3], y_nm=[-21.7, 21.7])],
        dot_centres_nm=[[0.0, 0.0]],
    )
    stack = Heterostructure(
        (
            Layer("vac", 16, 1.0),
            Layer("gates", 8, 10.0),
            Layer("spacer", 32, 10.0),
            Layer("well", 64, 16.0),
        ),
        "gates",
        56.0,
    ).grid(h / 2)
    phi = PoissonProblem(design, stack).solve(np.array([1.0])).phi[stack.k_2deg]
    return phi[0, [int(np.argmin(np.abs(axis - v))) for v in (0.0, 32.0, 48.0, 80.0)]]


def test_buried_gate_edges_converge_at_second_order():
    # With a plain node mask the edges snap by up to h/2 and the differences change sign
    # (O(h)); the cut-link treatment converges monotonically at about second order.
    v8, v4, v2 = (_buried_gate_phi(h) for h in (8.0, 4.0, 2.0))
    ratio = (v8 - v4) / (v4 - v2)
    assert np.all(ratio > 3.0), ratio


# ---------------------------------------------------------------- model design fixtures


@pytest.fixture(scope="module")
def model_problem(paper_layers) -> PoissonProblem:
    grid = LateralGrid.from_size(10.0, (400.0, 300.0))
    design = model_design(grid)
    stack = Heterostructure(paper_layers(60.0), "gates", 70.0).grid(5.0)
    return PoissonProblem(design, stack)


@pytest.fixture(scope="module")
def model_unit(model_problem):
    return unit_potentials(model_problem, rtol=1e-10)


def test_superposition_equals_direct_solve(model_problem, model_unit):
    Z = np.array([-1.3, 0.7, 0.25, 1.1, -2.0])
    direct = model_problem.solve(Z, rtol=1e-10).phi[model_problem.stack.k_2deg]
    superposed = np.tensordot(Z, model_unit.phi.values, axes=1) + model_unit.phi0.values
    assert_allclose(superposed, direct, atol=1e-8 * np.abs(direct).max())


def test_potential_energy_is_affine_in_voltages(model_unit):
    Z1 = np.array([0.3, 1.2, -0.4, 0.9, -1.0])
    Z2 = np.array([-0.8, 0.1, 0.6, -0.2, 0.5])
    V = lambda Z: potential_energy_meV(model_unit, Z).values  # noqa: E731
    assert_allclose(V(Z1 + Z2), V(Z1) + V(Z2) - V(np.zeros(5)), atol=1e-9)


def test_unit_potentials_are_bounded_by_the_maximum_principle(model_unit):
    # A harmonic function with boundary values in [0, 1] stays in [0, 1]; the sum over gates
    # is the field of all gates at 1 V, at most 1 everywhere.
    phi = model_unit.phi.values
    assert phi.min() > -1e-10 and phi.max() < 1.0
    assert np.all(phi.sum(axis=0) < 1.0)


def test_mirror_symmetric_design_gives_mirrored_potentials(model_unit):
    phi = model_unit.phi
    flip = lambda a: a.values[:, ::-1]  # noqa: E731 -- x -> -x on a grid symmetric about 0
    assert_allclose(flip(phi.sel(gate="B2")), phi.sel(gate="B0").values, atol=1e-9)
    assert_allclose(flip(phi.sel(gate="P1")), phi.sel(gate="P0").values, atol=1e-9)
    assert_allclose(flip(phi.sel(gate="B1")), phi.sel(gate="B1").values, atol=1e-9)
    # and y -> -y for every gate
    assert_allclose(phi.values[:, ::-1, :], phi.values, atol=1e-9)


def test_own_plunger_dominates_its_dot(model_unit):
    phi = model_unit.phi
    at_dot = phi.sel(x=-50.0, y=0.0, method="nearest")
    assert at_dot.sel(gate="P0") > 3 * at_dot.sel(gate="P1")
    assert at_dot.sel(gate="P0") > at_dot.sel(gate="B1")


def test_parallel_workers_give_identical_fields(model_problem, model_unit):
    parallel = unit_potentials(model_problem, rtol=1e-10, workers=2)
    assert_allclose(parallel.phi.values, model_unit.phi.values, rtol=0, atol=0)
    # The forked-process path of the gate-by-gate methods, against the batched default.
    amg = unit_potentials(model_problem, rtol=1e-10, workers=2, method="amg")
    assert amg.n_iter.attrs["long_name"] == "iterations (amg: CG iterations)"
    assert_allclose(amg.phi.values, model_unit.phi.values, rtol=0, atol=1e-8)


def test_sor_agrees_with_amg(model_problem):
    Z = np.array([0.0, 1.0, 0.5, 0.0, 0.0])
    amg = model_problem.solve(Z, method="amg", rtol=1e-9)
    sor = model_problem.solve(Z, method="sor", rtol=1e-9)
    assert sor.n_iter > 5 * amg.n_iter
    # Both at relative residual 1e-9; the fields agree to a few times that, relative to 1 V.
    assert_allclose(sor.phi, amg.phi, atol=1e-6)


def test_non_convergence_raises_with_the_residual(model_problem):
    with pytest.raises(PoissonConvergenceError, match="did not converge: relative residual"):
        model_problem.solve(np.eye(5)[1], method="amg", rtol=1e-12, max_iter=1)
    with pytest.raises(PoissonConvergenceError):
        model_problem.solve(np.eye(5)[1], method="sor", rtol=1e-10, max_iter=3, omega=1.5)


def test_convergence_error_survives_pickling():
    err = PoissonConvergenceError("amg", 1e-3, 1e-8, 7)
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err) and back.residual == 1e-3 and back.n_iter == 7


def test_wrong_number_of_voltages_raises(model_problem):
    with pytest.raises(ValueError, match="expected 5 voltages"):
        model_problem.solve(np.ones(3))


def test_unit_potential_dataset_contract(model_unit):
    assert model_unit.phi.dims == ("gate", "y", "x")
    assert list(model_unit.gate.values) == ["B0", "P0", "B1", "P1", "B2"]
    for name in [*model_unit.coords, *model_unit.data_vars]:
        assert {"units", "long_name"} <= set(model_unit[name].attrs), name
    assert np.all(model_unit.residual.values <= 1e-10)


# ---------------------------------------------------------------- geometric multigrid


def test_gmg_agrees_with_amg(model_problem):
    Z = np.array([0.3, 1.0, -0.5, 0.2, 0.0])
    amg = model_problem.solve(Z, method="amg", rtol=1e-10)
    gmg = model_problem.solve(Z, method="gmg", rtol=1e-10)
    assert gmg.method == "gmg" and gmg.residual <= 1e-10
    assert gmg.n_iter < amg.n_iter + 3
    # Both at relative residual 1e-10: the fields agree far below the discretisation error.
    assert_allclose(gmg.phi, amg.phi, rtol=0, atol=1e-8)


def test_batched_solve_equals_single_solves(model_problem):
    V = np.array([[1.0, 0, 0, 0, 0], [0, 0.5, 0, -1.0, 0], [0.2, 0.4, 0.6, 0.8, 1.0]])
    batch = model_problem.solve_many(V, rtol=1e-10)
    assert len(batch) == 3
    for v, res in zip(V, batch, strict=True):
        single = model_problem.solve(v, rtol=1e-10)
        assert res.residual <= 1e-10
        # Each column runs its own CG: identical to the lone solve up to round-off.
        assert_allclose(res.phi, single.phi, rtol=0, atol=1e-12)
        assert res.n_iter == single.n_iter
    # Batches of 2 give the same fields.
    again = model_problem.solve_many(V, rtol=1e-10, batch=2)
    assert_allclose(
        np.array([r.phi for r in again]), np.array([r.phi for r in batch]), rtol=0, atol=1e-12
    )


def test_batched_solve_handles_a_zero_right_hand_side(model_problem):
    res = model_problem.solve_many(np.array([[0.0] * 5, [0, 1.0, 0, 0, 0]]), rtol=1e-9)
    assert res[0].n_iter == 0 and res[0].residual == 0 and np.all(res[0].phi == 0)
    assert res[1].residual <= 1e-9


def test_threads_give_bit_identical_fields(model_problem):
    one = model_problem.solve_many(np.eye(5), rtol=1e-9, threads=1)
    two = model_problem.solve_many(np.eye(5), rtol=1e-9, threads=2)
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.phi, b.phi) and a.n_iter == b.n_iter


def test_gmg_non_convergence_raises(model_problem):
    with pytest.raises(PoissonConvergenceError, match="'gmg' did not converge") as err:
        model_problem.solve(np.eye(5)[1], method="gmg", rtol=1e-12, max_iter=1)
    assert err.value.n_iter == 1 and err.value.residual > 1e-12
    with pytest.raises(PoissonConvergenceError):
        model_problem.solve_many(np.eye(5), rtol=1e-12, max_iter=2)


def test_solve_many_checks_the_voltage_shape(model_problem):
    with pytest.raises(ValueError, match=r"shape \(n_rhs, 5\)"):
        model_problem.solve_many(np.ones(5))


def test_vcycle_is_a_symmetric_positive_definite_preconditioner(model_problem):
    M = model_problem.gmg.free_preconditioner()
    rng = np.random.default_rng(3)
    U = rng.standard_normal((M.shape[0], 4))
    G = U.T @ (M @ U)
    assert_allclose(G, G.T, rtol=1e-12, atol=1e-12 * np.abs(G).max())
    assert np.linalg.eigvalsh((G + G.T) / 2).min() > 0


def test_solve_dirichlet_with_gate_data_is_the_gate_solve(model_problem):
    """Arbitrary Dirichlet data (the screened U's metal part) through the same solver: the
    unit-voltage data of some voltages give those voltages' field."""
    V = np.array([[0.3, -1.0, 0.5, 0.2, -0.4]])
    direct = model_problem.solve_many(V)[0]
    via = model_problem.solve_dirichlet(V @ model_problem.unit_dirichlet)[0]
    np.testing.assert_allclose(via.phi, direct.phi, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="Dirichlet values of shape"):
        model_problem.solve_dirichlet(np.zeros((1, 3)))


# ---------------------------------------------------------------- finer Poisson grid


def test_finer_poisson_grid_sampled_at_the_design_nodes_converges(paper_layers):
    """``poisson.lateral_refine``: the model design rasterised and solved on a grid 2x finer,
    sampled at the design's 10 nm nodes, is 3.7x closer to the 4x finer solve than the
    unrefined one (O(h^2) predicts 5 for a smooth error; the gate edges' sub-cell jitter is
    not smooth), and it sits on the design grid with the solve's spacing recorded."""
    from qdlib.layouts.design import build_design

    spec = {"kind": "model", "n_dots": 2, "pitch_nm": 107.5, "plunger_diameter_nm": 70.0,
            "barrier_width_nm": 15.0, "barrier_length_nm": 120.0}
    grid_cfg = {"spacing_nm": 10.0, "size_nm": [300.0, 200.0]}
    stack = Heterostructure(paper_layers(60.0), "gates", 70.0).grid(5.0)
    nodes = build_design(spec, grid_cfg).grid
    phi = {}
    for refine in (1, 2, 4):
        units = unit_potentials(
            PoissonProblem(build_design(spec, grid_cfg, refine=refine), stack), rtol=1e-10
        )
        sampled = at_nodes_of(units, nodes)
        assert_allclose(sampled.x.values, nodes.x_nm)
        assert_allclose(sampled.y.values, nodes.y_nm)
        assert sampled.attrs["poisson_spacing_nm"] == 10.0 / refine
        phi[refine] = sampled.phi.values
    coarse_error = np.abs(phi[1] - phi[4]).max()
    assert 0.005 < coarse_error < 0.03
    assert np.abs(phi[2] - phi[4]).max() < coarse_error / 3
    with pytest.raises(ValueError, match="does not hold every node"):
        at_nodes_of(units, LateralGrid.from_size(10.0, (300.0, 200.0), (1.0, 0.0)))


def test_richardson_extrapolation_removes_both_second_order_errors(model_unit):
    """``extrapolated``: for unit potentials with errors ``C_h h^2 + C_z dz^2`` (the model
    design's solve as the exact field, two arbitrary error fields) the three solves at
    (h, dz), (h/2, dz), (h, dz/2) give the exact field back; solves that are not at h/2 and
    dz/2, or hold other gates, are refused."""
    from qdlib.electrostatics.richardson import extrapolated

    rng = np.random.default_rng(0)
    exact = model_unit
    c_h, c_z = (rng.normal(size=exact["phi"].shape) for _ in range(2))
    z_half = np.linspace(exact.z.values[0], exact.z.values[-1], 2 * exact.sizes["z"] - 1)

    def solve(h: float, dz: float, k: int):
        ds = exact.copy()
        ds["phi"] = exact["phi"] + 1e-3 * (c_h * h**2 + c_z * dz**2)
        ds["residual"], ds["n_iter"] = exact["residual"] * k, exact["n_iter"] * k
        if dz < 2.0:  # the vertical solve: twice the planes
            ds = ds.drop_vars(["phi_xz", "z"]).assign_coords(z=z_half)
        return ds.assign_attrs(poisson_spacing_nm=h)

    base, lateral, vertical = solve(5.0, 2.0, 1), solve(2.5, 2.0, 2), solve(5.0, 1.0, 3)
    out = extrapolated(base, lateral, vertical)
    assert_allclose(out["phi"].values, exact["phi"].values, atol=1e-12)
    assert out["phi"].attrs == exact["phi"].attrs
    assert_allclose(out["residual"].values, 3 * exact["residual"].values)
    assert_allclose(out["n_iter"].values, 6 * exact["n_iter"].values)
    assert out.sizes["z"] == exact.sizes["z"] and out.attrs["richardson_lateral_spacing_nm"] == 2.5
    with pytest.raises(ValueError, match="lateral solve has other gates"):
        extrapolated(base, lateral.isel(gate=slice(1, None)), vertical)
    with pytest.raises(ValueError, match="not at h/2"):
        extrapolated(base, base, vertical)
    with pytest.raises(ValueError, match="every z cell halved"):
        extrapolated(base, lateral, base)


def test_patch_around_the_dots_snaps_outwards_to_nodes_and_clips_to_the_box():
    from qdlib.electrostatics.richardson import Patch

    grid = LateralGrid.from_size(5.0, (300.0, 200.0))
    centres = np.array([[-52.5, 0.0], [52.5, 0.0]])
    patch = Patch.around(centres, grid, 30.0)
    assert patch == Patch((-85.0, 85.0), (-30.0, 30.0))
    iy, ix = patch.index(grid)
    assert_allclose(grid.x_nm[ix[[0, -1]]], [-85.0, 85.0])
    assert ix.size == 35 and iy.size == 13
    assert patch.sides_on_box(grid) == (False,) * 4
    whole = Patch.around(centres, grid, 500.0)
    assert whole == Patch((-150.0, 150.0), (-100.0, 100.0))
    assert whole.sides_on_box(grid) == (True,) * 4
    near = np.array([[-10.0, 0.0], [10.0, 0.0]])
    assert Patch.around(near, grid, 110.0).sides_on_box(grid) == (False, False, True, True)
    with pytest.raises(ValueError, match="dot centres"):
        Patch.around(np.zeros((0, 2)), grid, 30.0)


def test_patch_solve_on_the_same_grid_is_the_whole_box_solve(model_problem):
    """The patch's equations are the box's inside it, so with its sides held at the box
    solution it gives that solution back, for every gate: also for the outer barriers B0, B2,
    which lie outside the patch and reach it through its sides only."""
    from scipy.interpolate import RegularGridInterpolator

    from qdlib.electrostatics.richardson import Patch, _patch_solve

    p = model_problem
    design, stack = p.design, p.stack
    fields = np.stack([r.phi for r in p.solve_many(np.eye(5), rtol=1e-11, max_iter=400)])
    coarse = RegularGridInterpolator((stack.z_nm, design.grid.y_nm, design.grid.x_nm),
                                     np.moveaxis(fields, 0, -1))
    patch = Patch.around(design.dot_centres_nm, design.grid, 30.0)
    iy, ix = patch.index(design.grid)
    assert np.all(design.coverage[[0, 4]][:, iy][:, :, ix] < 0.5)  # B0, B2 outside
    assert patch.sides_on_box(design.grid) == (False,) * 4
    plane, solves = _patch_solve(design, stack, patch, coarse, (False,) * 4, 1e-11, 400, 1)
    assert np.all(solves["residual"] <= 1e-11) and np.all(solves["n_iter"] > 0)
    box = fields[:, stack.k_2deg][:, iy][:, :, ix]
    assert np.abs(box[[0, 4]]).max() > 0.01
    assert_allclose(plane, box, atol=1e-9)


def test_patch_richardson_converges_to_the_whole_box_in_its_margin(paper_layers):
    """t of unit potentials extrapolated on a patch around the dots against the whole box
    extrapolated (model design at pitch 105 nm, 400 x 300 nm box, Poisson at 5 nm with h/2 =
    2.5 nm, dz 2.5 nm; ~20 s). What the patch misses, the correction on its sides, decays
    into it: the error shrinks 5-6 fold from a 60 to a 100 nm margin (measured -4.4 /
    -3.0 % and -0.78 / -0.53 % at |t| = 0.11 / 0.60 meV; on the default grid, Poisson at 2.5
    nm, 0.2-0.5 % at 80 nm: docs/design.md)."""
    from qdlib.electrostatics.richardson import richardson_unit_potentials
    from qdlib.hubbard.model import hubbard_parameters
    from qdlib.material import Material
    from qdlib.states.sites import HubbardSettings
    from qdlib.states.window import potential_at_pitch

    def rasterise(r: int):
        return model_design(LateralGrid.from_size(5.0 / r, (400.0, 300.0)), pitch_nm=105.0)

    stack = Heterostructure(paper_layers(60.0), "gates", 70.0).grid(2.5)
    design, finer = rasterise(1), rasterise(2)
    material = Material()
    settings = HubbardSettings(coulomb="fourier", margin_nm=80.0)

    def t(margin_nm):
        unit = richardson_unit_potentials(design, finer, stack, design.grid,
                                          margin_nm=margin_nm, workers=2)
        out = []
        for b1 in (0.6, 0.72):
            v = {"B0": -2.0, "P0": 1.2, "B1": b1, "P1": 1.2, "B2": -2.0}
            w = potential_at_pitch(unit, v, centres_nm=design.dot_centres_nm,
                                   material=material, margin_nm=80.0)
            hp = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=material,
                                    settings=settings)
            out.append(hp.t_meV[0, 1])
        return np.array(out), unit

    box, _ = t(None)
    near, _ = t(60.0)
    far, unit = t(100.0)
    assert unit.attrs["richardson_patch_x_nm"] == [-155.0, 155.0]
    assert unit.attrs["richardson_patch_y_nm"] == [-100.0, 100.0]
    err_near, err_far = np.abs(near / box - 1), np.abs(far / box - 1)
    assert np.all(err_far < 0.009), err_far
    assert np.all(err_near > 4 * err_far), (err_near, err_far)


def test_a_patch_as_large_as_the_box_is_the_whole_box_extrapolation(model_problem, model_unit):
    """The box's own sides stay Neumann in the patch, so a margin reaching past the box
    solves the same three problems as ``richardson_margin_nm: null``; a finer design with
    other gates or at another spacing is refused before any solve."""
    from qdlib.electrostatics.richardson import richardson_unit_potentials

    design, stack = model_problem.design, model_problem.stack
    finer = model_design(LateralGrid.from_size(5.0, (400.0, 300.0)))
    solver = {"rtol": 1e-11, "max_iter": 400}
    whole = richardson_unit_potentials(design, finer, stack, design.grid, margin_nm=None,
                                       **solver)
    patch = richardson_unit_potentials(design, finer, stack, design.grid, margin_nm=1000.0,
                                       **solver)
    assert patch.attrs["richardson_patch_x_nm"] == [-200.0, 200.0]
    assert np.abs(whole["phi"] - model_unit["phi"]).max() > 1e-3
    assert_allclose(patch["phi"].values, whole["phi"].values, atol=1e-9)
    assert_allclose(patch["n_iter"].values, whole["n_iter"].values, atol=6)
    with pytest.raises(ValueError, match="not h/2"):
        richardson_unit_potentials(design, design, stack, design.grid, margin_nm=80.0)
    other = model_design(LateralGrid.from_size(5.0, (400.0, 300.0)), n_dots=3)
    with pytest.raises(ValueError, match="gates"):
        richardson_unit_potentials(design, other, stack, design.grid, margin_nm=80.0)
