"""Richardson extrapolation of the unit potentials in the Poisson spacing.

:func:`extrapolated` combines solves at ``(h, dz)``, ``(h/2, dz)`` and ``(h, dz/2)`` into the
``h, dz -> 0`` estimate ``phi_h + (4/3)(phi_{h/2} - phi_h) + (4/3)(phi_{dz/2} - phi_h)`` (both
errors ``O(h^2)``). :func:`richardson_unit_potentials` does the finer solves only on a
:class:`Patch` reaching ``margin_nm`` beyond the dots, its sides held at the ``(h, dz)`` field
(``docs/design.md``, "Converged Poisson").
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg  # noqa: F401 -- sp.linalg
import xarray as xr

from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.unit_potentials import unit_potentials_at, unit_potentials_logged
from qdlib.layouts.gates import GateDesign, LateralGrid, subgrid_stride
from qdlib.layouts.heterostructure import StackGrid


def extrapolated(units: xr.Dataset, lateral: xr.Dataset, vertical: xr.Dataset) -> xr.Dataset:
    """Unit potentials extrapolated to Poisson spacings ``h, dz -> 0`` (Richardson).

    ``units`` is solved at lateral spacing ``h`` and vertical ``dz``, ``lateral`` at ``h/2``
    and ``dz``, ``vertical`` at ``h`` and ``dz/2`` (every cell split in two:
    :meth:`qdlib.layouts.heterostructure.StackGrid.refined`), all kept at the same nodes
    (:func:`qdlib.electrostatics.unit_potentials.at_nodes_of`). For errors ``C_h h^2 + C_z dz^2``,
    which add (they come from different links of the operator),

    ``phi_R = phi + 4/3 (phi_{h/2} - phi) + 4/3 (phi_{dz/2} - phi)``

    is exact to higher order (``poisson.richardson``; its accuracy in t is measured in
    ``docs/design.md``, "Convergence of t in the Poisson grid"). ``phi_xz`` stays the
    ``(h, dz)`` solve's (the cuts' nodes differ); ``residual`` is the largest of the three
    solves', ``n_iter`` and ``solve_seconds`` their sums.

    Raises
    ------
    ValueError
        The solves have other gates or nodes, or are not at ``h/2`` and ``dz/2``.
    """
    for other, name in ((lateral, "lateral"), (vertical, "vertical")):
        if list(other["gate"].values) != list(units["gate"].values) or not (
            np.array_equal(other["x"].values, units["x"].values)
            and np.array_equal(other["y"].values, units["y"].values)
        ):
            raise ValueError(f"the {name} solve has other gates or nodes than the base solve")
    h = float(units.attrs["poisson_spacing_nm"])
    if not np.isclose(float(lateral.attrs["poisson_spacing_nm"]), h / 2, rtol=1e-9):
        raise ValueError(f"the lateral solve is not at h/2 = {h / 2} nm")
    if vertical.sizes["z"] != 2 * units.sizes["z"] - 1 or vertical.attrs[
        "poisson_spacing_nm"
    ] != units.attrs["poisson_spacing_nm"]:
        raise ValueError("the vertical solve is not the base grid with every z cell halved")
    out = units.copy()
    for key in ("phi", "phi0"):
        out[key] = units[key] + 4.0 / 3.0 * (
            (lateral[key] - units[key]) + (vertical[key] - units[key])
        )
        out[key].attrs = units[key].attrs
    solves = (units, lateral, vertical)
    for key, combine in (("residual", np.max), ("n_iter", np.sum), ("solve_seconds", np.sum)):
        values = combine([ds[key].values for ds in solves], axis=0)
        out[key] = (units[key].dims, values, units[key].attrs)
    out.attrs = {
        **units.attrs,
        "richardson": "phi + 4/3 (phi(h/2) - phi) + 4/3 (phi(dz/2) - phi)",
        "richardson_lateral_spacing_nm": h / 2,
        "richardson_vertical_planes": int(vertical.sizes["z"]),
    }
    return out


@dataclass(frozen=True)
class Patch:
    """A lateral sub-box ``x_nm[0] <= x <= x_nm[1]``, ``y_nm[0] <= y <= y_nm[1]`` of the
    Poisson box, its sides on nodes of the design grid (so on every finer Poisson grid too)."""

    x_nm: tuple[float, float]
    y_nm: tuple[float, float]

    @classmethod
    def around(cls, centres_nm: np.ndarray, nodes: LateralGrid, margin_nm: float) -> Patch:
        """The smallest patch on ``nodes`` reaching ``margin_nm`` beyond the dot centres on
        every side, clipped to the box."""
        centres = np.asarray(centres_nm, dtype=float).reshape(-1, 2)
        if centres.size == 0:
            raise ValueError("a patch around the dots needs the design's dot centres")
        tol = 1e-9 * nodes.spacing_nm

        def snap(axis: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
            i = max(int(np.searchsorted(axis, lo + tol, side="right")) - 1, 0)
            j = min(int(np.searchsorted(axis, hi - tol, side="left")), axis.size - 1)
            return float(axis[i]), float(axis[j])

        lo, hi = centres.min(axis=0) - margin_nm, centres.max(axis=0) + margin_nm
        return cls(snap(nodes.x_nm, lo[0], hi[0]), snap(nodes.y_nm, lo[1], hi[1]))

    def index(self, grid: LateralGrid) -> tuple[np.ndarray, np.ndarray]:
        """``(iy, ix)``: the nodes of ``grid`` inside the patch, its sides included."""
        tol = 1e-9 * grid.spacing_nm

        def inside(axis: np.ndarray, lo_hi: tuple[float, float]) -> np.ndarray:
            return np.flatnonzero((axis >= lo_hi[0] - tol) & (axis <= lo_hi[1] + tol))

        return inside(grid.y_nm, self.y_nm), inside(grid.x_nm, self.x_nm)

    def sides_on_box(self, grid: LateralGrid) -> tuple[bool, bool, bool, bool]:
        """Which sides ``(x low, x high, y low, y high)`` are the sides of ``grid``'s box."""
        tol = 1e-9 * grid.spacing_nm
        return (
            abs(self.x_nm[0] - grid.x_nm[0]) < tol,
            abs(self.x_nm[1] - grid.x_nm[-1]) < tol,
            abs(self.y_nm[0] - grid.y_nm[0]) < tol,
            abs(self.y_nm[1] - grid.y_nm[-1]) < tol,
        )


