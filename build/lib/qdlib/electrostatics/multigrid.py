"""Geometric multigrid and block conjugate gradients for the Poisson operator of
:class:`qdlib.electrostatics.poisson.PoissonProblem`.

The free-node system ``A x = b`` (symmetric positive definite) is strongly anisotropic: a
vertical link conducts ``h^2 / dz^2`` times more than a lateral one. :class:`Multigrid`
therefore keeps the full z resolution on every level and coarsens only laterally, and
smooths whole vertical lines at once:

- levels: the interior planes ``k = 1 .. nz-2``; each coarser level keeps the even lateral
  nodes and always the last one (:func:`_coarse_nodes`), down to ``max_coarse`` unknowns,
  which are factorised by a sparse LU;
- interpolation ``P``: bilinear in (x, y), the identity in z, zero onto gate nodes; the
  restriction is ``P^T``;
- coarse operators: ``A = L + Z`` split into lateral links ``L`` and z-links ``Z``;
  ``L_c = P^T L P`` and ``Z_c = lump(P^T Z P)``, the Galerkin z-couplings summed back onto
  their line (``coarse="galerkin"``: the exact ``P^T A P``);
- smoother: z-line Gauss-Seidel over a colouring of the lines (red-black for the 5-point
  lateral stencil, 2 x 2 for the 9-point Galerkin stencils),
  ``x_q = T_q^-1 (b_q - O_q x)`` with ``T_q`` the tridiagonal z-part of colour ``q``
  (solved by the Thomas algorithm, ``T = L D L^T``) and ``O_q`` its cross-line couplings;
  the post-smoother sweeps the colours in reverse, so the V-cycle is a symmetric positive
  definite preconditioner.

:func:`block_pcg` runs preconditioned CG on many right-hand sides as the columns of one
block, each column with its own step lengths ``alpha_j = (r_j . z_j) / (p_j . A p_j)`` and
its own stopping test, so that the memory-bound sparse products and line solves are shared.
The V-cycle returns the residual ``r - A z`` almost for free (see
:meth:`Multigrid.precondition`), which gives ``A p`` without a product with ``A``.

The kernels run on the threads of :func:`kernel_threads`, split so that every result is
bit-identical whatever the thread count. The method, its alternatives and its cost are in
``docs/poisson_solver.md``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401 -- sp.linalg

if TYPE_CHECKING:
    from qdlib.electrostatics.poisson import PoissonProblem

__all__ = ["Multigrid", "block_pcg", "kernel_threads", "residual_norms"]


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
def kernel_threads(n: int) -> Iterator[None]:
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


class Multigrid:
    """Geometric multigrid V-cycle for the free-node operator of a
    :class:`qdlib.electrostatics.poisson.PoissonProblem`.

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


def block_pcg(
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


def residual_norms(A: sp.csr_matrix, X: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``||B_j - A X_j||`` of every column (``X``, ``B`` C-contiguous ``(n, m)`` arrays)."""
    res = np.zeros((B.shape[0], X.shape[1]))
    _spmm_add(A, X, res)
    _rows(_rsub, B, res)
    return np.sqrt(_column_dot(res, res))
