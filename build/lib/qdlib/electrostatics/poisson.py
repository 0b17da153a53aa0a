"""3D electrostatics of the gated heterostructure: one unit-voltage potential per gate.

Equation and discretisation
---------------------------
``div(eps_r grad phi) = 0`` in the box (no free charge), finite volumes on the node grid
(x, y uniform with spacing h, z from :class:`qdlib.layouts.heterostructure.StackGrid`): a 7-point
stencil whose link conductances are

- vertical link ``k -> k+1``: ``eps_k h_x h_y / dz_k`` (``eps_k`` of the one layer holding the
  segment, exact because interfaces lie on nodes);
- lateral link in plane ``k``: ``(eps_{k-1} dz_{k-1} + eps_k dz_k) / 2`` times the dual-cell
  width across the link (the dual face straddles the interface, so the thickness-weighted mean
  of the two permittivities is the exact flux average).

Boundary conditions: Dirichlet ``phi = 0`` on the top and bottom faces; ``phi = V_g`` inside
gate ``g``; homogeneous Neumann on the four sides (half dual cells there, the symmetric form of
a mirror ghost node), or with ``grounded_sides`` Dirichlet there too (the carrier's image
charges, :mod:`qdlib.hubbard.screening`).

Gate edges sit anywhere inside cells. A node is inside a gate when the gate covers half or
more of its dual cell (``c >= 1/2``, :mod:`qdlib.layouts.gates`). A lateral link from a free node
``i`` to a gate node ``j`` then meets the true edge at the fraction ``theta = 3/2 - c_i - c_j`` of
its length (exact for straight axis-aligned edges), and its conductance is divided by
``theta``: the symmetric second-order boundary treatment of Gibou, Fedkiw, Cheng & Kang,
J. Comput. Phys. 176, 205 (2002). On a face plane that holds gates (a pinned surface) the
Dirichlet value is the cell average ``sum_g V_g c_g``, the midpoint rule for the boundary
data. Both keep the error O(h^2) (tested against Davies, Larkin & Sukhorukov,
J. Appl. Phys. 77, 4504 (1995)).

The error's constant depends on where an edge falls in its cell: ``phi`` is continuous in the edge
position but its slope jumps when a node changes sides. At h = 5 nm that moves ``t`` by up to 13 %,
so the workflow solves on a grid ``poisson.lateral_refine`` times finer and keeps the nodes of the
design grid (:func:`qdlib.electrostatics.unit_potentials.at_nodes_of`; ``docs/design.md``, "Pitch by
re-placed gates").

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
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401 -- sp.linalg

from qdlib.electrostatics.multigrid import Multigrid, block_pcg, kernel_threads, residual_norms
from qdlib.layouts.gates import GateDesign
from qdlib.layouts.heterostructure import StackGrid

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
        vanish far away, :mod:`qdlib.hubbard.screening`); the unit potentials keep Neumann sides.
        Four flags ``(x low, x high, y low, y high)`` choose side by side (the Richardson
        patch, :func:`qdlib.electrostatics.richardson.richardson_unit_potentials`).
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
        (:mod:`qdlib.hubbard.screening`) need it: their Dirichlet data vary from node to node.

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