def richardson_unit_potentials(
    design: GateDesign,
    finer: GateDesign,
    stack: StackGrid,
    nodes: LateralGrid,
    *,
    margin_nm: float | None,
    rtol: float = 1e-8,
    max_iter: int | None = None,
    workers: int = 1,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> xr.Dataset:
    """Unit potentials extrapolated to Poisson spacings ``h, dz -> 0`` (``poisson.richardson``).

    ``design`` is rasterised on the Poisson grid (spacing ``h``), ``finer`` the same design at
    ``h/2``; the result is kept at ``nodes``
    (:func:`qdlib.electrostatics.unit_potentials.at_nodes_of`). With ``margin_nm = None`` the whole
    box is solved again at ``h/2`` and at ``dz/2`` (:func:`extrapolated`). With a margin only the
    :class:`Patch` reaching ``margin_nm`` beyond the dot centres is: its sides are Dirichlet nodes
    holding the ``(h, dz)`` solution (linear in the refined coordinate between its nodes), except
    where they are the box's own sides, which stay Neumann (a patch as large as the box is the
    whole-box extrapolation); inside it

    ``phi_R = phi + 4/3 (phi_{h/2} - phi) + 4/3 (phi_{dz/2} - phi)``,

    outside it ``phi_R = phi`` (the correction vanishes on the sides, so ``phi_R`` stays
    continuous). The discretisation error near the dots comes from the gate edges near them;
    what the patch misses is the correction's value on its sides, carried inwards by a
    harmonic decay over the margin (measured against the whole box in ``docs/design.md``,
    "Convergence of t in the Poisson grid"). ``phi_xz`` stays the ``(h, dz)`` solve's;
    ``residual`` is the largest of the three solves', ``n_iter`` and ``solve_seconds`` their
    sums.

    Raises
    ------
    ValueError
        ``finer`` holds other gates or is not at ``h/2``, or no gate lies in the patch.
    """
    h = design.grid.spacing_nm
    if tuple(finer.names) != tuple(design.names):
        raise ValueError(f"the h/2 design has gates {list(finer.names)}, not "
                         f"{list(design.names)}")
    if not np.isclose(finer.grid.spacing_nm, h / 2, rtol=1e-9):
        raise ValueError(f"the finer design is at {finer.grid.spacing_nm} nm, not h/2 = "
                         f"{h / 2} nm")
    solver = {"rtol": rtol, "max_iter": max_iter, "workers": workers, "progress": progress,
              "log": log}
    if margin_nm is None:
        units = unit_potentials_at(design, stack, nodes, **solver)
        if log is not None:
            log("Richardson: the whole box solved at h/2 and at dz/2")
        lateral = unit_potentials_at(finer, stack, nodes, **solver)
        vertical = unit_potentials_at(design, stack.refined(2), nodes, **solver)
        return extrapolated(units, lateral, vertical)
    from scipy.interpolate import RegularGridInterpolator

    patch = Patch.around(design.dot_centres_nm, nodes, margin_nm)
    iy, ix = patch.index(nodes)
    strides = {}
    for d in (design, finer):
        jy, jx = patch.index(d.grid)
        strides[d.grid.spacing_nm] = subgrid_stride(
            LateralGrid(x_nm=d.grid.x_nm[jx], y_nm=d.grid.y_nm[jy]),
            LateralGrid(x_nm=nodes.x_nm[ix], y_nm=nodes.y_nm[iy]),
        )
    units, fields = unit_potentials_logged(design, stack, nodes, **solver)
    start = time.perf_counter()
    # The (h, dz) fields on the patch only: the sides' data come from there.
    jy, jx = patch.index(design.grid)
    block = np.stack([res.phi[:, jy[0] : jy[-1] + 1, jx[0] : jx[-1] + 1] for res in fields])
    del fields
    coarse = RegularGridInterpolator(
        (stack.z_nm, design.grid.y_nm[jy], design.grid.x_nm[jx]), np.moveaxis(block, 0, -1)
    )
    box = patch.sides_on_box(nodes)
    base = units["phi"].values[:, iy][:, :, ix]
    correction = np.zeros_like(units["phi"].values)
    diagnostics = []
    for name, d, planes in (("h/2", finer, stack), ("dz/2", design, stack.refined(2))):
        plane, solves = _patch_solve(d, planes, patch, coarse, box, rtol, max_iter or 200,
                                     workers)
        r = strides[d.grid.spacing_nm]
        correction[:, iy[:, None], ix[None, :]] += 4.0 / 3.0 * (plane[:, ::r, ::r] - base)
        diagnostics.append(solves)
        if log is not None:
            log(f"Richardson patch at {name}: {plane.shape[2]} x {plane.shape[1]} nodes x "
                f"{planes.nz} planes, CG iterations {solves['n_iter'].tolist()}")
    out = units.copy()
    out["phi"] = units["phi"] + correction
    out["phi"].attrs = units["phi"].attrs
    for key, combine in (("residual", np.max), ("n_iter", np.sum), ("solve_seconds", np.sum)):
        rows = [units[key].values, *(solves[key] for solves in diagnostics)]
        values = combine(np.asarray(rows), axis=0).astype(units[key].dtype)
        out[key] = (units[key].dims, values, units[key].attrs)
    out.attrs = {
        **units.attrs,
        "richardson": "phi + 4/3 (phi(h/2) - phi) + 4/3 (phi(dz/2) - phi) inside the patch, "
        "its sides held at the (h, dz) solution (Neumann where they are the box's)",
        "richardson_lateral_spacing_nm": finer.grid.spacing_nm,
        "richardson_vertical_planes": int(2 * stack.nz - 1),
        "richardson_margin_nm": float(margin_nm),
        "richardson_patch_x_nm": list(patch.x_nm),
        "richardson_patch_y_nm": list(patch.y_nm),
    }
    if log is not None:
        log(f"Richardson patch x {patch.x_nm} nm, y {patch.y_nm} nm: "
            f"{time.perf_counter() - start:.1f} s")
    return out


def _patch_solve(
    design: GateDesign,
    stack: StackGrid,
    patch: Patch,
    coarse: Callable[[np.ndarray], np.ndarray],
    on_box: tuple[bool, bool, bool, bool],
    rtol: float,
    max_iter: int,
    threads: int,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Every gate of ``design`` at 1 V on the patch of its grid over ``stack``: the sides
    that are the box's stay Neumann (``on_box``, :meth:`Patch.sides_on_box`), the others
    hold ``coarse((z, y, x))`` (one value per gate). Returns the 2DEG planes
    ``(gate, ny, nx)`` of the patch and each gate's ``residual``, ``n_iter`` and
    ``solve_seconds``."""
    iy, ix = patch.index(design.grid)
    cov = design.coverage[:, iy][:, :, ix]
    inside = np.flatnonzero(cov.max(axis=(1, 2)) >= 0.5)
    if inside.size == 0:
        raise ValueError(f"no gate of the design lies in the Richardson patch x {patch.x_nm}, "
                         f"y {patch.y_nm} nm: raise poisson.richardson_margin_nm")
    sub = GateDesign(
        names=tuple(design.names[g] for g in inside),
        roles=tuple(design.roles[g] for g in inside),
        coverage=cov[inside],
        dot_centres_nm=design.dot_centres_nm,
        grid=LateralGrid(x_nm=design.grid.x_nm[ix], y_nm=design.grid.y_nm[iy]),
    )
    grounded = (not on_box[0], not on_box[1], not on_box[2], not on_box[3])
    problem = PoissonProblem(sub, stack, grounded_sides=grounded)
    shape = problem.shape
    values = np.zeros((len(design.names), problem.fixed.size))
    values[inside] = problem.unit_dirichlet
    # A face plane holding gates keeps every gate's coverage, also of the gates that own no
    # node of the patch (as the box has it).
    k0, k1 = stack.gate_k
    for k in (0, shape[0] - 1):
        if k0 <= k <= k1:
            at = np.searchsorted(problem.fixed, np.ravel_multi_index(
                (np.full(shape[1:], k), *np.indices(shape[1:])), shape).ravel())
            values[:, at] = cov.reshape(len(design.names), -1)
    # The held sides' nodes that no gate holds, between the top and bottom faces.
    side = np.zeros(shape, dtype=bool)
    for flag, index in zip(grounded, ((slice(1, -1), slice(None), 0),
                                      (slice(1, -1), slice(None), -1),
                                      (slice(1, -1), 0, slice(None)),
                                      (slice(1, -1), -1, slice(None))), strict=True):
        if flag:
            side[index] = True
    side[k0 : k1 + 1] &= cov.max(axis=0) < 0.5
    on_side = side.ravel()[problem.fixed]
    k, j, i = np.unravel_index(problem.fixed[on_side], shape)
    points = np.stack([stack.z_nm[k], sub.grid.y_nm[j], sub.grid.x_nm[i]], axis=1)
    values[:, on_side] = coarse(points).T
    solved = problem.solve_dirichlet(values, rtol=rtol, max_iter=max_iter, threads=threads)
    diagnostics = {
        "residual": np.array([res.residual for res in solved]),
        "n_iter": np.array([res.n_iter for res in solved]),
        "solve_seconds": np.array([res.seconds for res in solved]),
    }
    return np.stack([res.phi[stack.k_2deg] for res in solved]), diagnostics
