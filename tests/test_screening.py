"""The screened U against image-charge closed forms, and Thomson's theorem."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import integrate

from qdlib.hubbard.coulomb import z_form_factor
from qdlib.hubbard.screening import DeviceElectrostatics, _LayeredKernel, deepened, widened
from qdlib.layouts.gates import GateDesign, LateralGrid
from qdlib.layouts.heterostructure import StackGrid, carrier_slab
from qdlib.material import Material

MAT = Material()
K_MEV_NM = 2 * MAT.rydberg_meV * MAT.bohr_radius_nm * MAT.eps_r  # e^2 / (4 pi eps0)
W = 10.0  # slab width (nm)


def slab_transform(b: np.ndarray) -> np.ndarray:
    """``L(b) = int_0^1 2 sin^2(pi u) exp(-b u) du``, the slab's one-sided transform."""
    b = np.asarray(b, dtype=float)
    return -np.expm1(-b) * 4 * np.pi**2 / (b * (b * b + 4 * np.pi**2))


def stack(z_nm: np.ndarray, eps: np.ndarray, z_2deg: float, gate_nm=(0.0, 0.0)) -> StackGrid:
    k = [int(np.argmin(np.abs(z_nm - v))) for v in (*gate_nm, z_2deg)]
    return StackGrid(z_nm=z_nm, eps_segment=eps, gate_k=(k[0], k[1]), k_2deg=k[2])


@pytest.mark.parametrize(("eps_above", "c_nm", "d_nm"), [(16.0, 0.0, 15.0), (10.0, 30.0, 0.0),
                                                         (1.0, 40.0, 3.0)])
def test_layer_kernel_matches_the_reflection_of_a_grounded_dielectric_layer(eps_above, c_nm, d_nm):
    """Slab ``d`` below an interface to ``eps_above`` of thickness ``c`` on a grounded plane
    (``c = 0``: the plane itself), in eps 16 down to a half-space:
    ``G = 2 pi/(eps q) [F(qW) + R(q) exp(-2 q d) L(qW)^2]``,
    ``R = (eps - eps_a coth(q c)) / (eps + eps_a coth(q c))`` (Jackson 4.4, summed)."""
    eps = 16.0
    top = np.linspace(0.0, c_nm, int(c_nm) + 1) if c_nm else np.array([0.0])
    below = c_nm + np.concatenate([np.arange(1.0, 101.0), 100.0 + np.geomspace(1.0, 1e5, 60)])
    z = np.concatenate([top, below])
    eps_seg = np.where(z[1:] <= c_nm + 1e-9, eps_above, eps)
    grid = stack(z, eps_seg, c_nm + d_nm)
    slab = carrier_slab(grid, W)
    kernel = _LayeredKernel(grid, slab)
    q = np.array([0.005, 0.02, 0.05, 0.1, 0.2, 0.4])
    G = np.array([kernel.source @ kernel.field(qi) for qi in q])
    coth = 1 / np.tanh(q * c_nm) if c_nm else np.inf
    R = np.where(np.isinf(coth), -1.0, (eps - eps_above * coth) / (eps + eps_above * coth))
    bare = 2 * np.pi / (eps * q) * z_form_factor(q * W)
    image = 2 * np.pi / (eps * q) * R * np.exp(-2 * q * d_nm) * slab_transform(q * W) ** 2
    # the whole kernel to 0.1 % at every q (the near field's O((q dz)^2) included) ...
    assert np.all(np.abs(G - bare - image) <= 1e-3 * bare)
    # ... and the image part to 0.5 % wherever it is more than 5 % of the kernel
    big = np.abs(image) > 0.05 * bare
    assert big.sum() >= 3
    assert_allclose((G - bare)[big], image[big], rtol=5e-3)
    if c_nm == 0:  # the field above the slab, where the gates would be: a slab and its image
        k = int(np.argmin(np.abs(kernel.z - d_nm / 2)))
        z_k = kernel.z[k]
        above = np.array([kernel.field(qi)[k] for qi in q])
        exact = (2 * np.pi / (eps * q) * (np.exp(-q * (d_nm - z_k)) - np.exp(-q * (d_nm + z_k)))
                 * slab_transform(q * W))
        assert_allclose(above, exact, rtol=2e-3)


def plane_image_meV(l_nm: float, d_nm: float, eps: float) -> float:
    """Image part of U of a Gaussian orbital ``exp(-r^2/2l^2)`` in a slab ``d`` below a
    grounded plane, uniform ``eps``: ``-(k/eps) int_0^inf exp(-q^2 l^2/2 - 2 q d) L(qW)^2 dq``."""

    def f(q: float) -> float:
        return np.exp(-0.5 * (q * l_nm) ** 2 - 2 * q * d_nm) * slab_transform(q * W) ** 2

    value, _ = integrate.quad(f, 0, np.inf, epsabs=1e-13, epsrel=1e-11, limit=400)
    return -K_MEV_NM / eps * value


