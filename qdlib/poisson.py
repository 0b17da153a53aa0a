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
a mirror ghost node).

Gate edges sit anywhere inside cells. A node is inside a gate when the gate covers half or
more of its dual cell (``c >= 1/2``, :mod:`qdlib.gates`). A lateral link from a free node ``i``
to a gate node ``j`` then meets the true edge at the fraction ``theta = 3/2 - c_i - c_j`` of
its length (exact for straight axis-aligned edges), and its conductance is divided by
``theta``: the symmetric second-order boundary treatment of Gibou, Fedkiw, Cheng & Kang,
J. Comput. Phys. 176, 205 (2002). On a face plane that holds gates (a pinned surface) the
Dirichlet value is the cell average ``sum_g V_g c_g``, the midpoint rule for the boundary
data. Both keep the error O(h^2) (tested against Davies, Larkin & Sukhorukov,
J. Appl. Phys. 77, 4504 (1995)).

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

import itertools
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401 -- sp.linalg
import xarray as xr

from qdlib.gates import GateDesign
from qdlib.heterostructure import StackGrid
from qdlib.io import Variable, build_dataset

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
    """

    def __init__(self, design: GateDesign, stack: StackGrid, *, theta_min: float = 1e-3) -> None:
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
        self._gmg: _Multigrid | None = None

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
        with _threads(threads):
            for s in range(0, V.shape[0], max(int(batch), 1)):
                results += self._solve_gmg(V[s : s + batch], rtol, max_iter or 200)
        return results

    def _solve_gmg(self, V: np.ndarray, rtol: float, max_iter: int) -> list[PoissonResult]:
        mg = self.gmg
        U_fixed = V @ self.unit_dirichlet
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
            n_iter[todo] += _block_pcg(
                mg.A, Bs, mg.precondition, 0.9 * rtol * norm_b[todo], budget, Xs
            )
            if not whole:
                X[:, todo] = Xs
            Xf = X[mg.fine_pos]
            true = np.zeros((Bf.shape[0], todo.size))
            _spmm_add(self.A, Xf if whole else np.ascontiguousarray(Xf[:, todo]), true)
            _rows(_rsub, Bf if whole else np.ascontiguousarray(Bf[:, todo]), true)  # b - A x
            residual[todo] = np.sqrt(_column_dot(true, true)) / norm_b[todo]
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
    def gmg(self) -> _Multigrid:
        """Geometric multigrid hierarchy of the free-node operator (built once), see
        ``docs/poisson_solver.md``."""
        if self._gmg is None:
            self._gmg = _Multigrid(self)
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


# ---------------------------------------------------------------------------- geometric multigrid


def _coarse_nodes(n_fine: int) -> np.ndarray:
    """Fine nodes kept on the coarse grid along one lateral axis: ``0, 2, 4, ...`` and
    always the last one (an even count ends in a coarse interval of one fine cell), so both
    Neumann side nodes are coarse nodes. All nodes if the axis has fewer than 3."""
    if n_fine < 3:
        return np.arange(n_fine)
    at = np.arange(0, n_fine, 2)
    return at if at[-1] == n_fine - 1 else np.append(at, n_fine - 1)


def _interp_1d(n_fine: int) -> sp.csr_matrix:
    """Linear interpolation along one lateral axis from the nodes :func:`_coarse_nodes`
    keeps (exact for linear functions; the identity if the axis is not coarsened)."""
    at = _coarse_nodes(n_fine)
    if at.size == n_fine:
        return sp.identity(n_fine, format="csr")
    f = np.arange(n_fine)
    a = np.clip(np.searchsorted(at, f, side="right") - 1, 0, at.size - 2)
    w = (f - at[a]) / (at[a + 1] - at[a])
    rows, cols, vals = np.tile(f, 2), np.concatenate([a, a + 1]), np.concatenate([1 - w, w])
    keep = vals != 0
    return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n_fine, at.size))


class _Level:
    """One level of the geometric hierarchy: ``nz`` planes of ``ny x nx`` vertical lines.

    Unknowns are ordered by colour of their line, then plane, then line: each colour's
    block is a C-ordered ``(nz, n_lines, n_rhs)`` array, so the tridiagonal z-solves of a
    colour run as one vectorised Thomas sweep over all its lines and right-hand sides.
    ``dead`` unknowns (gate nodes, coarse nodes that interpolate to no free node) are kept
    as decoupled identity rows; they only ever hold zeros.
    """

    def __init__(self, A_nat: sp.spmatrix, nz: int, shape2d: tuple[int, int]) -> None:
        ny, nx = shape2d
        self.nz, self.shape2d = nz, shape2d
        n_lines = ny * nx
        self.n = n = nz * n_lines
        A = sp.csr_matrix(A_nat)
        A.sum_duplicates()  # canonical CSR: its COO form has no duplicates either
        A = A.tocoo()
        r, c, v = A.row, A.col, A.data
        line_r, line_c = r % n_lines, c % n_lines
        cross = line_r != line_c
        # Line colouring: red-black when no cross-line coupling joins two lines of one
        # colour (the 5-point lateral stencil of the fine level), else 2 x 2 (the 9-point
        # lateral stencils of the Galerkin levels).
        jj, ii = np.divmod(np.arange(n_lines), nx)
        dj, di = line_c[cross] // nx - line_r[cross] // nx, line_c[cross] % nx - line_r[cross] % nx
        if np.any(np.abs(dj) > 1) or np.any(np.abs(di) > 1):  # pragma: no cover
            raise RuntimeError("cross-line couplings reach beyond the 3 x 3 neighbourhood")
        five_point = not np.any((dj != 0) & (di != 0))
        colour = (ii + jj) % 2 if five_point else ii % 2 + 2 * (jj % 2)
        lines = [q for q in (np.flatnonzero(colour == k) for k in range(4)) if q.size]
        self.order = np.concatenate(
            [(np.arange(nz)[:, None] * n_lines + q[None, :]).ravel() for q in lines]
        )
        self.pos = np.empty(n, dtype=np.int64)
        self.pos[self.order] = np.arange(n)
        self.blocks: list[tuple[int, int, int]] = []
        start = 0
        for q in lines:
            self.blocks.append((start, start + nz * q.size, q.size))
            start += nz * q.size
        # Permuted copies by row and column gathers (unsorted column indices within a row
        # are fine for the products); O keeps the cross-line couplings only.
        self.A = A_c = sp.csr_matrix(A_nat)[self.order][:, self.order]
        line_of = self.order % n_lines
        O = A_c.copy()
        O.data[np.repeat(line_of, np.diff(A_c.indptr)) == line_of[A_c.indices]] = 0.0
        O.eliminate_zeros()
        self.On = [-O[a:b] for a, b, _ in self.blocks]  # negated: y += On x is y -= O x
        # Tridiagonal z-part: diagonal and upward coupling (k -> k + 1) of every unknown.
        diag = np.zeros(n)
        up = np.zeros(n)
        on = r == c
        diag[r[on]] = v[on]
        on = c == r + n_lines
        up[r[on]] = v[on]
        diag, up = diag.reshape(nz, n_lines), up.reshape(nz, n_lines)
        self.factors = [_thomas_factors(diag[:, q], up[:, q]) for q in lines]
        self.P: sp.csr_matrix | None = None  # prolongation from the next coarser level
        self.R: sp.csr_matrix | None = None  # its transpose, the restriction
        self.work: dict = {}

    def views(self, x: np.ndarray) -> list[np.ndarray]:
        """The colour blocks of ``x`` (``(n, m)``) as ``(nz, n_lines, m)`` views."""
        m = x.shape[1]
        return [x[a:b].reshape(self.nz, k, m) for a, b, k in self.blocks]


def _thomas_factors(d: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T = L D L^T`` factors of the tridiagonal line matrices (one per column of ``d``).

    ``d[k]`` is the diagonal, ``u[k]`` the coupling of plane ``k`` to ``k + 1``. Returns
    ``mult`` (``L``'s sub-diagonal: ``mult[k]`` joins plane ``k`` to ``k - 1``) and ``inv``
    (``D^-1``), each ``(nz, n_lines)``.
    """
    nz = d.shape[0]
    mult = np.zeros_like(d)
    piv = d.copy()
    for k in range(1, nz):
        mult[k] = u[k - 1] / piv[k - 1]
        piv[k] = d[k] - mult[k] * u[k - 1]
    return mult, 1.0 / piv


