"""Geometric multigrid of the Poisson solver: its interpolation and hierarchies of several
levels, against AMG on the same problem."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from qdlib.electrostatics.multigrid import Multigrid, _coarse_nodes, _interp_1d
from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.heterostructure import Heterostructure, Layer
from qdlib.layouts.shapes import model_design


@pytest.mark.parametrize("n", [2, 3, 4, 5, 8, 9])
def test_lateral_interpolation_is_exact_for_linear_functions(n):
    at = _coarse_nodes(n)
    assert at[0] == 0 and at[-1] == n - 1  # both Neumann side nodes are coarse nodes
    P = _interp_1d(n)
    x = np.arange(n, dtype=float)
    assert_allclose(P @ (3.0 + 0.5 * x[at]), 3.0 + 0.5 * x, atol=1e-14)


def test_gmg_on_even_node_counts_and_several_levels():
    # 40 x 28 nodes (even: last coarse interval is one cell), max_coarse small enough for
    # four levels; the field must agree with AMG's.
    grid = LateralGrid.from_size(10.0, (390.0, 270.0))
    stack = Heterostructure(
        (Layer("vacuum", 20, 1.0), Layer("gates", 10, 10.0), Layer("well", 60, 16.0)),
        "gates",
        50.0,
    ).grid(5.0)
    problem = PoissonProblem(model_design(grid), stack)
    assert grid.shape == (28, 40)
    problem._gmg = Multigrid(problem, max_coarse=500)
    assert len(problem.gmg.levels) >= 4
    Z = np.array([1.0, 0.5, 0.0, -0.5, 1.0])
    gmg = problem.solve(Z, rtol=1e-10)
    amg = problem.solve(Z, method="amg", rtol=1e-10)
    assert gmg.n_iter <= 12
    assert_allclose(gmg.phi, amg.phi, rtol=0, atol=1e-8)
    problem._gmg = Multigrid(problem, coarse="galerkin", max_coarse=500)
    assert_allclose(problem.solve(Z, rtol=1e-10).phi, amg.phi, rtol=0, atol=1e-8)
    # One level: the "cycle" is the sparse LU itself, CG stops after one step.
    problem._gmg = Multigrid(problem, max_coarse=10**6)
    assert len(problem.gmg.levels) == 1
    one = problem.solve(Z, rtol=1e-10)
    assert one.n_iter == 1
    assert_allclose(one.phi, amg.phi, rtol=0, atol=1e-8)
