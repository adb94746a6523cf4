"""The input polynomial the FMU applies between communication points.

On step ``[t_i, t_{i+1}]`` the master sets an input's value ``a_i`` and its
derivatives ``b_i``, ``c_i`` (``fmi2SetRealInputDerivatives``, orders 1 and
2) at ``t_i``; the FMU applies ``a_i + b_i (t - t_i) + c_i (t - t_i)^2 / 2``.
:func:`input_stencil` is the one definition of those coefficients from the
node samples (sparse maps, used by the lifted trial model);
:func:`input_polynomials` is its dense view for the master.
"""

from __future__ import annotations

import functools

import numpy as np

from ..errors import ConfigurationError

__all__ = ["ORDERS", "input_stencil", "input_polynomials"]

#: interpolation orders: 0 zero-order hold, 1 linear, 2 quadratic
ORDERS = (0, 1, 2)


class _Rows:
    """A stencil with the same few consecutive columns per row: row ``i`` weighs
    ``u[start_i + j]`` by ``weights[i, j]``.

    Its product with dense node samples is the CSR product's arithmetic, term for term
    and in the same order (bit for bit), without importing scipy: the master needs only
    the dense product, the lifted model the sparse matrix (:meth:`tocsr`).
    """

    def __init__(self, starts, weights, n_cols: int):
        self.starts = np.asarray(starts, dtype=np.intp)
        self.weights = np.asarray(weights, dtype=float)   # (rows, columns per row)
        self.shape = (len(self.starts), int(n_cols))

    def __matmul__(self, u):
        u = np.asarray(u, dtype=float)
        out = np.zeros((self.shape[0],) + u.shape[1:])
        for j in range(self.weights.shape[1]):   # sum = 0, then sum += w_j u_j, as CSR does
            w = self.weights[:, j].reshape((-1,) + (1,) * (u.ndim - 1))
            out += w * u[self.starts + j]
        return out

    def tocsr(self):
        import scipy.sparse as sp  # slow to import: only the lifted model builds matrices

        n, k = self.weights.shape
        cols = (self.starts[:, None] + np.arange(k)[None, :]).ravel()
        return sp.csr_matrix((self.weights.ravel(), cols, np.arange(n + 1) * k),
                             shape=self.shape)


@functools.lru_cache(maxsize=16)   # the master asks for the same grid every trial
def _stencil(n_nodes: int, h: float, order: int):
    """The stencils with integer weights and their divisors: ``b = Wb u / db``, ``c = Wc u / dc``.

    Cached: callers must not modify the stencils returned (:class:`_Rows`; ``tocsr()``
    gives the sparse matrix).

    Dividing after the integer-weighted sum keeps the differences of nearby
    samples exact to rounding (weights like ``4 / (2 h)`` would not).
    """
    n = int(n_nodes) - 1
    if n < 1:
        raise ConfigurationError(f"need at least two nodes, got {n_nodes}")
    if order not in ORDERS:
        raise ConfigurationError(f"interpolation order must be 0, 1 or 2, got {order!r}")
    steps = np.arange(n)
    Sa = _Rows(steps, np.ones((n, 1)), n + 1)
    zero = _Rows(steps, np.zeros((n, 0)), n + 1)
    if order == 0:
        return Sa, (zero, 1.0), (zero, 1.0)
    if order == 1:
        return Sa, (_Rows(steps, np.tile([-1.0, 1.0], (n, 1)), n + 1), h), (zero, 1.0)
    if n < 2:
        raise ConfigurationError("quadratic interpolation needs at least 3 nodes")
    start = np.minimum(steps, n - 2)                  # the last step uses t_{N-2..N}
    wb = np.tile(np.array([-3.0, 4.0, -1.0]), (n, 1))
    wb[-1] = np.array([-1.0, 0.0, 1.0])
    wc = np.tile(np.array([1.0, -2.0, 1.0]), (n, 1))
    return Sa, (_Rows(start, wb, n + 1), 2.0 * h), (_Rows(start, wc, n + 1), h**2)


def input_stencil(n_nodes: int, h: float, order: int):
    """Sparse maps from node samples to the per-step input polynomials.

    Parameters
    ----------
    n_nodes : int
        ``N + 1``.
    h : float
    order : {0, 1, 2}
        0: hold; 1: linear to the next node; 2: the quadratic through
        ``t_i, t_{i+1}, t_{i+2}`` (the last step uses ``t_{N-2}, t_{N-1},
        t_N``).  Orders 1 and 2 pass through both nodes of each step, so the
        interpolant is continuous.

    Returns
    -------
    Sa, Sb, Sc : scipy.sparse.csr_matrix, shape (N, N+1)
        ``a = Sa u``, ``b = Sb u``, ``c = Sc u`` for steps ``0..N-1``.
    """
    Sa, (Wb, db), (Wc, dc) = _stencil(n_nodes, h, order)
    return Sa.tocsr(), (Wb.tocsr() / db).tocsr(), (Wc.tocsr() / dc).tocsr()


def input_polynomials(u, h: float, order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivatives sent with each node sample (dense view of the stencil).

    Parameters
    ----------
    u : ndarray, shape (N+1, m)
        Node samples.
    h : float
        Step size.
    order : {0, 1, 2}
        See :func:`input_stencil`.

    Returns
    -------
    du, d2u : ndarray, shape (N+1, m)
        Derivatives at the anchor nodes; the last row, at the final node
        (not used for stepping), is the last step's polynomial's derivative
        there.
    """
    u = np.asarray(u, dtype=float)
    _, (Wb, db), (Wc, dc) = _stencil(u.shape[0], h, order)
    du = np.zeros_like(u)
    d2u = np.zeros_like(u)
    du[:-1] = (Wb @ u) / db
    d2u[:-1] = (Wc @ u) / dc
    du[-1] = du[-2] + d2u[-2] * h
    d2u[-1] = d2u[-2]
    return du, d2u
