"""3D electrostatics of the gated heterostructure: one unit-voltage potential per gate.

Equation and discretisation
---------------------------
``div(eps_r grad phi) = 0`` in the box (no free charge), finite volumes on the node grid
(x, y uniform with spacing h, z from :class:`qdlib.heterostructure.StackGrid`): a 7-point
stencil whose link conductances are

- vertical link ``k -> k+1``: ``eps_k h_x h_y / dz_k`` (``eps_k`` of the one layer holding the
  segment, exact because interfaces lie on nodes);
- lateral link in plane ``k``: ``(eps_{k-1} dz_{k-1} + eps_k dz_k) / 2`` times the dual-cell
  width across the link (the dual face straddles the interface, so the thickness-weighted mean
  of the two permittivities is the exact flux average).

Boundary conditions: Dirichlet ``phi = 0`` on the top and bottom faces; ``phi = V_g`` inside
gate ``g``; homogeneous Neumann on the four sides (half dual cells there, the symmetric form of
a mirror ghost node), or with ``grounded_sides`` Dirichlet there too (the carrier's image
charges, :mod:`qdlib.screening`).

Gate edges sit anywhere inside cells. A node is inside a gate when the gate covers half or
more of its dual cell (``c >= 1/2``, :mod:`qdlib.gates`). A lateral link from a free node ``i``
to a gate node ``j`` then meets the true edge at the fraction ``theta = 3/2 - c_i - c_j`` of
its length (exact for straight axis-aligned edges), and its conductance is divided by
``theta``: the symmetric second-order boundary treatment of Gibou, Fedkiw, Cheng & Kang,
J. Comput. Phys. 176, 205 (2002). On a face plane that holds gates (a pinned surface) the
Dirichlet value is the cell average ``sum_g V_g c_g``, the midpoint rule for the boundary
data. Both keep the error O(h^2) (tested against Davies, Larkin & Sukhorukov,
J. Appl. Phys. 77, 4504 (1995)).

The error's constant depends on where an edge falls in its cell: ``phi`` is continuous in the
edge position but its slope jumps when a node changes sides. At h = 5 nm that moves ``t`` by
up to 13 %, so the workflow solves on a grid ``poisson.lateral_refine`` times finer and keeps
the nodes of the design grid (:func:`at_nodes_of`; ``docs/design.md``, "Pitch by re-placed
gates").

Superposition
-------------
The problem is linear in the gate voltages: with ``phi_g`` the field for gate ``g`` at 1 V and
all else at 0, and ``phi_0`` the zero-voltage background (identically zero without fixed
charge), ``phi(Z) = phi_0 + sum_g Z_g phi_g`` exactly. The operator and its multigrid
preconditioner are built once and reused for every gate; with the default geometric
multigrid (``method="gmg"``, ``docs/poisson_solver.md``) all gates are solved together, as
the columns of one block of right-hand sides.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401 -- sp.linalg
import xarray as xr

from qdlib.gates import GateDesign, LateralGrid, subgrid_stride
from qdlib.heterostructure import StackGrid
from qdlib.io import Variable, build_dataset
from qdlib.multigrid import Multigrid, block_pcg, kernel_threads, residual_norms

Method = Literal["gmg", "amg", "sor"]


class PoissonConvergenceError(RuntimeError):
    """The iterative solver stopped before reaching the requested residual."""

    def __init__(self, method: str, residual: float, rtol: float, n_iter: int) -> None:
        super().__init__(
            f"Poisson solver '{method}' did not converge: relative residual {residual:.3e} "
            f"after {n_iter} iterations, requested {rtol:.1e}. Raise poisson.max_iter, or "
            "check the grid (a gate covering a whole plane, a disconnected region)"
        )
        self.method, self.residual, self.rtol, self.n_iter = method, residual, rtol, n_iter

    def __reduce__(self) -> tuple:
        # Rebuild from the fields, so the error survives the trip back from a worker process.
        return (type(self), (self.method, self.residual, self.rtol, self.n_iter))


@dataclass(frozen=True)
class PoissonResult:
    """A solved field.

    Attributes
    ----------
    phi
        ``(nz, ny, nx)`` electrostatic potential (V).
    residual
        Final relative residual ``||b - A x|| / ||b||`` of the free-node system.
    n_iter
        Iterations used (CG iterations for ``gmg`` and ``amg``, red-black sweeps for ``sor``).
    method
        ``"gmg"``, ``"amg"`` or ``"sor"``.
    seconds
        Wall time of the solve (excluding operator and preconditioner set-up); for a
        batched ``gmg`` solve, the batch's wall time divided by its right-hand sides.
    """

    phi: np.ndarray
    residual: float
    n_iter: int
    method: str
    seconds: float


class PoissonProblem:
    """The discretised Poisson operator of one design on one grid.

    Parameters
    ----------
    design
        Gates (coverage on the lateral grid).
    stack
        Vertical grid and permittivities; the gates fill nodes ``stack.gate_k``.
    theta_min
        Smallest allowed edge fraction ``theta``; a link whose edge lies closer to the free
        node is clamped, bounding the conditioning at a relative edge error of ``theta_min h``.
    grounded_sides
        Dirichlet nodes on the four sides too, in place of the Neumann sides (for fields that
        vanish far away, :mod:`qdlib.screening`); the unit potentials keep Neumann sides.
        Four flags ``(x low, x high, y low, y high)`` choose side by side (the Richardson
        patch, :func:`richardson_unit_potentials`).
    """

    def __init__(
        self,
        design: GateDesign,
        stack: StackGrid,
        *,
        theta_min: float = 1e-3,
        grounded_sides: bool | tuple[bool, bool, bool, bool] = False,
    ) -> None:
        self.design = design
        self.stack = stack
        ny, nx = design.grid.shape
        nz = stack.nz
        self.shape = (nz, ny, nx)
        k0, k1 = stack.gate_k
        n_gates = len(design.names)
        cov = design.coverage

        # Which gate (if any) owns each node of the gate layer.
        owner2d = np.where(cov.max(axis=0) >= 0.5, np.argmax(cov, axis=0), -1)
        owner = np.full(self.shape, -1, dtype=np.int64)
        owner[k0 : k1 + 1] = owner2d
        dirichlet = owner >= 0
        dirichlet[0] = dirichlet[-1] = True
        x_lo, x_hi, y_lo, y_hi = (
            (bool(grounded_sides),) * 4 if isinstance(grounded_sides, bool) else grounded_sides
        )
        for flag, side in ((x_lo, (slice(None), slice(None), 0)),
                           (x_hi, (slice(None), slice(None), -1)),
                           (y_lo, (slice(None), 0, slice(None))),
                           (y_hi, (slice(None), -1, slice(None)))):
            if flag:
                dirichlet[side] = True
        faces_with_gates = [k for k in (0, nz - 1) if k0 <= k <= k1]
        owner_interior = owner.copy()
        owner_interior[[0, nz - 1]] = -1

        L = self._assemble(cov, owner_interior, theta_min)

        flat_d = dirichlet.ravel()
        self.free = np.flatnonzero(~flat_d)
        self.fixed = np.flatnonzero(flat_d)
        Lr = L.tocsr()
        rows = Lr[self.free]  # one row slice of the 2.8 M-node operator, used twice
        self.A = rows[:, self.free].tocsr()
        self.A_fd = rows[:, self.fixed].tocsr()

        # Dirichlet values of each gate at unit voltage: 1 on its interior nodes, its
        # coverage on a face plane that holds gates.
        values = np.zeros((n_gates, *self.shape))
        for g in range(n_gates):
            values[g][owner_interior == g] = 1.0
            for k in faces_with_gates:
                values[g, k] = cov[g]
        self.unit_dirichlet = values.reshape(n_gates, -1)[:, self.fixed]
        self._amg: pyamg.multilevel.MultilevelSolver | None = None
        self._gmg: Multigrid | None = None

    # ------------------------------------------------------------------ assembly
    def _assemble(self, cov: np.ndarray, owner: np.ndarray, theta_min: float) -> sp.coo_matrix:
        nz, ny, nx = self.shape
        h = self.design.grid.spacing_nm
        dz = np.diff(self.stack.z_nm)
        eps = self.stack.eps_segment
        wx = np.ones(nx)
        wx[[0, -1]] = 0.5
        wy = np.ones(ny)
        wy[[0, -1]] = 0.5
        # Thickness-weighted permittivity of each plane's dual slab (nm).
        eps_dz = np.zeros(nz)
        eps_dz[:-1] += eps * dz / 2
        eps_dz[1:] += eps * dz / 2

        idx = np.arange(nz * ny * nx).reshape(self.shape)
        rows, cols, vals = [], [], []

        def add(a: np.ndarray, b: np.ndarray, g: np.ndarray) -> None:
            rows.append(a.ravel())
            cols.append(b.ravel())
            vals.append(g.ravel())

        # x links (k, j, i) -> (k, j, i + 1)
        gx = np.broadcast_to(eps_dz[:, None, None] * wy[None, :, None], (nz, ny, nx - 1)).copy()
        gx /= _edge_theta(cov, owner, axis=2, theta_min=theta_min)
        add(idx[:, :, :-1], idx[:, :, 1:], gx)
        # y links
        gy = np.broadcast_to(eps_dz[:, None, None] * wx[None, None, :], (nz, ny - 1, nx)).copy()
        gy /= _edge_theta(cov, owner, axis=1, theta_min=theta_min)
        add(idx[:, :-1, :], idx[:, 1:, :], gy)
        # z links
        gz = (eps / dz)[:, None, None] * (h * h) * (wy[:, None] * wx[None, :])[None, :, :]
        add(idx[:-1], idx[1:], np.broadcast_to(gz, (nz - 1, ny, nx)))

        a = np.concatenate(rows)
        b = np.concatenate(cols)
        g = np.concatenate(vals)
        n = nz * ny * nx
        diag = np.bincount(a, weights=g, minlength=n) + np.bincount(b, weights=g, minlength=n)
        return sp.coo_matrix(
            (
                np.concatenate([-g, -g, diag]),
                (np.concatenate([a, b, np.arange(n)]), np.concatenate([b, a, np.arange(n)])),
            ),
            shape=(n, n),
        )

    # ------------------------------------------------------------------ solving
    def rhs(self, voltages: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dirichlet values and the free-node right-hand side for gate ``voltages`` (V)."""
        voltages = np.asarray(voltages, dtype=float)
        if voltages.shape != (len(self.design.names),):
            raise ValueError(
                f"expected {len(self.design.names)} voltages for gates "
                f"{list(self.design.names)}, got shape {voltages.shape}"
            )
        u_fixed = voltages @ self.unit_dirichlet
        return u_fixed, -(self.A_fd @ u_fixed)

    def solve(
        self,
        voltages: np.ndarray,
        *,
        method: Method = "gmg",
        rtol: float = 1e-8,
        max_iter: int | None = None,
        omega: float | None = None,
    ) -> PoissonResult:
        """Field for gate ``voltages`` (V, in ``design.names`` order).

        ``method="gmg"`` (default): conjugate gradients preconditioned by the geometric
        multigrid V-cycle of :attr:`gmg` (lateral coarsening, z-line Gauss-Seidel; built on
        first use, then reused). ``method="amg"``: conjugate gradients preconditioned by
        classical AMG (likewise). ``method="sor"``: red-black successive over-relaxation,
        the paper's method, kept as the baseline; ``omega`` defaults to the optimum
        ``2 / (1 + sqrt(1 - rho_J^2))`` from the Jacobi spectral radius.

        Raises
        ------
        PoissonConvergenceError
            If the relative residual ``||b - A x|| / ||b||`` is still above ``rtol``.
        """
        u_fixed, b = self.rhs(voltages)
        if method == "gmg":
            V = np.asarray(voltages, dtype=float)[None, :]
            return self.solve_many(V, rtol=rtol, max_iter=max_iter)[0]
        start = time.perf_counter()
        norm_b = float(np.linalg.norm(b))
        if norm_b == 0.0:
            x, n_iter = np.zeros_like(b), 0
        elif method == "amg":
            x, n_iter = self._solve_amg(b, rtol, max_iter or 200)
        elif method == "sor":
            x, n_iter = self._solve_sor(b, rtol, max_iter or 200_000, omega)
        else:
            raise ValueError(f"method must be 'gmg', 'amg' or 'sor', got {method!r}")
        seconds = time.perf_counter() - start
        residual = float(np.linalg.norm(b - self.A @ x) / norm_b) if norm_b else 0.0
        if residual > rtol:
            raise PoissonConvergenceError(method, residual, rtol, n_iter)
        return self._result(x, u_fixed, residual, n_iter, method, seconds)

    def _result(
        self,
        x: np.ndarray,
        u_fixed: np.ndarray,
        residual: float,
        n_iter: int,
        method: str,
        seconds: float,
    ) -> PoissonResult:
        phi = np.empty(int(np.prod(self.shape)))
        phi[self.free] = x
        phi[self.fixed] = u_fixed
        return PoissonResult(
            phi=phi.reshape(self.shape),
            residual=residual,
            n_iter=int(n_iter),
            method=method,
            seconds=seconds,
        )

    def solve_many(
        self,
        voltages: np.ndarray,
        *,
        method: Method = "gmg",
        rtol: float = 1e-8,
        max_iter: int | None = None,
        omega: float | None = None,
        batch: int = 8,
        threads: int = 1,
    ) -> list[PoissonResult]:
        """Fields for many voltage vectors at once: ``voltages`` is ``(n_rhs, n_gates)``.

        With ``method="gmg"`` the right-hand sides are solved together, ``batch`` at a
        time, by a block of independent preconditioned CG iterations (each column with its
        own step lengths and its own stopping test) that share every sparse product and
        line solve: the memory-bound kernels then cost much less per right-hand side. Each
        result's ``seconds`` is its share of the batch's wall time. Other methods solve the
        rows one by one. The contract is that of :meth:`solve`, for every field.

        Raises
        ------
        PoissonConvergenceError
            If any field's relative residual is still above ``rtol`` (the worst is reported).
        """
        V = np.asarray(voltages, dtype=float)
        n_gates = len(self.design.names)
        if V.ndim != 2 or V.shape[1] != n_gates:
            raise ValueError(
                f"expected voltages of shape (n_rhs, {n_gates}) for gates "
                f"{list(self.design.names)}, got shape {V.shape}"
            )
        if method != "gmg":
            return [
                self.solve(v, method=method, rtol=rtol, max_iter=max_iter, omega=omega) for v in V
            ]
        results: list[PoissonResult] = []
        with kernel_threads(threads):
            for s in range(0, V.shape[0], max(int(batch), 1)):
                results += self._solve_gmg(V[s : s + batch], rtol, max_iter or 200)
        return results

    def solve_dirichlet(
        self, values: np.ndarray, *, rtol: float = 1e-8, max_iter: int = 200, threads: int = 1
    ) -> list[PoissonResult]:
        """Fields for arbitrary Dirichlet data: ``values`` is ``(n_rhs, n_fixed)``, the value
        at every node of :attr:`fixed` (gate nodes, the top and bottom faces and any grounded
        sides), in any
        unit; the field comes back in the same unit. The carrier's image charges
        (:mod:`qdlib.screening`) need it: their Dirichlet data vary from node to node.

        Raises
        ------
        PoissonConvergenceError
            As :meth:`solve` (``gmg``).
        """
        U = np.asarray(values, dtype=float)
        if U.ndim != 2 or U.shape[1] != self.fixed.size:
            raise ValueError(
                f"expected Dirichlet values of shape (n_rhs, {self.fixed.size}), got {U.shape}"
            )
        results: list[PoissonResult] = []
        with kernel_threads(threads):
            for s in range(0, U.shape[0], 8):
                results += self._solve_gmg_fixed(U[s : s + 8], rtol, max_iter)
        return results

    def _solve_gmg(self, V: np.ndarray, rtol: float, max_iter: int) -> list[PoissonResult]:
        return self._solve_gmg_fixed(V @ self.unit_dirichlet, rtol, max_iter)

    def _solve_gmg_fixed(
        self, U_fixed: np.ndarray, rtol: float, max_iter: int
    ) -> list[PoissonResult]:
        mg = self.gmg
        Bf = np.asarray(-(self.A_fd @ U_fixed.T)).reshape(self.free.size, -1)  # (n_free, m)
        m = Bf.shape[1]
        start = time.perf_counter()
        norm_b = np.linalg.norm(Bf, axis=0)
        B = np.zeros((mg.A.shape[0], m))
        B[mg.fine_pos] = Bf
        X = np.zeros_like(B)
        n_iter = np.zeros(m, dtype=np.int64)
        residual = np.zeros(m)
        todo = np.flatnonzero(norm_b > 0)
        # CG stops on its recursive residual at 0.9 rtol; the true residual is checked,
        # and any column still above rtol continues from its iterate (rarely needed).
        while todo.size:
            budget = max_iter - int(n_iter[todo].max())
            if budget <= 0:
                break
            whole = todo.size == m
            Xs = X if whole else np.ascontiguousarray(X[:, todo])
            Bs = B if whole else np.ascontiguousarray(B[:, todo])
            n_iter[todo] += block_pcg(
                mg.A, Bs, mg.precondition, 0.9 * rtol * norm_b[todo], budget, Xs
            )
            if not whole:
                X[:, todo] = Xs
            Xf = X[mg.fine_pos]
            Xt = Xf if whole else np.ascontiguousarray(Xf[:, todo])
            Bt = Bf if whole else np.ascontiguousarray(Bf[:, todo])
            residual[todo] = residual_norms(self.A, Xt, Bt) / norm_b[todo]
            todo = todo[residual[todo] > rtol]
        seconds = (time.perf_counter() - start) / m
        worst = int(np.argmax(residual))
        if residual[worst] > rtol:
            raise PoissonConvergenceError("gmg", residual[worst], rtol, int(n_iter[worst]))
        if not np.any(norm_b > 0):
            Xf = np.zeros_like(Bf)
        return [
            self._result(Xf[:, j], U_fixed[j], residual[j], n_iter[j], "gmg", seconds)
            for j in range(m)
        ]

    @property
    def gmg(self) -> Multigrid:
        """Geometric multigrid hierarchy of the free-node operator (built once), see
        ``docs/poisson_solver.md``."""
        if self._gmg is None:
            self._gmg = Multigrid(self)
        return self._gmg

    @property
    def amg(self) -> pyamg.multilevel.MultilevelSolver:
        """Classical (Ruge-Stuben) AMG hierarchy of the free-node operator (built once).

        Measured on the paper grid (2.8 M unknowns): Ruge-Stuben with one forward
        Gauss-Seidel sweep before and one backward sweep after (a symmetric V-cycle, as CG
        needs) reaches 1e-8 in 12 iterations at 0.4 s a cycle; smoothed aggregation with the
        default symmetric sweeps needs 18 iterations at 1.6 s.
        """
        if self._amg is None:
            self._amg = pyamg.ruge_stuben_solver(
                self.A,
                max_coarse=500,
                presmoother=("gauss_seidel", {"sweep": "forward"}),
                postsmoother=("gauss_seidel", {"sweep": "backward"}),
            )
        return self._amg

    def _solve_amg(self, b: np.ndarray, rtol: float, max_iter: int) -> tuple[np.ndarray, int]:
        residuals: list[float] = []
        # Ask CG for a little more than rtol: its own stopping test uses its recursive
        # residual, and the true residual is checked afterwards.
        x = self.amg.solve(b, tol=rtol * 0.5, maxiter=max_iter, accel="cg", residuals=residuals)
        return x, max(len(residuals) - 1, 0)

    def jacobi_spectral_radius(self) -> float:
        """``rho_J = 1 - lambda_min(D^-1 A)``, by LOBPCG preconditioned with :attr:`gmg`."""
        d = self.A.diagonal()
        rng = np.random.default_rng(0)
        X = rng.standard_normal((self.A.shape[0], 1))
        lam, _ = sp.linalg.lobpcg(
            self.A,
            X,
            B=sp.diags(d),
            M=self.gmg.free_preconditioner(),
            largest=False,
            tol=1e-8,
            maxiter=200,
        )
        return float(1.0 - lam[0])

    def _solve_sor(
        self, b: np.ndarray, rtol: float, max_iter: int, omega: float | None
    ) -> tuple[np.ndarray, int]:
        if omega is None:
            rho = self.jacobi_spectral_radius()
            omega = 2.0 / (1.0 + np.sqrt(max(1.0 - rho * rho, 0.0)))
        k, j, i = np.unravel_index(self.free, self.shape)
        red = (i + j + k) % 2 == 0
        R, B = np.flatnonzero(red), np.flatnonzero(~red)
        A = self.A
        A_rb = A[R][:, B].tocsr()
        A_br = A[B][:, R].tocsr()
        d_r, d_b = A.diagonal()[R], A.diagonal()[B]
        b_r, b_b = b[R], b[B]
        x_r, x_b = np.zeros(R.size), np.zeros(B.size)
        norm_b = np.linalg.norm(b)
        check_every = 10
        for sweep in range(1, max_iter + 1):
            x_r += omega * ((b_r - A_rb @ x_b) / d_r - x_r)
            x_b += omega * ((b_b - A_br @ x_r) / d_b - x_b)
            if sweep % check_every == 0 or sweep == max_iter:
                # Red residual is zero-ish only for omega = 1, so check the full residual.
                res = np.hypot(
                    np.linalg.norm(b_r - d_r * x_r - A_rb @ x_b),
                    np.linalg.norm(b_b - d_b * x_b - A_br @ x_r),
                )
                if res <= rtol * norm_b:
                    break
        x = np.empty_like(b)
        x[R], x[B] = x_r, x_b
        return x, sweep


