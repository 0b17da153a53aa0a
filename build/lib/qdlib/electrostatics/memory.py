"""Peak memory of a Poisson job, from its grids: what a ``unit_potentials`` job asks for.

A batched multigrid solve (:meth:`qdlib.electrostatics.poisson.PoissonProblem.solve_many`) of
``g`` gates on ``n`` nodes peaks at

    bytes = n * max(SETUP, SOLVE + COLUMN * min(g, batch) + FIELD * g)

above the interpreter's :data:`BASE_MB`: the operator's assembly and multigrid set-up
(``SETUP``), the operator, its hierarchy and the line smoother during the solve (``SOLVE``),
the Krylov and multigrid vectors of each right-hand side solved together (``COLUMN``) and each
gate's kept 3D field (``FIELD``, float64). A job's peak is its largest solve: the plain one on
the Poisson grid, and with ``poisson.richardson`` the patch (or the whole box) at ``h/2``
and at ``dz/2`` (:func:`qdlib.electrostatics.richardson.richardson_unit_potentials`).
The constants are fitted to measured peaks (``docs/benchmarks.md``, "Memory of a Poisson
job"), rounded up.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from qdlib.electrostatics.richardson import Patch
from qdlib.layouts.gates import GateDesign

__all__ = [
    "BASE_MB",
    "design_job_mb",
    "machine_mb",
    "memory_warnings",
    "poisson_job_mb",
    "solve_mb",
]

BASE_MB = 200.0
"""The interpreter, numpy, scipy and the design records (MB)."""
SETUP_B = 940.0
"""Bytes per node while the operator and its multigrid hierarchy are built."""
SOLVE_B = 540.0
"""Bytes per node of the operator, hierarchy and smoother during a solve."""
COLUMN_B = 95.0
"""Bytes per node of each right-hand side solved together."""
FIELD_B = 8.0
"""Bytes per node of each gate's kept field."""
BATCH = 8
"""Right-hand sides :meth:`~qdlib.electrostatics.poisson.PoissonProblem.solve_many` solves
together (its default)."""


def solve_mb(n_nodes: int, n_gates: int, *, batch: int = BATCH) -> float:
    """Peak memory (MB, 1e6 bytes) of a batched solve of ``n_gates`` gates on ``n_nodes``
    nodes, the interpreter's :data:`BASE_MB` included."""
    per_node = max(SETUP_B, SOLVE_B + COLUMN_B * min(n_gates, batch) + FIELD_B * n_gates)
    return BASE_MB + n_nodes * per_node / 1e6


def poisson_job_mb(design: GateDesign, nz: int, poisson: Mapping[str, Any]) -> float:
    """Peak memory (MB) of the ``unit_potentials`` job of ``design`` (rasterised on the
    Poisson grid, ``grid.spacing_nm / poisson.lateral_refine``) over ``nz`` vertical planes,
    under the ``poisson`` config block: its largest solve."""
    ny, nx = design.grid.shape
    g = len(design.names)
    solves = [ny * nx * nz]
    if poisson["richardson"]:
        margin = poisson["richardson_margin_nm"]
        if margin is None:
            lateral = ny * nx
        else:
            iy, ix = Patch.around(np.asarray(design.dot_centres_nm), design.grid,
                                  margin).index(design.grid)
            lateral = len(iy) * len(ix)
        solves += [4 * lateral * nz, lateral * (2 * nz - 1)]  # at h/2, at dz/2
    return solve_mb(max(solves), g)


def machine_mb() -> float:
    """This machine's physical memory (MB)."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 1e6


def design_job_mb(
    config: Mapping[str, Any], name: str, *, poisson: Mapping[str, Any] | None = None
) -> float:
    """Peak memory (MB) of the ``unit_potentials`` job of the design ``name`` of ``config``
    (one of :func:`qdlib.layouts.design.all_designs`), its gates rasterised as the rule's;
    ``poisson`` in place of the config's block (the convergence study's whole-box solves)."""
    from qdlib.config import resolve_path
    from qdlib.layouts.design import all_designs, build_design, read_design_files
    from qdlib.layouts.heterostructure import Heterostructure

    spec = all_designs(config)[name]
    paths = {k: str(resolve_path(spec[k])) for k in ("image", "gds", "legend") if k in spec}
    design = build_design(spec, config["grid"], refine=int(config["poisson"]["lateral_refine"]),
                          **read_design_files(spec, paths))
    heterostructure = config["heterostructure"]
    nz = Heterostructure.from_config(heterostructure).grid(float(heterostructure["dz_nm"])).nz
    return poisson_job_mb(design, nz, config["poisson"] if poisson is None else poisson)


def memory_warnings(config: Mapping[str, Any], *, available_mb: float | None = None) -> list[str]:
    """The designs whose Poisson job needs more than ``available_mb`` (default: this machine's
    memory), as one line naming the keys that set the jobs' size (none: an empty list)."""
    from qdlib.layouts.design import all_designs

    available = machine_mb() if available_mb is None else available_mb
    need = {name: design_job_mb(config, name) for name in all_designs(config)}
    over = {name: mb for name, mb in need.items() if mb > available}
    if not over:
        return []
    listed = ", ".join(f"{name} {mb / 1e3:.1f} GB" for name, mb in over.items())
    return [
        f"Poisson jobs need more memory than the {available / 1e3:.1f} GB here ({listed}); "
        "fix: a coarser grid.spacing_nm, a smaller grid.size_nm (or the design's grid), "
        "poisson.lateral_refine 1 or a smaller poisson.richardson_margin_nm, or run them "
        "where there is more (SLURM asks each job's estimate)"
    ]
