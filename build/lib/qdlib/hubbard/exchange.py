"""Exchange of a detuned double dot: exact diagonalisation of the two-site Hubbard model.

Two electrons on sites 0 and 1 with on-site energies ``e_i``, hopping ``t`` and on-site
repulsion ``U_i``. The triplets are the (1,1) states at ``E_T = e_0 + e_1``; the singlet sector
in the basis ``S(1,1)``, ``(2,0)``, ``(0,2)`` is

.. math::

    H_S = \\begin{pmatrix} e_0 + e_1 & \\sqrt2\\,t & \\sqrt2\\,t \\\\
                          \\sqrt2\\,t & 2 e_0 + U_0 & 0 \\\\
                          \\sqrt2\\,t & 0 & 2 e_1 + U_1 \\end{pmatrix},

and the exchange is ``J = E_T - min eig(H_S)`` (> 0: singlet below). The sign of ``t`` does not
enter. At zero detuning with ``U_0 = U_1 = U``, ``J = (sqrt(U^2 + 16 t^2) - U)/2``, which tends
to the second-order ``4 t^2/U`` for ``|t| << U``; detuning ``e_0 - e_1 = eps`` brings ``(2,0)`` or
``(0,2)`` down to ``U - |eps|`` above ``(1,1)`` and ``J`` rises as ``2 t^2/(U_0 + eps) + 2 t^2/(U_1
- eps)``. Inter-site Coulomb and exchange integrals are not part of the model (as in
:mod:`qdlib.hubbard.model`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["exchange_meV", "pair_exchange_meV"]


def exchange_meV(
    e0_meV: ArrayLike, e1_meV: ArrayLike, t_meV: ArrayLike, U0_meV: ArrayLike, U1_meV: ArrayLike
) -> np.ndarray:
    """Singlet-triplet splitting ``J = E_T - E_S`` (meV) of the two-site model (broadcasts).

    Raises
    ------
    ValueError
        Non-finite input.
    """
    e0, e1, t, U0, U1 = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (e0_meV, e1_meV, t_meV, U0_meV, U1_meV))
    )
    if not all(np.all(np.isfinite(a)) for a in (e0, e1, t, U0, U1)):
        raise ValueError("exchange_meV needs finite e, t and U")
    H = np.zeros((*e0.shape, 3, 3))
    # Energies relative to the triplet e0 + e1, so that J = -min eig.
    H[..., 1, 1] = e0 - e1 + U0
    H[..., 2, 2] = e1 - e0 + U1
    H[..., 0, 1] = H[..., 1, 0] = H[..., 0, 2] = H[..., 2, 0] = np.sqrt(2.0) * t
    return 0.0 - np.linalg.eigvalsh(H)[..., 0]  # 0.0 -: no -0.0 at t = 0


def pair_exchange_meV(e_meV: ArrayLike, t_meV: ArrayLike, U_meV: ArrayLike) -> np.ndarray:
    """``(N, N)`` exchange of every coupled pair ``i, j`` from its own two-site model.

    ``e_meV``, ``U_meV`` are ``(N,)``, ``t_meV`` the symmetric ``(N, N)`` hopping matrix. A pair
    with ``t_ij = 0`` has ``J_ij = 0``; the diagonal is zero. The other dots are not part of a
    pair's model (their hopping to it is a higher-order correction).
    """
    e = np.asarray(e_meV, dtype=float)
    U = np.asarray(U_meV, dtype=float)
    t = np.asarray(t_meV, dtype=float)
    i, j = np.triu_indices(len(e), 1)
    J = np.zeros_like(t)
    J[i, j] = J[j, i] = exchange_meV(e[i], e[j], t[i, j], U[i], U[j])
    return J