def _edge_theta(cov: np.ndarray, owner: np.ndarray, *, axis: int, theta_min: float) -> np.ndarray:
    """Fraction of each lateral link (along ``axis``: 2 = x, 1 = y) before a gate edge.

    1 for links that do not join a free node to a gate node; else ``3/2 - c_i - c_j`` with
    the coverages of the gate concerned, clipped to ``[theta_min, 1]``.
    """
    lo = [slice(None)] * 3
    hi = [slice(None)] * 3
    lo[axis], hi[axis] = slice(None, -1), slice(1, None)
    o_lo, o_hi = owner[tuple(lo)], owner[tuple(hi)]
    theta = np.ones(o_lo.shape)
    cut = (o_lo >= 0) != (o_hi >= 0)
    if not cut.any():
        return theta
    gate = np.where(o_lo >= 0, o_lo, o_hi)[cut]
    _, jj, ii = np.nonzero(cut)
    # Coverage is 2D (y, x); the link's two ends differ by one step along the axis.
    dj, di = (0, 1) if axis == 2 else (1, 0)
    c_a = cov[gate, jj, ii]
    c_b = cov[gate, jj + dj, ii + di]
    theta[cut] = np.clip(1.5 - c_a - c_b, theta_min, 1.0)
    return theta


# The variables of unit_potentials' dataset. The long names of phi_xz, n_iter and
# solve_seconds are completed per call (cut position, solver), see _unit_potential_table.
_UNIT_POTENTIAL_VARIABLES = {
    "phi": Variable(
        ("gate", "y", "x"),
        "V/V",
        "electrostatic potential at the 2DEG per volt on the gate (others at 0 V)",
    ),
    "phi0": Variable(
        ("y", "x"), "V", "zero-voltage background potential at the 2DEG (no fixed charge)"
    ),
    "phi_xz": Variable(("gate", "z", "x"), "V/V", "potential per volt on the vertical cut"),
    "residual": Variable(("gate",), "1", "final relative residual of the solve"),
    "n_iter": Variable(("gate",), "1", "iterations"),
    "solve_seconds": Variable(("gate",), "s", "wall time of the solve"),
    "gate": Variable(("gate",), "1", "gate name"),
    "y": Variable(("y",), "nm", "lateral position y"),
    "x": Variable(("x",), "nm", "lateral position x"),
    "z": Variable(("z",), "nm", "depth below the top of the stack"),
}