def _thomas_solve(y: np.ndarray, factors: tuple, tmp: np.ndarray) -> None:
    """Solve the tridiagonal line systems in place: ``y`` is ``(nz, n_lines, m)``.

    ``factors`` are those of :func:`_thomas_factors` broadcast to ``y``'s shape (numpy's
    inner loops then run over whole planes rather than over the ``m`` right-hand sides).
    """
    mult, inv = factors
    nz = y.shape[0]
    for k in range(1, nz):  # L y = s
        np.multiply(mult[k], y[k - 1], out=tmp)
        np.subtract(y[k], tmp, out=y[k])
    y[nz - 1] *= inv[nz - 1]
    for k in range(nz - 2, -1, -1):  # L^T x = D^-1 y
        np.multiply(mult[k + 1], y[k + 1], out=tmp)
        y[k] *= inv[k]
        np.subtract(y[k], tmp, out=y[k])


try:  # y += A @ x for C-ordered (n, m) blocks, into y: no temporary, no zero-filled output
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover -- private scipy API; fall back to the public product
    _csr_matvecs = None

# Threads for the memory-bound kernels of the multigrid solve (scipy's sparse products and
# numpy's element-wise loops release the GIL). Work is split so that every result is
# bit-identical whatever the thread count: products and element-wise updates by rows,
# line solves by lines, and reductions summed chunk by chunk in a fixed order.
_POOL: ThreadPoolExecutor | None = None
_PAR_MIN = 1 << 17  # elements below which a kernel runs on the calling thread


