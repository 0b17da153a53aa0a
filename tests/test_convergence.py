"""The t convergence study on the synthetic double well of test_hubbard."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_hubbard import CENTRES, MAT, Z0, unit_chain, window

from qdlib.states.sites import DEFAULT_SETTINGS
from qdlib.tables.convergence import poisson_convergence, refined, t_convergence


def test_refined_keeps_the_nodes_and_the_window():
    w = window(unit_chain(70.0), Z0).potential
    fine = refined(w, 2)
    assert fine.sizes == {"y": 2 * w.sizes["y"] - 1, "x": 2 * w.sizes["x"] - 1}
    assert_allclose(fine.values[::2, ::2], w.transpose("y", "x").values, atol=1e-9)


def test_grid_t_converges_at_second_order_and_lcho_to_the_grid():
    """The two Richardson references agree (the O(h^2) law holds), the grid error falls by
    4x per halving, and a large LCHO basis reaches the grid value on every grid."""
    moved = window(unit_chain(70.0), Z0)
    ds = t_convergence([moved.potential], [moved.centres_nm], material=MAT, n_shells=(4, 8))
    assert list(ds.basis.values) == ["grid", "lcho4", "lcho8", "default"]
    assert ds.spacing.values[0] / ds.spacing.values[-1] == 4
    ref, coarse = float(ds.t_reference[0]), float(ds.t_reference_coarse[0])
    assert_allclose(coarse, ref, rtol=2e-3)
    err = ds.t_rel_error.sel(basis="grid").values[0]
    assert abs(err[0]) > 1e-3  # the coarse grid is visibly off ...
    assert_allclose(err[0] / err[1], 4.0, rtol=0.1)  # ... by O(h^2)
    assert_allclose(ds.t.sel(basis="lcho8").values, ds.t.sel(basis="grid").values, rtol=2e-3)
    assert_allclose(ds.t_rel_error.values, ds.t.values / ref - 1, rtol=1e-12)
    assert np.all(ds.U.values > 0) and CENTRES.shape == (2, 2)


@pytest.mark.parametrize(("barrier_V", "t_meV"), [(0.0, 0.132), (-0.02, 0.055)])
def test_default_settings_reach_the_h_to_0_reference_on_the_poisson_grid(barrier_V, t_meV):
    """The claim behind the defaults (n_shell 6, fourth-order stencil): on the Poisson grid
    itself t is within 0.5 % of the h -> 0 grid reference (measured 0.12 %), while the paper's
    settings (n_shell 4, 5-point) miss it by 1.4-2.5 % here and 3-7 % on the model design."""
    assert (DEFAULT_SETTINGS.n_shell, DEFAULT_SETTINGS.fd_order) == (6, 4)
    moved = window(unit_chain(70.0), {**Z0, "B1": barrier_V})
    ds = t_convergence([moved.potential], [moved.centres_nm], material=MAT, n_shells=(4,))
    assert_allclose(abs(float(ds.t_reference[0])), t_meV, rtol=0.02)
    err = ds.t_rel_error.sel(basis=["default", "lcho4"]).values[0, :, 0]
    assert abs(err[0]) < 0.005
    assert abs(err[1]) > 0.01
    assert ds.attrs["default_fd_order"] == 4


def test_poisson_convergence_extrapolates_both_spacings_of_the_workflow_solve():
    """The Poisson half of the study on the model design (small box, Poisson at 2.5 nm laterally
    as by default, dz 5 nm; ~15 s): its ``default`` setting is the plain unit-potential solve
    bit for bit, each axis's successive differences shrink by about the O(h^2) factor 4
    (measured 3.4 and 4.8 laterally, 3.7 and 3.4 vertically) and the finest grids lie
    closer to the reference than the default. Here t is 6-9 % below it at |t| = 0.17 and
    0.79 meV, and t of the unit potentials extrapolated from (h, dz), (h/2, dz), (h, dz/2)
    is within 0.2 % of it."""
    from conftest import _paper_layers

    from qdlib.electrostatics.poisson import PoissonProblem
    from qdlib.electrostatics.unit_potentials import at_nodes_of, unit_potentials
    from qdlib.hubbard.model import hubbard_parameters
    from qdlib.layouts.gates import LateralGrid
    from qdlib.layouts.heterostructure import Heterostructure
    from qdlib.layouts.shapes import model_design
    from qdlib.states.sites import HubbardSettings
    from qdlib.states.window import potential_at_pitch

    het = Heterostructure(_paper_layers(60.0), "gates", 70.0)

    def rasterise(r: int):
        return model_design(LateralGrid.from_size(5.0 / r, (300.0, 200.0)), pitch_nm=105.0)

    settings = HubbardSettings(coulomb="fourier", margin_nm=80.0)
    voltages = [{"B0": -2.0, "P0": 1.2, "B1": b1, "P1": 1.2, "B2": -2.0} for b1 in (0.6, 0.72)]
    ds = poisson_convergence(rasterise, het.grid(5.0), voltages, refine=2, dz_nm=5.0,
                             material=MAT, settings=settings)
    assert list(ds.setting.values) == ["default", "h/2", "2h", "dz/2", "dz/4"]
    assert_allclose(ds.poisson_spacing.values, [2.5, 1.25, 5.0, 2.5, 2.5])
    assert_allclose(ds.dz.values, [5.0, 5.0, 5.0, 2.5, 1.25])

    nodes = rasterise(1)
    unit = at_nodes_of(unit_potentials(PoissonProblem(rasterise(2), het.grid(5.0))), nodes.grid)
    w = potential_at_pitch(unit, voltages[1], centres_nm=nodes.dot_centres_nm, material=MAT,
                           margin_nm=80.0)
    hp = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT, settings=settings)
    assert float(ds.t.sel(setting="default")[1]) == hp.t_meV[0, 1]

    assert np.all((ds.lateral_ratio > 2.5) & (ds.lateral_ratio < 6)), ds.lateral_ratio.values
    assert np.all((ds.dz_ratio > 2) & (ds.dz_ratio < 6)), ds.dz_ratio.values
    assert np.all(ds.t_rel_error.sel(setting="default") < -0.03)
    # The finest grids are closer to the reference than the default is.
    err = np.abs(ds.t_rel_error.values)
    assert np.all(err[:, 1] < err[:, 0]) and np.all(err[:, 4] < err[:, 3])
    # poisson.richardson: the unit potentials extrapolated from default, h/2 and dz/2, against
    # the reference extrapolated in t from h/2 and dz/4 (measured 0.20 % and 0.06 %).
    assert np.all(np.abs(ds.t_richardson_rel_error.values) < 0.004), ds.t_richardson_rel_error