# One gate's solution: gate index, 2DEG plane, vertical cut, residual, iterations, seconds.
_GateSolution = tuple[int, np.ndarray, np.ndarray, float, int, float]

_SHARED_PROBLEM: PoissonProblem | None = None


def _solve_gate(args: tuple[int, str, float, int | None, int, int]) -> _GateSolution:
    """Worker: solve gate ``g`` at 1 V on the problem inherited from the parent process."""
    g, method, rtol, max_iter, k_2deg, j_cut = args
    problem = _SHARED_PROBLEM
    assert problem is not None
    res = problem.solve(
        np.eye(len(problem.design.names))[g], method=method, rtol=rtol, max_iter=max_iter
    )
    return g, res.phi[k_2deg], res.phi[:, j_cut, :], res.residual, res.n_iter, res.seconds


def unit_potentials(
    problem: PoissonProblem,
    *,
    rtol: float = 1e-8,
    max_iter: int | None = None,
    cut_y_nm: float | None = None,
    workers: int = 1,
    progress: bool = False,
    method: Method = "gmg",
) -> xr.Dataset:
    """Solve every gate at 1 V (others 0 V) and return the fields at the 2DEG.

    ``method="gmg"`` (default) solves all gates together with
    :meth:`PoissonProblem.solve_many`, its kernels on ``workers`` threads (the fields do
    not depend on the thread count, bit for bit). ``"amg"`` and ``"sor"`` solve gate by
    gate; with ``workers > 1`` in forked processes that share the operator and its
    hierarchy (built once, before forking) copy-on-write.

    Returns
    -------
    xarray.Dataset
        ``phi`` (gate, y, x) in V per V at the 2DEG plane; ``phi0`` (y, x) the zero-voltage
        background (zero: no fixed charge is modelled); ``phi_xz`` (gate, z, x) the vertical
        cut at ``y = cut_y_nm`` (default: the dots' mean y); solver diagnostics per gate.
        ``V(Z) = q (phi0 + sum_g Z_g phi_g)`` for any voltages ``Z``.
    """
    j_cut = _cut_index(problem, cut_y_nm)
    if method == "gmg":
        fields = _solve_batched(problem, rtol, max_iter, workers, progress)
        solutions = _gate_solutions(problem, fields, j_cut)
    else:
        solutions = _solve_units_by_gate(problem, method, rtol, max_iter, j_cut, workers, progress)
    return _unit_potential_dataset(problem, solutions, j_cut, method)