@contextmanager
def _threads(n: int):
    """Run the kernels inside on ``n`` threads."""
    global _POOL
    if n <= 1 or _POOL is not None:
        yield
        return
    _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="qdlib-gmg")
    try:
        yield
    finally:
        _POOL.shutdown()
        _POOL = None


def _run(tasks: list) -> list:
    """Call the zero-argument ``tasks``, on the pool if there is one."""
    if _POOL is None or len(tasks) <= 1:
        return [t() for t in tasks]
    futures = [_POOL.submit(t) for t in tasks[1:]]
    first = tasks[0]()
    return [first, *(f.result() for f in futures)]


def _parts(n: int, size: int) -> list[tuple[int, int]]:
    """Split ``range(n)`` into one piece per thread (if the work is large enough)."""
    k = 1 if _POOL is None or size < _PAR_MIN else _POOL._max_workers
    cuts = np.linspace(0, n, k + 1).astype(int)
    return [(a, b) for a, b in itertools.pairwise(cuts) if b > a]


def _spmm_add(A: sp.csr_matrix, x: np.ndarray, y: np.ndarray) -> None:
    """``y += A @ x`` in place (``x``, ``y`` C-contiguous ``(n, m)`` float arrays)."""
    m = x.shape[1]
    if _csr_matvecs is None:  # pragma: no cover
        y += A @ x
        return
    xr = x.ravel()
    k = 1 if _POOL is None or A.nnz * m < _PAR_MIN else _POOL._max_workers
    if k == 1:
        _csr_matvecs(A.shape[0], A.shape[1], m, A.indptr, A.indices, A.data, xr, y.ravel())
        return
    split = getattr(A, "_qd_split", None)
    if split is None or len(split) != k:  # rows cut at equal shares of the non-zeros
        cuts = np.searchsorted(A.indptr, np.linspace(0, A.nnz, k + 1)).clip(0, A.shape[0])
        cuts[0], cuts[-1] = 0, A.shape[0]
        split = []
        for a, b in itertools.pairwise(cuts):
            lo, hi = A.indptr[a], A.indptr[b]
            split.append((a, b, A.indptr[a : b + 1] - lo, lo, hi))
        A._qd_split = split

    def part(a: int, b: int, ptr: np.ndarray, lo: int, hi: int) -> None:
        _csr_matvecs(b - a, A.shape[1], m, ptr, A.indices[lo:hi], A.data[lo:hi], xr, y[a:b].ravel())

    _run([lambda s=s: part(*s) for s in split if s[1] > s[0]])


