"""Layer stack and its vertical grid."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from qdlib.heterostructure import Heterostructure, Layer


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