def gaussian(grid: LateralGrid, l_nm: float) -> np.ndarray:
    X, Y = np.meshgrid(grid.x_nm, grid.y_nm)
    w = np.exp(-(X**2 + Y**2) / (2 * l_nm**2))
    return w / np.sqrt(np.sum(w**2) * grid.spacing_nm**2)


def plane_device(size_nm: float, h_nm: float, coverage: float = 1.0):
    """A gate over the whole box (``coverage`` of its side) 20 nm above the slab, eps 16."""
    grid = LateralGrid.from_size(h_nm, (size_nm, size_nm))
    X, Y = np.meshgrid(grid.x_nm, grid.y_nm)
    half = coverage * size_nm / 2 + 1e-9
    cov = ((np.abs(X) <= half) & (np.abs(Y) <= half)).astype(float)[None]
    design = GateDesign(names=("G",), roles=("screening",), coverage=cov,
                        dot_centres_nm=np.zeros((1, 2)), grid=grid)
    z = np.arange(0.0, 61.0, 2.0)
    return design, stack(z, np.full(z.size - 1, 16.0), 40.0, gate_nm=(10.0, 20.0)), grid


def test_a_gate_over_the_whole_box_is_a_grounded_plane():
    """The metal part on the 3D grid plus the layered part: a plane 20 nm above the slab.
    The box's bottom lies 10 nm under the slab: a grounded bottom would fail this."""
    design, grid_z, grid = plane_device(500.0, 5.0)
    device = DeviceElectrostatics(design, grid_z, well_width_nm=W)
    w = gaussian(grid, 10.0)
    s = device.screened_U(w[None], grid.x_nm, grid.y_nm, material=MAT)
    assert_allclose(s.U_meV, s.bare_meV + s.stack_meV + s.metal_meV)
    exact = plane_image_meV(10.0, 20.0, 16.0)
    assert_allclose(s.U_meV - s.bare_meV, exact, rtol=2e-3)  # measured 1e-4
    # the metal carries what the top face 40 nm up does not: both parts matter
    assert s.metal_meV[0] < 0.3 * exact


def test_the_metal_part_converges_at_off_node_gate_edges():
    """A 46 x 62 nm gate whose edges miss the nodes: the metal part at h = 5 nm is within
    1 % of h = 2.5 nm (measured 0.07 %; 0.04 % from h = 1.25 nm)."""
    from qdlib.layouts.gates import coverage_rectangle

    metal = []
    for h in (5.0, 2.5):
        grid = LateralGrid.from_size(h, (200.0, 200.0))
        cov = coverage_rectangle(grid, (-23.0, 23.0), (-31.0, 31.0))[None]
        design = GateDesign(names=("G",), roles=("plunger",), coverage=cov,
                            dot_centres_nm=np.zeros((1, 2)), grid=grid)
        z = np.arange(0.0, 61.0, 2.0)
        device = DeviceElectrostatics(design, stack(z, np.full(z.size - 1, 16.0), 40.0,
                                                    gate_nm=(10.0, 20.0)), well_width_nm=W)
        w = gaussian(grid, 10.0)[None]
        metal.append(device.screened_U(w, grid.x_nm, grid.y_nm, material=MAT).metal_meV[0])
    assert metal[1] < -0.1
    assert_allclose(metal[0], metal[1], rtol=0.01)


def test_thomson_a_larger_gate_lowers_U():
    """Electrostatic self-energy falls with every conductor added (Thomson's theorem)."""
    values = {}
    for coverage in (0.3, 1.0):
        design, grid_z, grid = plane_device(200.0, 5.0, coverage)
        device = DeviceElectrostatics(design, grid_z, well_width_nm=W)
        values[coverage] = device.screened_U(
            gaussian(grid, 10.0)[None], grid.x_nm, grid.y_nm, material=MAT
        ).U_meV[0]
    assert values[1.0] < values[0.3]


def layered_device(size_nm: float, gate_nm: float = 60.0):
    """A square gate (10-20 nm deep) under 10 nm of vacuum, eps 10 down to 50 nm, eps 16
    below: the box's bottom 130 nm under the 2DEG, as in the default stack."""
    from qdlib.layouts.gates import coverage_rectangle

    grid = LateralGrid.from_size(5.0, (size_nm, size_nm))
    half = gate_nm / 2
    cov = coverage_rectangle(grid, (-half, half), (-half, half))[None]
    design = GateDesign(names=("G",), roles=("plunger",), coverage=cov,
                        dot_centres_nm=np.zeros((1, 2)), grid=grid)
    z = np.arange(0.0, 181.0, 2.0)
    eps = np.where(z[1:] <= 10 + 1e-9, 1.0, np.where(z[1:] <= 50 + 1e-9, 10.0, 16.0))
    return design, stack(z, eps, 50.0, gate_nm=(10.0, 20.0)), grid