def _rows(fn: Callable, *arrays: np.ndarray) -> None:
    """Apply the element-wise ``fn`` to matching row ranges of ``arrays``, in parallel."""
    n = arrays[0].shape[0]
    _run([lambda a=a, b=b: fn(*(x[a:b] for x in arrays)) for a, b in _parts(n, arrays[0].size)])


def _zero(u: np.ndarray) -> None:
    u.fill(0.0)


def _isub(u: np.ndarray, v: np.ndarray) -> None:
    np.subtract(u, v, out=u)


def _rsub(u: np.ndarray, v: np.ndarray) -> None:
    np.subtract(u, v, out=v)


def _line_solve(y: np.ndarray, factors: tuple, tmp: np.ndarray) -> None:
    """:func:`_thomas_solve` on ``y`` (``(nz, n_lines, m)``), its lines shared among threads."""
    _run(
        [
            lambda a=a, b=b: _thomas_solve(y[:, a:b], tuple(f[:, a:b] for f in factors), tmp[a:b])
            for a, b in _parts(y.shape[1], y.size)
        ]
    )


_TILE, _CHUNK = 64, 512  # column-wise kernels: rows per tile, tiles per chunk


def _tiled(*arrays: np.ndarray) -> list[tuple[bool, list[np.ndarray]]]:
    """Matching chunks of ``(n, m)`` arrays reshaped to ``(tiles, _TILE * m)`` (the
    per-column scalars then broadcast along long inner loops), then the leftover rows."""
    n, m = arrays[0].shape
    whole = n // _TILE * _TILE
    views = [a[:whole].reshape(-1, _TILE * m) for a in arrays]
    out = [(True, [v[s : s + _CHUNK] for v in views]) for s in range(0, whole // _TILE, _CHUNK)]
    if whole < n:
        out.append((False, [a[whole:] for a in arrays]))
    return out


def _by_chunks(fn: Callable, *arrays: np.ndarray) -> list:
    """``fn(tiled, chunks)`` on every chunk of :func:`_tiled`, in parallel; results in order."""
    chunks = _tiled(*arrays)
    k = len(_parts(len(chunks), arrays[0].size))
    groups = np.array_split(np.arange(len(chunks)), k)
    res = _run([lambda g=g: [fn(*chunks[i]) for i in g] for g in groups])
    return [r for group in res for r in group]


def _reduce(fn: Callable, *arrays: np.ndarray) -> np.ndarray:
    """Sum over the chunks of :func:`_tiled` of ``fn(tiled, chunks)``, a column-wise dot
    product on each chunk, always in the same order (whatever the thread count)."""
    m = arrays[0].shape[1]

    def chunk(tiled: bool, views: list[np.ndarray]) -> np.ndarray:
        d = fn(tiled, views)
        return d.reshape(_TILE, m).sum(axis=0) if tiled else d

    out = np.zeros(m)
    for d in _by_chunks(chunk, *arrays):
        out += d
    return out


def _column_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot products of two ``(n, m)`` arrays."""
    return _reduce(lambda tiled, v: np.einsum("ij,ij->j", v[0], v[1]), a, b)


def _cg_update(
    X: np.ndarray, R: np.ndarray, P: np.ndarray, Q: np.ndarray, alpha: np.ndarray
) -> np.ndarray:
    """``X += alpha P``, ``R -= alpha Q`` column by column; returns ``|R|^2`` per column."""
    at, mt = np.tile(alpha, _TILE), np.tile(-alpha, _TILE)

    def step(tiled: bool, v: list[np.ndarray]) -> np.ndarray:
        x, r, p, q = v
        x += p * (at if tiled else alpha)
        r += q * (mt if tiled else -alpha)
        return np.einsum("ij,ij->j", r, r)

    return _reduce(step, X, R, P, Q)


def _cg_direction(
    P: np.ndarray, Q: np.ndarray, Z: np.ndarray, R: np.ndarray, RES: np.ndarray, beta: np.ndarray
) -> np.ndarray:
    """``P = Z + beta P``, ``Q = A Z + beta Q`` (``A Z = R - RES``) column by column;
    returns ``P . Q``."""
    bt = np.tile(beta, _TILE)

    def step(tiled: bool, v: list[np.ndarray]) -> np.ndarray:
        p, q, z, r, res = v
        s = bt if tiled else beta
        p *= s
        p += z
        q *= s
        q += r
        q -= res
        return np.einsum("ij,ij->j", p, q)

    return _reduce(step, P, Q, Z, R, RES)


class _Multigrid:
    """Geometric multigrid V-cycle for the free-node operator of a :class:`PoissonProblem`.

    Lateral full coarsening by bilinear interpolation (restricted to free nodes), z never
    coarsened, z-line Gauss-Seidel over a colouring of the lines, a sparse LU on the
    coarsest level; see ``docs/poisson_solver.md``. The cycle is symmetric positive
    definite (the post-smoother sweeps the colours in reverse order), a preconditioner for
    CG, and is applied to many right-hand sides at once.

    Parameters
    ----------
    coarse
        ``"lumped"`` (default): coarse operators ``P^T L P + lump(P^T Z P)``, the Galerkin
        product of the lateral part ``L`` of the operator and the Galerkin product of its
        z-links ``Z`` lumped onto the lines (each coarse z-coupling summed over the 3 x 3
        lateral neighbourhood it spreads to): 11 couplings a row instead of 27, symmetric
        positive definite, exact on laterally constant fields. ``"galerkin"``: the exact
        ``P^T A P`` (one iteration fewer at times, ~2.4x the coarse-level work).
    max_coarse
        Unknowns at which coarsening stops; that level is factorised.
    sweeps
        Line Gauss-Seidel sweeps before and after the coarse-grid correction.
    """

    def __init__(
        self,
        problem: PoissonProblem,
        *,
        coarse: str = "lumped",
        max_coarse: int = 4000,
        sweeps: int = 1,
    ) -> None:
        if coarse not in ("lumped", "galerkin"):
            raise ValueError(f"coarse must be 'lumped' or 'galerkin', got {coarse!r}")
        self.coarse, self.sweeps = coarse, sweeps
        nz, ny, nx = problem.shape
        nzi, plane = nz - 2, ny * nx  # the top and bottom planes are Dirichlet
        nat = problem.free - plane  # free node -> index in the (nzi, ny, nx) interior
        n = nzi * plane
        alive = np.zeros(n, dtype=bool)
        alive[nat] = True
        A = problem.A.tocoo()
        r, c = nat[A.row], nat[A.col]
        A_nat = sp.csr_matrix((A.data, (r, c)), shape=(n, n))
        # Split A = L + Z: Z holds the z-links with their share of the diagonal (links to
        # Dirichlet nodes above and below included), L the lateral links (gate edges too).
        zl = (r % plane == c % plane) & (r != c)
        Fd = problem.A_fd.tocoo()
        zd = (problem.free[Fd.row] % plane) == (problem.fixed[Fd.col] % plane)
        dz = -np.bincount(r[zl], weights=A.data[zl], minlength=n)
        dz -= np.bincount(nat[Fd.row[zd]], weights=Fd.data[zd], minlength=n)
        Z_nat = sp.csr_matrix((A.data[zl], (r[zl], c[zl])), shape=(n, n)) + sp.diags(dz)
        L_nat = (A_nat - Z_nat).tocsr()
        # Gate nodes stay in the level as decoupled identity rows (their value is 0).
        A_nat = A_nat + sp.diags((~alive).astype(float))
        shape2d = (ny, nx)
        self.levels = [_Level(A_nat, nzi, shape2d)]
        self.fine_pos = self.levels[0].pos[nat]  # free node -> fine level position
        while self.levels[-1].n > max_coarse:
            fine = self.levels[-1]
            if all(_coarse_nodes(k).size == k for k in shape2d):
                break
            Py, Px = (_interp_1d(k) for k in shape2d)
            P = sp.kron(sp.identity(nzi, format="csr"), sp.kron(Py, Px, format="csr"), "csr")
            P = (sp.diags(alive.astype(float)) @ P).tocsr()  # no interpolation to gate nodes
            P.eliminate_zeros()
            alive = np.diff(P.tocsc().indptr) > 0  # coarse nodes that reach a free node
            shape2d = (Py.shape[1], Px.shape[1])
            dead = sp.diags((~alive).astype(float))
            L_nat = (P.T @ (L_nat @ P)).tocsr()
            if coarse == "lumped":
                Zc = (P.T @ (Z_nat @ P)).tocoo()
                lines = shape2d[0] * shape2d[1]
                col = Zc.col - Zc.col % lines + Zc.row % lines  # same plane, own line
                Z_nat = sp.csr_matrix((Zc.data, (Zc.row, col)), shape=Zc.shape)
                Z_nat = ((Z_nat + Z_nat.T) * 0.5).tocsr()  # symmetric already, to round-off
                A_nat = (L_nat + Z_nat + dead).tocsr()
            else:
                A_nat = (P.T @ (A_nat @ P)).tocsr() + dead
            level = _Level(A_nat, nzi, shape2d)
            P = P.tocoo()
            fine.P = sp.csr_matrix(
                (P.data, (fine.pos[P.row], level.pos[P.col])), shape=(fine.n, level.n)
            )
            fine.R = fine.P.T.tocsr()
            self.levels.append(level)
        self.coarse_lu = sp.linalg.splu(
            self.levels[-1].A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0
        )
        self._setup_cycle()

    def __repr__(self) -> str:
        rows = [
            f"  level {i}: {lv.shape2d[1]} x {lv.shape2d[0]} x {lv.nz}, {lv.n:,} unknowns, "
            f"{lv.A.nnz:,} non-zeros, {len(lv.blocks)} colours"
            for i, lv in enumerate(self.levels)
        ]
        return "\n".join(["geometric multigrid (lateral coarsening, z-line Gauss-Seidel)", *rows])

    @property
    def A(self) -> sp.csr_matrix:
        """The fine operator in the fine level's ordering (identity on gate nodes)."""
        return self.levels[0].A

    def free_preconditioner(self) -> sp.linalg.LinearOperator:
        """The V-cycle as an operator on free-node vectors (``problem.free`` order)."""
        n = self.fine_pos.size

        def apply(x: np.ndarray) -> np.ndarray:
            x2 = np.asarray(x).reshape(n, -1)
            b = np.zeros((self.A.shape[0], x2.shape[1]))
            b[self.fine_pos] = x2
            return self.vcycle(b)[self.fine_pos].reshape(np.shape(x))

        return sp.linalg.LinearOperator((n, n), matvec=apply, matmat=apply, dtype=float)

    def sequence(self, level: int) -> list[int]:
        """Colour order of the pre-smoother on ``level`` (the post-smoother reverses it)."""
        return list(range(len(self.levels[level].blocks))) * self.sweeps

    def _setup_cycle(self) -> None:
        """Smoothing plans per level and the restriction onto the residual's blocks."""
        self.pre: list[_Plan] = []
        self.post0: _Plan | None = None
        for level, lv in enumerate(self.levels[:-1]):
            plan = _Plan(lv, self.sequence(level))
            self.pre.append(plan)
            # The pre-smoother ends on the last colour block, so the residual lives on the
            # rows before it; the post-smoother starts on that block and overwrites it, so
            # the coarse correction is only needed on those rows too.
            assert plan.seq[-1] == len(lv.blocks) - 1 and plan.n_res == lv.blocks[-1][0]
            lv.P_res = lv.P[: plan.n_res].tocsr()
            lv.R_res = lv.P_res.T.tocsr()
        if len(self.levels) > 1:
            self.post0 = _Plan(self.levels[0], self.pre[0].seq[::-1], aligned=True)

    def _work(self, level: int, m: int) -> dict:
        """Per-level buffers and right-hand-side-broadcast line factors for ``m`` columns."""
        lv = self.levels[level]
        if lv.work.get("m") != m:
            lv.work = {}  # free the old buffers first
            lv.work = {
                "m": m,
                "x": np.empty((lv.n, m)),
                "tmp": np.empty((max(k for _, _, k in lv.blocks), m)),
                "factors": [
                    tuple(
                        np.ascontiguousarray(np.broadcast_to(f[:, :, None], (*f.shape, m)))
                        for f in fac
                    )
                    for fac in lv.factors
                ],
            }
            if level < len(self.levels) - 1:
                lv.work["r"] = np.empty((self.pre[level].n_res, m))
                lv.work["bc"] = np.empty((self.levels[level + 1].n, m))
            if level == 0 and self.post0 is not None:
                lv.work["res"] = res = np.empty((lv.n, m))
                a, e, _ = lv.blocks[self.post0.seq[-1]]
                res[a:e] = 0.0  # the residual vanishes on the colour updated last
        return lv.work

    def precondition(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``z = M r`` (one V-cycle) and the residual ``r - A z``, in buffers that the next
        call overwrites.

        The residual (hence ``A z``) comes almost free: it vanishes on the post-smoother's
        last colour, and on the others it is the line right-hand side saved at their last
        update less one cross-line product, instead of a whole sparse product with ``A``.
        """
        if len(self.levels) == 1:
            z = self.vcycle(r)
            return z, r - self.A @ z
        z = self.vcycle(r, 0, want_az=True)
        return z, self.levels[0].work["res"]

    def vcycle(self, b: np.ndarray, level: int = 0, want_az: bool = False) -> np.ndarray:
        """One V-cycle from a zero guess for ``A_level x = b`` (``b`` of shape ``(n, m)``).

        The result lives in a buffer of the level that the next cycle overwrites.
        """
        if level == len(self.levels) - 1:
            return np.ascontiguousarray(self.coarse_lu.solve(b))
        lv = self.levels[level]
        w = self._work(level, b.shape[1])
        x, r = w["x"], w["r"]
        plan = self.pre[level]
        if len(lv.blocks) > 2:  # colours not yet updated are read as zeros
            a, e, _ = lv.blocks[plan.seq[0]]
            _rows(_zero, x[e:])
            _rows(_zero, x[:a])
        _smooth(lv, w, x, b, plan, zero=True, save=r)
        _residual(lv, plan, x, b, r)
        bc = w["bc"]
        _rows(_zero, bc)
        _spmm_add(lv.R_res, r, bc)
        _spmm_add(lv.P_res, self.vcycle(bc, level + 1), x[: lv.P_res.shape[0]])
        if want_az:
            _smooth(lv, w, x, b, self.post0, save=w["res"])
            _residual(lv, self.post0, x, b, w["res"])
        else:
            _smooth(lv, w, x, b, self.pre[level], reverse=True)
        return x


class _Plan:
    """A colour sequence of line Gauss-Seidel on a level, and what the residual after it
    needs: the residual vanishes on the colour updated last; on every other colour ``q``
    it is ``b_q - s_q - O_q x`` with ``s_q = T_q x_q`` the line right-hand side saved at
    that colour's last update. ``blocks`` lists ``(q, a, e, s, f)``: colour ``q``'s rows
    ``[a, e)`` of ``x`` and ``[s, f)`` of the compact residual (or, ``aligned``, of a
    residual laid out like ``x``, zero on the last colour)."""

    def __init__(self, lv: _Level, seq: list[int], *, aligned: bool = False) -> None:
        self.seq = seq
        self.blocks: list[tuple[int, int, int, int, int]] = []
        offset = 0
        for q in range(len(lv.blocks)):
            if q == seq[-1]:
                continue
            a, e, _ = lv.blocks[q]
            s = a if aligned else offset  # aligned: the residual has x's full layout
            self.blocks.append((q, a, e, s, s + e - a))
            offset += e - a
        self.n_res = lv.n if aligned else offset
        self.save_at = {
            max(i for i, q2 in enumerate(seq) if q2 == blk[0]): blk for blk in self.blocks
        }


def _smooth(
    lv: _Level,
    w: dict,
    x: np.ndarray,
    b: np.ndarray,
    plan: _Plan,
    *,
    zero: bool = False,
    save: np.ndarray | None = None,
    reverse: bool = False,
) -> None:
    """Line Gauss-Seidel in place: ``x_q = T_q^-1 (b_q - O_q x)`` for the colours of
    ``plan`` (reversed with ``reverse``). ``zero``: ``x`` is zero on entry, so the first
    update skips its product. ``save``: copy the right-hand sides the residual needs."""
    xv = lv.views(x)
    m = x.shape[1]
    seq = plan.seq[::-1] if reverse else plan.seq
    for i, q in enumerate(seq):
        a, e, k = lv.blocks[q]
        _rows(np.copyto, x[a:e], b[a:e])
        if not (zero and i == 0):
            _spmm_add(lv.On[q], x, x[a:e])
        if save is not None and i in plan.save_at:
            _, _, _, s, f = plan.save_at[i]
            _rows(np.copyto, save[s:f], x[a:e])
        _line_solve(xv[q], w["factors"][q], w["tmp"][:k].reshape(k, m))


def _residual(lv: _Level, plan: _Plan, x: np.ndarray, b: np.ndarray, res: np.ndarray) -> None:
    """The compact residual after ``plan``'s sweep; ``res`` holds the saved ``s_q``."""
    for q, a, e, s, f in plan.blocks:
        _rows(_rsub, b[a:e], res[s:f])
        _spmm_add(lv.On[q], x, res[s:f])


def _block_pcg(
    A: sp.csr_matrix,
    B: np.ndarray,
    precondition: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    target: np.ndarray,
    max_iter: int,
    X: np.ndarray,
) -> np.ndarray:
    """Preconditioned CG on every column of ``B`` at once, each with its own step lengths.

    ``precondition(R)`` returns ``Z = M R`` and ``R - A Z``. ``X`` (``(n, m)``, the initial guess)
    is updated in place; a column stops (its ``X`` is frozen, its further iterations are
    discarded) once its recursive residual norm is at most ``target[j]``. Returns the
    iterations each column used (``max_iter`` for those that did not get there).
    """
    m = B.shape[1]
    R = B - A @ X if np.any(X) else B.copy()
    n_iter = np.zeros(m, dtype=np.int64)
    active = np.sqrt(_column_dot(R, R)) > target
    if not active.any():
        return n_iter
    Z, RES = precondition(R)
    P, Q = Z.copy(), R - RES  # Q = A P
    rz = _column_dot(R, Z)
    pq = _column_dot(P, Q)
    for it in range(1, max_iter + 1):
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = np.where(active, rz / pq, 0.0)
        rr = _cg_update(X, R, P, Q, alpha)
        n_iter[active] = it
        active &= np.sqrt(rr) > target
        if not active.any() or it == max_iter:
            break
        Z, RES = precondition(R)
        rz_new = _column_dot(R, Z)
        with np.errstate(divide="ignore", invalid="ignore"):
            beta = np.where(active, rz_new / rz, 0.0)
        rz = rz_new
        pq = _cg_direction(P, Q, Z, R, RES, beta)
    return n_iter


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
        solutions = _solve_units_batched(problem, rtol, max_iter, j_cut, workers, progress)
    else:
        solutions = _solve_units_by_gate(problem, method, rtol, max_iter, j_cut, workers, progress)
    return _unit_potential_dataset(problem, solutions, j_cut, method)


def _cut_index(problem: PoissonProblem, cut_y_nm: float | None) -> int:
    """Row of the lateral grid nearest ``cut_y_nm`` (default: the dots' mean y, else 0)."""
    if cut_y_nm is None:
        centres = problem.design.dot_centres_nm
        cut_y_nm = float(np.mean(centres[:, 1])) if len(centres) else 0.0
    return int(np.argmin(np.abs(problem.design.grid.y_nm - cut_y_nm)))


def _solve_units_batched(
    problem: PoissonProblem,
    rtol: float,
    max_iter: int | None,
    j_cut: int,
    threads: int,
    progress: bool,
) -> list[_GateSolution]:
    """All gates at 1 V as one block of right-hand sides (``gmg``)."""
    from tqdm.auto import tqdm

    n_gates, k_2deg = len(problem.design.names), problem.stack.k_2deg
    with tqdm(total=n_gates, desc="Poisson: unit potentials", disable=not progress) as bar:
        solved = problem.solve_many(np.eye(n_gates), rtol=rtol, max_iter=max_iter, threads=threads)
        bar.update(n_gates)
    return [
        (g, res.phi[k_2deg], res.phi[:, j_cut, :], res.residual, res.n_iter, res.seconds)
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