def unit_potentials_at(
    design: GateDesign,
    stack: StackGrid,
    nodes: LateralGrid,
    *,
    rtol: float = 1e-8,
    max_iter: int | None = None,
    workers: int = 1,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> xr.Dataset:
    """:func:`unit_potentials` of ``design`` (rasterised on its Poisson grid) over ``stack``,
    kept at the nodes of ``nodes`` (:func:`at_nodes_of`); ``log`` gets the operator's size and
    each gate's iterations and residual."""
    return _unit_potentials_logged(
        design, stack, nodes, rtol=rtol, max_iter=max_iter, workers=workers,
        progress=progress, log=log,
    )[0]


def _unit_potentials_logged(
    design: GateDesign,
    stack: StackGrid,
    nodes: LateralGrid,
    *,
    rtol: float,
    max_iter: int | None,
    workers: int,
    progress: bool,
    log: Callable[[str], None] | None,
) -> tuple[xr.Dataset, list[PoissonResult]]:
    """:func:`unit_potentials_at`, also returning each gate's whole field."""
    start = time.perf_counter()
    problem = PoissonProblem(design, stack)
    if log is not None:
        log(f"operator: {problem.A.shape[0]} free nodes, {problem.A.nnz} non-zeros "
            f"(h = {design.grid.spacing_nm:g} nm, {stack.nz} planes; "
            f"{time.perf_counter() - start:.1f} s)")
    j_cut = _cut_index(problem, None)
    fields = _solve_batched(problem, rtol, max_iter, workers, progress)
    ds = _unit_potential_dataset(problem, _gate_solutions(problem, fields, j_cut), j_cut, "gmg")
    if log is not None:
        for gate, n, r in zip(ds.gate.values, ds.n_iter.values, ds.residual.values, strict=True):
            log(f"gate {gate}: {n} CG iterations, relative residual {r:.2e}")
        log(f"all unit potentials in {time.perf_counter() - start:.1f} s")
    return at_nodes_of(ds, nodes), fields


def at_nodes_of(units: xr.Dataset, grid: LateralGrid) -> xr.Dataset:
    """Unit potentials solved on a finer Poisson grid, sampled at the nodes of ``grid``.

    ``grid`` is the design's lateral grid and the Poisson grid holds each of its nodes
    (``poisson.lateral_refine``, :func:`qdlib.design.lateral_grid`): sampling, not
    averaging, keeps ``phi`` the solution at those points, O(h_Poisson^2) accurate. The
    Schrodinger stage needs no finer lateral sampling: ``phi`` varies on the 30 nm depth of
    the 2DEG, and t converges in the Schrodinger spacing at 5 nm (``docs/design.md``). The
    attribute ``poisson_spacing_nm`` records the solve's spacing.
    """
    fine = LateralGrid(x_nm=units["x"].values.astype(float), y_nm=units["y"].values.astype(float))
    r = subgrid_stride(fine, grid)
    out = units.isel(x=slice(None, None, r), y=slice(None, None, r))
    out = out.assign_coords(x=grid.x_nm, y=grid.y_nm)
    for name in ("x", "y"):
        out[name].attrs = units[name].attrs
    out.attrs = {**units.attrs, "poisson_spacing_nm": fine.spacing_nm}
    return out


def extrapolated(units: xr.Dataset, lateral: xr.Dataset, vertical: xr.Dataset) -> xr.Dataset:
    """Unit potentials extrapolated to Poisson spacings ``h, dz -> 0`` (Richardson).

    ``units`` is solved at lateral spacing ``h`` and vertical ``dz``, ``lateral`` at ``h/2``
    and ``dz``, ``vertical`` at ``h`` and ``dz/2`` (every cell split in two:
    :meth:`qdlib.heterostructure.StackGrid.refined`), all kept at the same nodes
    (:func:`at_nodes_of`). For errors ``C_h h^2 + C_z dz^2``, which add (they come from
    different links of the operator),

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
    ``h/2``; the result is kept at ``nodes`` (:func:`at_nodes_of`). With ``margin_nm = None``
    the whole box is solved again at ``h/2`` and at ``dz/2`` (:func:`extrapolated`). With a
    margin only the :class:`Patch` reaching ``margin_nm`` beyond the dot centres is: its sides
    are Dirichlet nodes holding the ``(h, dz)`` solution (linear in the refined coordinate
    between its nodes), except where they are the box's own sides, which stay Neumann (a
    patch as large as the box is the whole-box extrapolation); inside it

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
    units, fields = _unit_potentials_logged(design, stack, nodes, **solver)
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


def _cut_index(problem: PoissonProblem, cut_y_nm: float | None) -> int:
    """Row of the lateral grid nearest ``cut_y_nm`` (default: the dots' mean y, else 0)."""
    if cut_y_nm is None:
        centres = problem.design.dot_centres_nm
        cut_y_nm = float(np.mean(centres[:, 1])) if len(centres) else 0.0
    return int(np.argmin(np.abs(problem.design.grid.y_nm - cut_y_nm)))


def _solve_batched(
    problem: PoissonProblem, rtol: float, max_iter: int | None, threads: int, progress: bool
) -> list[PoissonResult]:
    """All gates at 1 V as one block of right-hand sides (``gmg``)."""
    from tqdm.auto import tqdm

    n_gates = len(problem.design.names)
    with tqdm(total=n_gates, desc="Poisson: unit potentials", disable=not progress) as bar:
        solved = problem.solve_many(np.eye(n_gates), rtol=rtol, max_iter=max_iter, threads=threads)
        bar.update(n_gates)
    return solved


def _gate_solutions(
    problem: PoissonProblem, solved: list[PoissonResult], j_cut: int
) -> list[_GateSolution]:
    k = problem.stack.k_2deg
    return [
        (g, res.phi[k], res.phi[:, j_cut, :], res.residual, res.n_iter, res.seconds)
        for g, res in enumerate(solved)
    ]


def _solve_units_by_gate(
    problem: PoissonProblem,
    method: Method,
    rtol: float,
    max_iter: int | None,
    j_cut: int,
    workers: int,
    progress: bool,
) -> list[_GateSolution]:
    """Gate by gate (``amg``, ``sor``); with ``workers > 1`` in forked processes."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from tqdm.auto import tqdm

    global _SHARED_PROBLEM
    n_gates = len(problem.design.names)
    jobs = [(g, method, rtol, max_iter, problem.stack.k_2deg, j_cut) for g in range(n_gates)]
    if method == "amg":
        problem.amg  # noqa: B018 -- build the hierarchy once, before any fork
    _SHARED_PROBLEM = problem
    try:
        if workers > 1 and n_gates > 1:
            with ProcessPoolExecutor(
                max_workers=min(workers, n_gates), mp_context=mp.get_context("fork")
            ) as pool:
                return list(
                    tqdm(
                        pool.map(_solve_gate, jobs),
                        total=n_gates,
                        desc="Poisson: unit potentials",
                        disable=not progress,
                    )
                )
        return [
            _solve_gate(job)
            for job in tqdm(jobs, desc="Poisson: unit potentials", disable=not progress)
        ]
    finally:
        _SHARED_PROBLEM = None


def _unit_potential_dataset(
    problem: PoissonProblem, solutions: list[_GateSolution], j_cut: int, method: Method
) -> xr.Dataset:
    """The dataset of :func:`unit_potentials` from the per-gate solutions."""
    design, stack = problem.design, problem.stack
    grid = design.grid
    n_gates = len(design.names)
    plane = np.empty((n_gates, *grid.shape))
    cut = np.empty((n_gates, stack.nz, grid.x_nm.size))
    residual = np.empty(n_gates)
    n_iter = np.empty(n_gates, dtype=np.int64)
    seconds = np.empty(n_gates)
    for g, p, c, r, n, s in solutions:
        plane[g], cut[g], residual[g], n_iter[g], seconds[g] = p, c, r, n, s
    data = {
        "phi": plane,
        "phi0": np.zeros(grid.shape),
        "phi_xz": cut,
        "residual": residual,
        "n_iter": n_iter,
        "solve_seconds": seconds,
        "gate": list(design.names),
        "y": grid.y_nm,
        "x": grid.x_nm,
        "z": stack.z_nm,
    }
    cut_y_nm = float(grid.y_nm[j_cut])
    attrs = {"two_deg_depth_nm": float(stack.z_nm[stack.k_2deg]), "cut_y_nm": cut_y_nm}
    return build_dataset(_unit_potential_table(cut_y_nm, method), data, attrs=attrs)


def _unit_potential_table(cut_y_nm: float, method: Method) -> dict[str, Variable]:
    """:data:`_UNIT_POTENTIAL_VARIABLES` with the long names naming the cut and the solver."""
    table = _UNIT_POTENTIAL_VARIABLES
    sweeps = "red-black sweeps" if method == "sor" else "CG iterations"
    share = " (its share of the batched solve)" if method == "gmg" else ""
    return {
        **table,
        "phi_xz": replace(
            table["phi_xz"], long_name=f"{table['phi_xz'].long_name} y = {cut_y_nm:.1f} nm"
        ),
        "n_iter": replace(
            table["n_iter"], long_name=f"{table['n_iter'].long_name} ({method}: {sweeps})"
        ),
        "solve_seconds": replace(
            table["solve_seconds"], long_name=table["solve_seconds"].long_name + share
        ),
    }