def test_neither_the_box_bottom_nor_its_sides_are_image_planes():
    """The carrier's image charges belong to one carrier over a half-space substrate: the
    metal part is converged in the depth of its box and in its width, where the grounded
    bottom 130 nm down moves it by more (measured 4 %), and in its width (the 200 and 400 nm
    boxes, 400 and 600 nm with the default margin: 0.5 % apart), where Neumann sides would
    mirror the carrier into a lattice (measured: a 200 nm box without margin then gives a
    metal part 2x an 800 nm box's)."""
    metal = {}
    for size, depths in ((200.0, (1000.0,)), (400.0, (None, 1000.0, 3000.0))):
        design, grid_z, grid = layered_device(size)
        w = gaussian(grid, 10.0)[None]
        for depth in depths:
            device = DeviceElectrostatics(design, grid_z, well_width_nm=W, depth_nm=depth)
            metal[size, depth] = device.screened_U(
                w, grid.x_nm, grid.y_nm, material=MAT
            ).metal_meV[0]
    assert metal[400.0, 1000.0] < -0.5
    assert_allclose(metal[400.0, 3000.0], metal[400.0, 1000.0], rtol=1e-3)
    assert abs(metal[400.0, None] / metal[400.0, 1000.0] - 1) > 0.01
    assert_allclose(metal[200.0, 1000.0], metal[400.0, 1000.0], rtol=0.01)


def test_a_dielectric_interface_images_the_carrier_by_its_closed_form():
    """No metal: a Gaussian carrier ``d`` below an interface to eps 10 that runs far up to
    the top face, in eps 16 with the box's bottom only 20 nm below the slab. The image part is
    ``(eps - eps_a)/(eps + eps_a)`` times a grounded plane's, negated (Jackson 4.4): the
    substrate below is a half-space, whatever the box's depth."""
    grid = LateralGrid.from_size(5.0, (200.0, 200.0))
    corner = np.zeros((1, *grid.shape))
    corner[0, 0, 0] = 1.0  # a gate on the grounded top face: no metal below it
    design = GateDesign(names=("G",), roles=("plunger",), coverage=corner,
                        dot_centres_nm=np.zeros((1, 2)), grid=grid)
    d, c = 12.0, 1e5
    z = np.concatenate([c - np.geomspace(c, 1.0, 80), [c], c + np.arange(1.0, d + W + 21.0)])
    eps = np.where(z[1:] <= c + 1e-9, 10.0, 16.0)
    device = DeviceElectrostatics(design, stack(z, eps, c + d), well_width_nm=W, depth_nm=None)
    s = device.screened_U(gaussian(grid, 10.0)[None], grid.x_nm, grid.y_nm, material=MAT)
    R = (16.0 - 10.0) / (16.0 + 10.0)
    assert s.metal_meV[0] == 0.0
    assert_allclose(s.stack_meV[0], -R * plane_image_meV(10.0, d, 16.0), rtol=0.01)


def test_shift_moves_the_density_under_its_gates():
    design, grid_z, grid = plane_device(200.0, 5.0, 0.3)
    device = DeviceElectrostatics(design, grid_z, well_width_nm=W, margin_nm=0.0)
    x, y = grid.x_nm, grid.y_nm
    X, Y = np.meshgrid(x, y)
    w = np.exp(-((X - 12.5) ** 2 + Y**2) / 200.0)
    w /= np.sqrt(np.sum(w**2) * 25.0)
    moved = device._on_poisson_grid(w, x, y, np.array([-12.5, 0.0]))
    centred = gaussian(grid, 10.0) ** 2
    # a cubic spline of a 7 nm-wide density on 5 nm nodes: 0.35 % of the peak
    assert_allclose(moved, centred / (centred.sum() * 25.0), atol=5e-3 * moved.max())
    assert abs(np.sum(moved * X) * 25.0) < 1e-3  # its centroid moved by -12.5 nm exactly
    with pytest.raises(ValueError, match=r"outside the Poisson box.*grid\.size_nm"):
        device._on_poisson_grid(w, x, y, np.array([150.0, 0.0]))


