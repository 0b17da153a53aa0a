"""Layer stack and its vertical grid."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from qdlib.layouts.heterostructure import Heterostructure, Layer


def test_paper_stack_on_the_paper_grid(paper_layers):
    grid = Heterostructure(paper_layers(), "gates", 70.0).grid(1.0)
    assert grid.nz == 127  # the paper's 127 vertical nodes
    assert grid.gate_k == (30, 40) and grid.k_2deg == 70
    assert_allclose(grid.eps_segment[:30], 1.0)
    assert_allclose(grid.eps_segment[30:70], 10.0)
    assert_allclose(grid.eps_segment[70:], 16.0)


def test_interfaces_lie_on_nodes_for_uneven_thicknesses():
    stack = Heterostructure(
        (Layer("a", 7.0, 1.0), Layer("g", 3.0, 5.0), Layer("b", 11.0, 2.0), Layer("c", 5.0, 3.0)),
        "g",
        21.0,
    )
    z = stack.grid(2.0).z_nm
    for edge in stack.interfaces_nm:
        assert np.min(np.abs(z - edge)) == 0.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(gate_layer="metal"), "not one of the layers"),
        (dict(two_deg_depth_nm=35.0), "inside the gate layer"),
        (dict(two_deg_depth_nm=500.0), "strictly inside"),
    ],
)
def test_bad_stacks(kwargs, message, paper_layers):
    with pytest.raises(ValueError, match=message):
        stack = {"gate_layer": "gates", "two_deg_depth_nm": 70.0, **kwargs}
        Heterostructure(paper_layers(), **stack)


def test_2deg_off_node_is_an_error(paper_layers):
    with pytest.raises(ValueError, match="not on a grid node"):
        Heterostructure(paper_layers(), "gates", 71.5).grid(2.0)
    with pytest.raises(ValueError, match="thickness_nm must be >= 0"):
        Layer("x", -1.0, 2.0)


def test_refined_splits_every_cell_and_keeps_the_planes():
    """``StackGrid.refined``: a 5 nm layer gets 2 cells at dz 2 nm and 5 at dz 1 nm, so
    ``grid(dz / 2)`` does not halve every cell; ``refined(2)`` does, keeping the old nodes,
    the permittivities, the gate layer and the 2DEG plane at their depths."""
    het = Heterostructure(
        (Layer("vacuum", 10.0, 1.0), Layer("gates", 5.0, 10.0), Layer("spacer", 30.0, 10.0),
         Layer("well", 20.0, 16.0)), "gates", 45.0)
    base = het.grid(2.0)
    assert het.grid(1.0).nz != 2 * base.nz - 1
    for f in (2, 4):
        fine = base.refined(f)
        assert fine.nz == f * (base.nz - 1) + 1
        np.testing.assert_allclose(fine.z_nm[::f], base.z_nm)
        np.testing.assert_allclose(np.diff(fine.z_nm), np.repeat(np.diff(base.z_nm) / f, f))
        mid = 0.5 * (fine.z_nm[1:] + fine.z_nm[:-1])
        np.testing.assert_array_equal(fine.eps_segment, base.eps_segment[
            np.searchsorted(base.z_nm, mid) - 1])
        pairs = ((base.k_2deg, fine.k_2deg), *zip(base.gate_k, fine.gate_k, strict=True))
        for k_base, k_fine in pairs:
            assert fine.z_nm[k_fine] == base.z_nm[k_base]
    np.testing.assert_array_equal(base.refined(1).z_nm, base.z_nm)
    with pytest.raises(ValueError, match="integer >= 1"):
        base.refined(0)
