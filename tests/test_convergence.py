"""The t convergence study on the synthetic double well of test_hubbard."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_hubbard import CENTRES, MAT, Z0, unit_chain, window

from qdlib.convergence import refined, t_convergence
from qdlib.hubbard import DEFAULT_SETTINGS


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
