"""Two-electron Coulomb integrals ``(ij|kl)`` of gridded orbitals in a well of finite width.

The interaction is the one of :mod:`qdlib.hubbard.coulomb` (``U``): carriers ``w(x, y) xi(z)``
with ``xi`` the lowest state of an infinite square well of width ``W``; averaged over ``z`` the
in-plane kernel is

.. math::

    K(s) = \\frac{e^2}{4\\pi\\epsilon\\epsilon_0} \\int_{-W}^{W} d\\Delta\\,
           \\frac{g(\\Delta)}{\\sqrt{s^2 + \\Delta^2}}, \\qquad
    g(\\Delta) = \\frac1W \\Big[(1 - u)\\big(1 + \\tfrac12 \\cos 2\\pi u\\big)
                 + \\tfrac{3}{4\\pi} \\sin 2\\pi u\\Big], \\quad u = |\\Delta|/W,

``g`` the autocorrelation of ``xi^2`` (``int g = 1``; its Laplace transform is the form factor
:func:`qdlib.hubbard.coulomb.z_form_factor`). In chemists' notation

.. math::

    (ij|kl) = \\int d^2r\\, d^2r'\\; w_i(r) w_j(r)\\, K(|r - r'|)\\, w_k(r') w_l(r').

Method: the pair densities ``rho_ij = w_i w_j`` are sampled on the window's nodes and the
convolution with ``K`` is done by FFT on a zero-padded periodic box with the kernel truncated
at the window's diagonal ``D`` (``K_D(s) = K(s)`` for ``s < D``, 0 beyond), whose transform

.. math::  \\tilde K_D(q) = 2\\pi \\int_0^D ds\\; s K(s) J_0(q s)

is integrated numerically (``s = 0`` is harmless: ``s K(s) -> 0``). With the box at least the
window plus ``D`` along each axis no periodic image reaches the window, so the result is the
aperiodic integral of the band-limited densities: spectrally accurate in ``h``, like
:func:`qdlib.hubbard.coulomb.coulomb_fourier`, whose ``U`` the diagonal ``(ii|ii)`` reproduces.
The screened interaction of the device's stack (:mod:`qdlib.hubbard.screening`) is not offered
here: its kernel is known in ``q`` only, not truncated in ``s``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike
from scipy import fft, special

from qdlib.material import Material

__all__ = ["coulomb_tensor", "pair_indices", "well_autocorrelation", "z_averaged_kernel"]

# Gauss-Legendre nodes of the z average (after Delta = s sinh(tau), a smooth integrand).
_TAU_NODES = 48
# Nodes a Gauss-Legendre panel of the radial (Hankel) integral.
_S_NODES = 8
# Geometric panels that resolve s K(s) ~ s log(W/s) towards s = 0.
_S_GRADED = 24
# Pair densities transformed at once (bounds the memory of the FFT batch).
_BATCH = 64


def well_autocorrelation(delta_nm: ArrayLike, well_width_nm: float) -> np.ndarray:
    """``g(Delta)`` (nm^-1) of the module docstring; zero for ``|Delta| > W``."""
    if not well_width_nm > 0:
        raise ValueError(f"well_width_nm must be > 0, got {well_width_nm!r}")
    u = np.abs(np.asarray(delta_nm, dtype=float)) / well_width_nm
    g = (1 - u) * (1 + 0.5 * np.cos(2 * np.pi * u)) + 3 / (4 * np.pi) * np.sin(2 * np.pi * u)
    return np.where(u <= 1, g / well_width_nm, 0.0)


def z_averaged_kernel(s_nm: ArrayLike, well_width_nm: float, material: Material) -> np.ndarray:
    """``s K(s)`` (meV nm) of the module docstring at in-plane distances ``s >= 0`` (nm).

    With ``Delta = s sinh(tau)``, ``d Delta / sqrt(s^2 + Delta^2) = d tau``, so
    ``s K(s) = 2 k_C s int_0^{asinh(W/s)} g(s sinh tau) d tau`` (``k_C = 2 Ry* a_B*``) has a
    smooth integrand; ``W = 0`` gives ``k_C``.
    """
    s = np.asarray(s_nm, dtype=float)
    k_c = 2 * material.rydberg_meV * material.bohr_radius_nm
    if well_width_nm == 0:
        return np.full_like(s, k_c)
    x, w = special.roots_legendre(_TAU_NODES)
    safe = np.maximum(s, 1e-300)
    top = np.arcsinh(well_width_nm / safe)
    tau = 0.5 * top[..., None] * (x + 1)
    inner = 0.5 * top * np.sum(w * well_autocorrelation(safe[..., None] * np.sinh(tau),
                                                         well_width_nm), axis=-1)
    return np.where(s > 0, 2 * k_c * s * inner, 0.0)


def _radial_nodes(D_nm: float, q_max: float, well_width_nm: float) -> tuple[np.ndarray, ...]:
    """Gauss-Legendre nodes and weights on ``[0, D]``: geometric panels below ``W`` (or the
    uniform panel width), uniform panels of at most ``pi / q_max`` beyond."""
    width = min(np.pi / q_max, D_nm / 8)
    graded_top = min(max(well_width_nm, width), D_nm)
    edges = graded_top * 2.0 ** -np.arange(_S_GRADED, -1, -1.0)
    n_uniform = int(np.ceil((D_nm - graded_top) / width))
    edges = np.concatenate([[0.0], edges, np.linspace(graded_top, D_nm, n_uniform + 1)[1:]])
    x, w = special.roots_legendre(_S_NODES)
    lo, hi = edges[:-1, None], edges[1:, None]
    return (0.5 * (hi - lo) * (x + 1) + lo).ravel(), (0.5 * (hi - lo) * w).ravel()


@lru_cache(maxsize=8)
def _kernel_transform(
    shape: tuple[int, int], h_nm: float, well_width_nm: float, material: Material
) -> tuple[np.ndarray, tuple[int, int]]:
    """``K_D(q) / h^2`` on the ``rfft2`` grid of the padded box (meV) and the box's shape,
    for a window of ``shape`` nodes; cached (a study's windows share their shape)."""
    ny, nx = shape
    D = h_nm * np.hypot(ny - 1, nx - 1) * (1 + 1e-9)
    pad = int(np.ceil(D / h_nm)) + 1
    py, px = fft.next_fast_len(ny + pad), fft.next_fast_len(nx + pad)
    qy = 2 * np.pi * fft.fftfreq(py, d=h_nm)
    qx = 2 * np.pi * fft.rfftfreq(px, d=h_nm)
    q = np.hypot(qy[:, None], qx[None, :])
    unique, inverse = np.unique(q, return_inverse=True)
    s, w = _radial_nodes(D, float(unique[-1]), well_width_nm)
    sk = w * z_averaged_kernel(s, well_width_nm, material)
    values = np.empty_like(unique)
    for start in range(0, unique.size, 512):  # bounds the J0 table's memory
        chunk = unique[start : start + 512]
        values[start : start + 512] = special.j0(np.outer(chunk, s)) @ sk
    out = (2 * np.pi * values / h_nm**2)[inverse].reshape(q.shape)
    out.setflags(write=False)
    return out, (py, px)


def pair_indices(n_orbitals: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``i >= j`` in pyscf's packed lower-triangle order (``ij = i (i + 1)/2 + j``)."""
    return np.tril_indices(int(n_orbitals))


def coulomb_tensor(
    orbitals: ArrayLike,
    h_nm: float,
    well_width_nm: float,
    material: Material,
) -> np.ndarray:
    """``(ij|kl)`` (meV) of real orbitals on a uniform grid, packed 4-fold.

    Parameters
    ----------
    orbitals
        ``(M, ny, nx)`` real orbitals (nm^-1) on the window's nodes, ``h^2 sum w_i w_j`` the
        overlap (orthonormal in use, not required).
    h_nm
        Grid spacing (nm).
    well_width_nm
        ``W`` (nm), >= 0 (0: strictly 2D).
    material
        Gives ``e^2 / (4 pi eps eps0) = 2 Ry* a_B*``.

    Returns
    -------
    numpy.ndarray
        ``(P, P)`` with ``P = M (M + 1)/2``: entry ``[ij, kl]`` is ``(ij|kl)`` for the pairs of
        :func:`pair_indices`, pyscf's 4-fold format (``pyscf.ao2mo.restore(1, ., M)`` unpacks).
    """
    w = np.asarray(orbitals, dtype=float)
    if w.ndim != 3 or min(w.shape[1:]) < 3:
        raise ValueError(f"orbitals must be (M, ny, nx) with ny, nx >= 3, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("orbitals contain NaN or inf")
    if not (np.isfinite(h_nm) and h_nm > 0):
        raise ValueError(f"h_nm must be finite and > 0, got {h_nm!r}")
    if not (np.isfinite(well_width_nm) and well_width_nm >= 0):
        raise ValueError(f"well_width_nm must be finite and >= 0, got {well_width_nm!r}")
    m, ny, nx = w.shape
    kernel, (py, px) = _kernel_transform((ny, nx), float(h_nm), float(well_width_nm), material)
    i, j = pair_indices(m)
    rho = (w[i] * w[j]).reshape(len(i), -1)
    potential = np.empty_like(rho)
    for start in range(0, len(i), _BATCH):
        block = rho[start : start + _BATCH].reshape(-1, ny, nx)
        spec = fft.rfft2(block, s=(py, px), workers=-1) * kernel
        potential[start : start + _BATCH] = (
            fft.irfft2(spec, s=(py, px), workers=-1)[:, :ny, :nx].reshape(len(block), -1)
        )
    tensor = (rho @ potential.T) * h_nm**4
    return 0.5 * (tensor + tensor.T)