def test_the_slab_must_have_a_width_and_stay_in_one_layer():
    z = np.arange(0.0, 61.0, 2.0)
    eps = np.where(z[1:] <= 44.0 + 1e-9, 10.0, 16.0)
    grid = stack(z, eps, 40.0)
    with pytest.raises(ValueError, match="crosses a dielectric interface"):
        carrier_slab(grid, W)
    with pytest.raises(ValueError, match="well_width_nm must be > 0"):
        carrier_slab(grid, 0.0)
    with pytest.raises(ValueError, match="leaves the box"):
        carrier_slab(stack(z, np.full(z.size - 1, 16.0), 56.0), W)


def test_deepened_keeps_the_box_and_adds_growing_cells():
    z = np.arange(0.0, 61.0, 2.0)
    grid = stack(z, np.full(z.size - 1, 16.0), 40.0)
    deep = deepened(grid, 1000.0)
    assert_allclose(deep.z_nm[: z.size], z)
    assert deep.z_nm[-1] >= 1040.0 > deep.z_nm[-2]
    assert_allclose(np.diff(deep.z_nm)[z.size - 1 :] / np.diff(deep.z_nm)[z.size - 2 : -1], 1.25)
    assert np.array_equal(deepened(grid, 10.0).z_nm, z)


def test_widened_continues_the_edge_coverage_outwards():
    grid = LateralGrid.from_size(5.0, (40.0, 30.0))
    cov = np.zeros((2, *grid.shape))
    cov[0, :, :3] = 1.0  # a lead through the left edge
    cov[1, 2:4, 3:5] = 1.0  # a gate inside
    design = GateDesign(names=("L", "G"), roles=("screening", "plunger"), coverage=cov,
                        dot_centres_nm=np.zeros((1, 2)), grid=grid)
    wide = widened(design, 12.0)  # rounded up to 3 cells
    assert_allclose(wide.grid.x_nm[[0, -1]], [-35.0, 35.0])
    assert_allclose(wide.grid.y_nm[[0, -1]], [-30.0, 30.0])
    assert_allclose(np.diff(wide.grid.x_nm), 5.0)
    assert np.array_equal(wide.coverage[:, 3:-3, 3:-3], cov)
    assert np.all(wide.coverage[0, :, :6] == 1.0) and not wide.coverage[0, :, 6:].any()
    assert wide.coverage[1].sum() == cov[1].sum()
    assert widened(design, 0.0) is design
    with pytest.raises(ValueError, match="margin_nm"):
        widened(design, -5.0)


def test_grounded_sides_hold_the_field_at_zero_there():
    """A unit gate in a box with grounded sides: zero on the sides, positive inside, below
    the Neumann box's field everywhere (the sides take flux)."""
    from qdlib.electrostatics.poisson import PoissonProblem
    from qdlib.layouts.gates import coverage_rectangle

    grid = LateralGrid.from_size(5.0, (100.0, 100.0))
    cov = coverage_rectangle(grid, (-20.0, 20.0), (-20.0, 20.0))[None]
    design = GateDesign(names=("G",), roles=("plunger",), coverage=cov,
                        dot_centres_nm=np.zeros((1, 2)), grid=grid)
    z = np.arange(0.0, 61.0, 2.0)
    grid_z = stack(z, np.full(z.size - 1, 16.0), 40.0, gate_nm=(10.0, 20.0))
    fields = {}
    for grounded in (False, True):
        problem = PoissonProblem(design, grid_z, grounded_sides=grounded)
        (result,) = problem.solve_dirichlet(problem.unit_dirichlet.copy(), rtol=1e-10)
        fields[grounded] = result.phi
    phi = fields[True]
    for side in (phi[:, 0], phi[:, -1], phi[:, :, 0], phi[:, :, -1]):
        assert np.all(side == 0.0)
    k = 20  # the 2DEG plane
    assert phi[k, 10, 10] > 0.05
    assert np.all(phi[1:-1, 1:-1, 1:-1] <= fields[False][1:-1, 1:-1, 1:-1] + 1e-12)


def test_the_default_kernel_is_the_well_form_factor():
    """``coulomb_fourier(kernel=F(qW))`` is the default, and U is linear in the kernel."""
    from qdlib.hubbard.coulomb import coulomb_fourier

    grid = LateralGrid.from_size(2.0, (80.0, 80.0))
    w = gaussian(grid, 8.0)
    default = coulomb_fourier(w, 2.0, W, MAT)
    given = coulomb_fourier(w, 2.0, W, MAT, kernel=lambda q: z_form_factor(q * W))
    assert_allclose(given, default, rtol=1e-14)  # q W in nm or in a_B: round-off only
    halved = coulomb_fourier(w, 2.0, W, MAT, kernel=lambda q: 0.5 * z_form_factor(q * W))
    assert_allclose(halved, default / 2, rtol=1e-12)
