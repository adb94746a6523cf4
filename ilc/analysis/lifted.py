"""Lifted (trial-domain) models of sampled linear systems.

Over a trial of ``N`` communication steps a sampled system maps the input
sequence ``u(t_0) .. u(t_{N-1})`` (zero-order hold) to the output sequence
``y(t_1) .. y(t_N)``: the one-step shift gives a relative-degree-one output
a nonzero diagonal.  The *lifted* matrix of that map is block lower
triangular Toeplitz,

    P[i, j] = C A^(i-j) B   (i >= j),

built from the Markov parameters of the discrete model (computed from the
model, not estimated from data).  Lifted vectors are stacked time-major:
``v.reshape(N, m)[i]`` is the sample at step ``i``.

The matrix never has to be formed: :class:`BlockToeplitz` applies it (and
its transpose) by FFT convolution, :class:`FeedbackInverse` applies
``(I + P L)^-1`` for block-diagonal (time-varying) ``L`` by chunked block
forward substitution, and :func:`norm2` finds 2-norms of such operators by
Lanczos iteration.  :func:`lifted_matrix` gives the dense matrix for small
sizes and for checking.
"""

import numpy as np
import scipy.linalg as sla
from scipy.fft import irfft, next_fast_len, rfft
from scipy.linalg.lapack import dgetrs as _getrs
from scipy.sparse.linalg import LinearOperator, aslinearoperator, eigsh

from ..errors import ConfigurationError
from ..fmi.interpolation import input_stencil
from ..plant.vocabulary import Actuation
from .expm import expm_stack

__all__ = ["c2d", "shift_realization", "markov_parameters", "lifted_matrix",
           "BlockToeplitz", "BlockDiagonal", "FeedbackInverse", "LTVSystem",
           "identity", "norm2", "dense", "block_diagonal_spectral_radius",
           "polynomial_hold", "TrialModel", "StateSpaceStack",
           "lanczos_norm", "stack_norm", "expm_stack", "LinearRecurrence"]


def c2d(sys, h, method="zoh"):
    """Discretise a continuous model at the communication step ``h``.

    Thin wrapper of :func:`control.c2d` that checks ``h``.
    """
    import control  # python-control imports matplotlib: only where it is used

    h = float(h)
    if not (np.isfinite(h) and h > 0):
        raise ConfigurationError(f"step h must be a positive number, got {h!r}")
    if not control.isctime(sys, strict=True):
        raise ConfigurationError("c2d needs a continuous-time system")
    return control.c2d(sys, h, method=method)


def _abcd(sysd):
    if isinstance(sysd, (tuple, list)):
        A, B, C = (np.atleast_2d(np.asarray(X, dtype=float)) for X in sysd[:3])
        D = (np.zeros((C.shape[0], B.shape[1])) if len(sysd) < 4
             else np.atleast_2d(np.asarray(sysd[3], dtype=float)))
        return A, B, C, D
    import control  # python-control imports matplotlib: only where it is used

    if not control.isdtime(sysd, strict=True):
        raise ConfigurationError("lifted models need a discrete-time system (use c2d)")
    return (np.asarray(sysd.A, float), np.asarray(sysd.B, float),
            np.asarray(sysd.C, float), np.asarray(sysd.D, float))


def shift_realization(sysd):
    """Realisation ``(A, B, C A, C B)`` of the one-step-ahead output map.

    The output ``z_i = y(t_{i+1})`` of ``x_{i+1} = A x_i + B u_i`` is
    ``C A x_i + C B u_i``; its lifted matrix is the shift-convention ``P``.
    """
    A, B, C, D = _abcd(sysd)
    if np.any(D):
        raise ConfigurationError("the shift convention needs a strictly proper system (D = 0)")
    return A, B, C @ A, C @ B


def markov_parameters(sysd, n):
    """First ``n`` Markov parameters ``C A^k B`` (k = 0..n-1) of a discrete model.

    Parameters
    ----------
    sysd : control.StateSpace (discrete) or tuple (A, B, C[, D])
    n : int

    Returns
    -------
    ndarray, shape (n, p, m)
        ``M[k] = C A^k B``, the blocks of the shift-convention lifted matrix.
    """
    A, B, C, _ = _abcd(sysd)
    n = int(n)
    if n < 1:
        raise ConfigurationError(f"number of Markov parameters must be positive, got {n}")
    out = np.empty((n, C.shape[0], B.shape[1]))
    X = B.copy()
    for k in range(n):
        out[k] = C @ X
        X = A @ X
    return out


def _toeplitz_dense(markov):
    n, p, m = markov.shape
    P = np.zeros((n, p, n, m))
    for k in range(n):
        i = np.arange(k, n)
        P[i, :, i - k, :] = markov[k]
    return P.reshape(n * p, n * m)


def lifted_matrix(sysd, n):
    """Dense lifted matrix ``P`` (n p x n m) of a discrete model, shift convention.

    For checks and small sizes; see :class:`BlockToeplitz` for large ``n``.
    """
    return _toeplitz_dense(markov_parameters(sysd, n))


class _MatmatOperator(LinearOperator):
    """A LinearOperator defined by ``_matmat`` and ``_rmatmat`` (block products);
    vectors go through them as one-column blocks."""

    def _matvec(self, x):
        return self._matmat(np.reshape(x, (-1, 1))).ravel()

    def _rmatvec(self, x):
        return self._rmatmat(np.reshape(x, (-1, 1))).ravel()

    def _adjoint(self):
        return _Adjoint(self)


class BlockToeplitz(_MatmatOperator):
    """Block lower-triangular Toeplitz operator applied by FFT convolution.

    Parameters
    ----------
    markov : ndarray, shape (n, p, m)
        First block column ``M[0], M[1], ...`` (``P[i, j] = M[i - j]``).

    Notes
    -----
    Memory is O(n p m) and one product costs O(n log n p m); the dense
    matrix would need (n p)(n m) numbers.
    """

    def __init__(self, markov):
        markov = np.asarray(markov, dtype=float)
        if markov.ndim != 3:
            raise ConfigurationError(f"markov must have shape (n, p, m), got {markov.shape}")
        n, p, m = markov.shape
        self.markov = markov
        self.n, self.p, self.m = n, p, m
        self._nfft = next_fast_len(2 * n - 1, real=True)
        self._Mf = rfft(markov, n=self._nfft, axis=0)
        super().__init__(dtype=np.float64, shape=(n * p, n * m))

    @classmethod
    def from_system(cls, sysd, n):
        """Operator of the lifted matrix of a discrete model (shift convention)."""
        return cls(markov_parameters(sysd, n))

    def _conv(self, Mf, V, k_out):
        # V: (n, k_in, r) time-major blocks -> (n, k_out, r)
        Vf = rfft(V, n=self._nfft, axis=0)
        Yf = np.einsum("fab,fbr->far", Mf, Vf)
        return irfft(Yf, n=self._nfft, axis=0)[:self.n]

    def _matmat(self, X):
        X = np.asarray(X)
        r = X.shape[1]
        Y = self._conv(self._Mf, X.reshape(self.n, self.m, r), self.p)
        return Y.reshape(self.n * self.p, r)

    def _rmatmat(self, X):
        X = np.asarray(X)
        r = X.shape[1]
        Z = X.reshape(self.n, self.p, r)[::-1]
        Y = self._conv(np.swapaxes(self._Mf, 1, 2), Z, self.m)[::-1]
        return Y.reshape(self.n * self.m, r)


    def todense(self):
        """The dense matrix (small sizes only)."""
        return _toeplitz_dense(self.markov)


class _Adjoint(LinearOperator):
    def __init__(self, op):
        self.op = op
        super().__init__(dtype=op.dtype, shape=(op.shape[1], op.shape[0]))

    def _matmat(self, X):
        return self.op._rmatmat(X)

    def _rmatmat(self, X):
        return self.op._matmat(X)

    def _matvec(self, x):
        return self.op._rmatvec(x)

    def _rmatvec(self, x):
        return self.op._matvec(x)

    def _adjoint(self):
        return self.op


class BlockDiagonal(_MatmatOperator):
    """Block-diagonal operator ``diag(L_0, .., L_{n-1})`` (time-varying gain).

    Parameters
    ----------
    blocks : ndarray, shape (n, a, b)
    """

    def __init__(self, blocks):
        blocks = np.asarray(blocks, dtype=float)
        if blocks.ndim != 3:
            raise ConfigurationError(f"blocks must have shape (n, a, b), got {blocks.shape}")
        self.blocks = blocks
        n, a, b = blocks.shape
        self.n, self.a, self.b = n, a, b
        super().__init__(dtype=np.float64, shape=(n * a, n * b))

    def _matmat(self, X):
        r = X.shape[1]
        Y = np.einsum("nab,nbr->nar", self.blocks, np.asarray(X).reshape(self.n, self.b, r))
        return Y.reshape(self.n * self.a, r)

    def _rmatmat(self, X):
        r = X.shape[1]
        Y = np.einsum("nab,nar->nbr", self.blocks, np.asarray(X).reshape(self.n, self.a, r))
        return Y.reshape(self.n * self.b, r)


    def todense(self):
        return sla.block_diag(*self.blocks)


def identity(size):
    """Identity operator of the given size."""
    return _Identity(int(size))


class _Identity(LinearOperator):
    def __init__(self, size):
        super().__init__(dtype=np.float64, shape=(size, size))

    def _matmat(self, X):
        return np.asarray(X)

    _rmatmat = _matmat

    def _matvec(self, x):
        return np.asarray(x)

    _rmatvec = _matvec

    def _adjoint(self):
        return self


class LinearRecurrence:
    """Every state of ``y_i = A_i y_{i-1} + b_i`` (``y_{-1} = 0``) at once.

    A parallel prefix scan (Kogge-Stone): the products of ``A`` over windows
    of 1, 2, 4, ... steps are formed once, and each solve is ``log2 n``
    stacked products instead of a loop over the ``n`` steps.  The same
    products give the adjoint recursion (:meth:`backward`).

    Parameters
    ----------
    A : ndarray, shape (n, k, k) or (k, k)
        ``A_i``; one matrix for a time-invariant recursion (then ``n`` is
        needed).  ``A_0`` never acts (``y_{-1} = 0``).
    n : int, optional
        Number of steps when ``A`` is one matrix.

    Notes
    -----
    Memory is ``n log2(n) k^2`` numbers for a time-varying ``A``
    (``log2 n`` matrices when time-invariant), twice that up to
    :attr:`ADJOINT_COPY_BYTES` (a contiguous copy for :meth:`backward`).
    """

    #: below this size of the products the adjoint scan gets its own contiguous copy
    ADJOINT_COPY_BYTES = 64 * 2**20

    def __init__(self, A, n=None):
        A = np.asarray(A, dtype=float)
        if A.ndim == 2:
            if n is None:
                raise ConfigurationError("n is needed when A is a single matrix")
            A = A[None]
            self.n = int(n)
        elif A.ndim == 3:
            self.n = A.shape[0]
        else:
            raise ConfigurationError(f"A must be (n, k, k) or (k, k), got shape {A.shape}")
        if A.shape[1] != A.shape[2]:
            raise ConfigurationError(f"A must hold square matrices, got shape {A.shape}")
        self.k = A.shape[1]
        self.time_invariant = A.shape[0] == 1
        # levels[l][j - d] = A_j A_{j-1} .. A_{j-d+1} (d = 2^l), for j = d..n-1
        levels = []
        d = 1
        P = A if self.time_invariant else A[1:]
        while d < self.n:
            levels.append(P)
            P = P @ P if self.time_invariant else P[d:] @ P[:-d]
            d *= 2
        # time along the last axis: the stacked products then run over contiguous rows
        if self.time_invariant:
            self.levels = [L[0] for L in levels]
            self._adjoint_levels = [L[0].T for L in levels]
        else:
            self.levels = [np.ascontiguousarray(np.moveaxis(L, 0, -1)) for L in levels]
            # the adjoint's products are the same, transposed and reversed in time:
            # contiguous copies are faster to scan, views keep long trials' memory
            views = [np.swapaxes(L[..., ::-1], 0, 1) for L in self.levels]
            small = sum(L.nbytes for L in self.levels) <= self.ADJOINT_COPY_BYTES
            self._adjoint_levels = [np.ascontiguousarray(V) for V in views] if small else views

    def _scan(self, levels, b, time_last):
        b = np.asarray(b, dtype=float)
        shape = (self.k, self.n) if time_last else (self.n, self.k)
        vector = b.ndim == 2
        if b.ndim not in (2, 3) or (b.shape[:2] if not time_last else
                                    (b.shape[0], b.shape[-1])) != shape:
            what = f"({self.k}[, r], {self.n})" if time_last else f"({self.n}, {self.k}[, r])"
            raise ConfigurationError(f"b must have shape {what}, got {b.shape}")
        if time_last:
            y = np.array(b[:, None] if vector else b, order="C")
        else:
            y = np.ascontiguousarray(np.moveaxis(b[:, :, None] if vector else b, 0, -1))
        r = y.shape[1]
        d = 1
        for P in levels:
            if self.time_invariant:
                y[:, :, d:] += (P @ y[:, :, :-d].reshape(self.k, -1)).reshape(self.k, r, -1)
            elif r == 1:
                y[:, 0, d:] += np.einsum("ijn,jn->in", P, y[:, 0, :-d])
            else:
                y[:, :, d:] += np.einsum("ijn,jrn->irn", P, y[:, :, :-d])
            d *= 2
        out = y if time_last else np.moveaxis(y, -1, 0)
        if vector:
            return out[:, 0] if time_last else out[:, :, 0]
        return out

    def forward(self, b, time_last=False):
        """``y_i = A_i y_{i-1} + b_i``, ``y_{-1} = 0``, for ``i = 0..n-1``.

        Parameters
        ----------
        b : ndarray, shape (n, k) or (n, k, r)
        time_last : bool, optional
            ``b`` (and the result) are shaped (k, n) or (k, r, n) instead.

        Returns
        -------
        ndarray, shape of ``b``
        """
        return self._scan(self.levels, b, time_last)

    def backward(self, b, time_last=False):
        """The adjoint recursion ``mu_i = A_{i+1}^T mu_{i+1} + b_i``, ``mu_{n-1} = b_{n-1}``.

        Parameters
        ----------
        b : ndarray, shape (n, k) or (n, k, r)
        time_last : bool, optional
            As in :meth:`forward`.

        Returns
        -------
        ndarray, shape of ``b``
        """
        b = np.asarray(b)
        if time_last:
            return self._scan(self._adjoint_levels, b[..., ::-1], True)[..., ::-1]
        return self._scan(self._adjoint_levels, b[::-1], False)[::-1]


class FeedbackInverse(_MatmatOperator):
    """``(I + P L)^-1`` by chunked block forward substitution.

    ``P`` is the shift-convention lifted matrix of a discrete model and
    ``L = diag(L_0, .., L_{n-1})`` a (time-varying) gain from outputs to
    inputs.  ``I + P L`` is block lower triangular; each chunk of ``b``
    steps is solved densely (LU) and the earlier chunks enter through the
    model's state, so one product costs O(n b p^2) and no n x n matrix is
    formed.  This is the lifted map of the current-cycle law
    ``e_{k+1} = (I + P L)^-1 e_k``.

    Parameters
    ----------
    sysd : control.StateSpace (discrete) or tuple (A, B, C)
    gains : ndarray, shape (n, m, p) or (m, p)
        ``L_i``; a single matrix is used at every step.
    n : int, optional
        Number of steps (needed when ``gains`` is a single matrix).
    chunk : int, optional
        Block size ``b`` of the substitution.
    """

    def __init__(self, sysd, gains, n=None, chunk=64):
        A, B, Cs, Ds = shift_realization(sysd)
        gains = np.asarray(gains, dtype=float)
        if gains.ndim == 2:
            if n is None:
                raise ConfigurationError("n is needed when gains is a single matrix")
            gains = np.broadcast_to(gains, (int(n),) + gains.shape)
        n, m, p = gains.shape
        if (m, p) != (B.shape[1], Cs.shape[0]):
            raise ConfigurationError(f"gains must be (n, {B.shape[1]}, {Cs.shape[0]}) for this "
                             f"model, got {gains.shape}")
        b = max(1, min(int(chunk), n))
        nc = -(-n // b)
        pad = nc * b - n
        if pad:
            gains = np.concatenate([gains, np.zeros((pad, m, p))])
        self.n, self.p, self.m, self.b, self.nc = n, p, m, b, nc
        nx = A.shape[0]
        # chunk matrices: O (b p x nx), R (nx x b m), Pb (b p x b m), Ab = A^b
        Obs = np.empty((b, p, nx))
        R = np.empty((nx, b, m))
        X = np.eye(nx)
        for k in range(b):
            Obs[k] = Cs @ X
            X = A @ X
        self._Ab = X
        Y = B.copy()
        for k in range(b - 1, -1, -1):
            R[:, k] = Y
            Y = A @ Y
        mk = np.empty((b, p, m))
        mk[0] = Ds
        if b > 1:
            mk[1:] = _shifted_markov(A, B, Cs, b)
        self._O = Obs.reshape(b * p, nx)
        self._R = R.reshape(nx, b * m)
        Pb = _toeplitz_dense(mk)
        self._L = gains.reshape(nc, b, m, p)
        # I + Pb diag(L_c) for every chunk at once: column block k of Pb times L_k
        M = np.einsum("ikm,ckmp->cikp", Pb.reshape(b * p, b, m), self._L)
        M = M.reshape(nc, b * p, b * p)
        M[:, np.arange(b * p), np.arange(b * p)] += 1.0
        self._lu = [sla.lu_factor(Mc, check_finite=False) for Mc in M]
        super().__init__(dtype=np.float64, shape=(n * p, n * p))

    def _pad(self, X, width):
        r = X.shape[1]
        out = np.zeros((self.nc * self.b * width, r))
        out[:X.shape[0]] = X
        return out.reshape(self.nc, self.b * width, r)

    def _matmat(self, E):
        E = self._pad(np.asarray(E, dtype=float), self.p)
        r = E.shape[2]
        W = np.empty_like(E)
        x = np.zeros((self._Ab.shape[0], r))
        for c in range(self.nc):
            lu, piv = self._lu[c]
            W[c] = _getrs(lu, piv, E[c] - self._O @ x)[0]
            V = np.einsum("kmp,kpr->kmr", self._L[c], W[c].reshape(self.b, self.p, r))
            x = self._Ab @ x + self._R @ V.reshape(self.b * self.m, r)
        return W.reshape(-1, r)[:self.n * self.p]

    def _rmatmat(self, F):
        F = self._pad(np.asarray(F, dtype=float), self.p)
        r = F.shape[2]
        Z = np.empty_like(F)
        mu = np.zeros((self._Ab.shape[0], r))
        for c in range(self.nc - 1, -1, -1):
            g = (self._R.T @ mu).reshape(self.b, self.m, r)
            rhs = F[c] - np.einsum("kmp,kmr->kpr", self._L[c], g).reshape(self.b * self.p, r)
            lu, piv = self._lu[c]
            Z[c] = _getrs(lu, piv, rhs, trans=1)[0]
            mu = self._Ab.T @ mu + self._O.T @ Z[c]
        return Z.reshape(-1, r)[:self.n * self.p]


def _shifted_markov(A, B, Cs, b):
    """``Cs A^(k-1) B`` for k = 1..b-1 (blocks below the diagonal)."""
    out = np.empty((b - 1, Cs.shape[0], B.shape[1]))
    X = B.copy()
    for k in range(b - 1):
        out[k] = Cs @ X
        X = A @ X
    return out


class LTVSystem(_MatmatOperator):
    """Lifted operator of a time-varying discrete model (shift convention).

    ``x_{i+1} = A_i x_i + B_i u_i``, ``z_i = C_{i+1} x_{i+1}`` with
    ``x_0 = 0``: maps ``u_0..u_{n-1}`` to ``y(t_1)..y(t_n)``.

    Parameters
    ----------
    A : ndarray, shape (n, nx, nx)
    B : ndarray, shape (n, nx, m)
    C : ndarray, shape (n, p, nx) or (p, nx)
        Output matrix at ``t_1 .. t_n``.
    """

    def __init__(self, A, B, C):
        A, B, C = (np.asarray(X, dtype=float) for X in (A, B, C))
        n = A.shape[0]
        if C.ndim == 2:
            C = np.broadcast_to(C, (n,) + C.shape)
        if A.ndim != 3 or B.shape[:2] != (n, A.shape[1]) or C.shape[0] != n:
            raise ConfigurationError("A, B, C must be stacks (n, nx, nx), (n, nx, m), (n, p, nx)")
        self.A, self.B, self.C = A, B, C
        self.n, self.p, self.m = n, C.shape[1], B.shape[2]
        self._states = LinearRecurrence(A)
        super().__init__(dtype=np.float64, shape=(n * self.p, n * self.m))

    def _matmat(self, U):
        r = U.shape[1]
        U = np.asarray(U, dtype=float).reshape(self.n, self.m, r)
        x = self._states.forward(self.B @ U)            # x(t_1..t_n)
        return (self.C @ x).reshape(-1, r)

    def _rmatmat(self, Z):
        r = Z.shape[1]
        Z = np.asarray(Z, dtype=float).reshape(self.n, self.p, r)
        lam = self._states.backward(np.swapaxes(self.C, 1, 2) @ Z)
        return (np.swapaxes(self.B, 1, 2) @ lam).reshape(-1, r)


def dense(op):
    """Dense matrix of a linear operator (small sizes only)."""
    if hasattr(op, "todense") and not isinstance(op, np.ndarray):
        try:
            return np.asarray(op.todense())
        except (TypeError, NotImplementedError):
            pass
    if isinstance(op, np.ndarray):
        return op
    return np.asarray(op @ np.eye(op.shape[1]))


def norm2(op, tol=1e-10, ncv=None, maxiter=None):
    """Largest singular value of a matrix or linear operator.

    Dense arrays (and operators with at most 400 columns) use the SVD;
    larger operators use Lanczos (:func:`scipy.sparse.linalg.eigsh`) on
    the smaller of ``op^T op`` and ``op op^T``.

    Parameters
    ----------
    op : ndarray or LinearOperator
    tol : float
        Relative residual tolerance of the Lanczos iteration; the
        eigenvalue error is at most ``tol`` relative, so the norm's is at
        most ``tol / 2``.

    Returns
    -------
    float
    """
    if isinstance(op, np.ndarray):
        return float(np.linalg.norm(op, 2)) if op.size else 0.0
    op = aslinearoperator(op)
    rows, cols = op.shape
    if min(rows, cols) <= 400:
        return float(np.linalg.norm(dense(op), 2))
    if cols <= rows:
        gram = LinearOperator((cols, cols), matvec=lambda v: op.rmatvec(op.matvec(v)),
                              matmat=lambda V: op.rmatmat(op.matmat(V)), dtype=np.float64)
        size = cols
    else:
        gram = LinearOperator((rows, rows), matvec=lambda v: op.matvec(op.rmatvec(v)),
                              matmat=lambda V: op.matmat(op.rmatmat(V)), dtype=np.float64)
        size = rows
    v0 = np.random.default_rng(0).standard_normal(size)
    lam = eigsh(gram, k=1, which="LA", tol=tol, v0=v0, ncv=ncv or min(size, 40),
                maxiter=maxiter, return_eigenvectors=False)
    return float(np.sqrt(max(lam[0], 0.0)))


def block_diagonal_spectral_radius(blocks):
    """Spectral radius of a block lower-triangular matrix from its diagonal blocks.

    Parameters
    ----------
    blocks : ndarray, shape (n, q, q)

    Returns
    -------
    float
        ``max_i rho(blocks[i])`` (the eigenvalues of a block triangular
        matrix are those of its diagonal blocks).
    """
    blocks = np.asarray(blocks, dtype=float)
    return float(np.max(np.abs(np.linalg.eigvals(blocks)))) if blocks.size else 0.0


# ---------------------------------------------------------------- trial models
def polynomial_hold(A, B, h):
    """Exact discretisation of ``x' = A x + B u`` with a quadratic input on a step.

    ``A`` may be a stack (k, n, n) (then ``Phi``, ``Gamma`` are stacks).

    Returns
    -------
    Phi : ndarray (n, n)
    Gamma : ndarray (n, 3 m)
        ``x(h) = Phi x(0) + Gamma [a; b; c]`` for ``u(s) = a + b s + c s^2/2``.
    """
    A = np.asarray(A, dtype=float)
    n, m = B.shape
    M = np.zeros(A.shape[:-2] + (n + 3 * m, n + 3 * m))
    M[..., :n, :n] = A
    M[..., :n, n:n + m] = B
    M[..., n:n + m, n + m:n + 2 * m] = np.eye(m)
    M[..., n + m:n + 2 * m, n + 2 * m:] = np.eye(m)
    E = expm_stack(M * h)
    return E[..., :n, :n], E[..., :n, n:]


def _retime(m, tau):
    """Coefficients on a sub-step starting at ``tau`` from those of the step."""
    T = np.eye(3 * m)
    eye = np.eye(m)
    T[:m, m:2 * m] = tau * eye
    T[:m, 2 * m:] = 0.5 * tau**2 * eye
    T[m:2 * m, 2 * m:] = tau * eye
    return T


class TrialModel:
    """Linear model of one trial as the master runs it.

    Maps the feedforward node samples ``u_ff(t_0..t_N)`` (actuated channels)
    to the outputs ``y(t_1..t_N)`` (the four states), for the upright
    linearisation with the trial's current-cycle feedback and the master's
    input interpolation.  Lifted vectors are time-major.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous model with states ``[theta1, theta2, omega1, omega2]``
        and the actuated torques as inputs (e.g.
        :func:`ilc.plant.upright_model`).
    h : float
        Communication step.
    n_steps : int
        ``N``.
    feedback : ilc.laws.Gain, optional
        Current-cycle feedback ``tau = u_ff + exp(n t) K (x_ref - x)``.
    placement : {"fmu", "master"}
        ``"fmu"``: continuous (ClosedLoop FMU); ``"master"``: sampled at the
        nodes and held over each step.
    interpolation : {0, 1, 2}
        Order of the input polynomial (0 = zero-order hold).
    actuation : Actuation or str, optional
        Which torques are the model's inputs (default: ``FULL`` for two
        inputs, ``MOTOR`` for one).
    substeps : int
        Sub-steps per step for the continuous exponential gain, frozen at
        each sub-step's end (exact in the stiff limit, where the fast
        velocity loop is in quasi-steady state: the error is first order in
        the sub-step, a few 1e-6 relative for the paper's gains at h = 1 ms
        with the default 8).

    Attributes
    ----------
    G : LinearOperator
        The lifted map, shape ``(4 N, m (N + 1))``.
    time_invariant : bool
    """

    def __init__(self, sys, h, n_steps, feedback=None, placement="fmu", interpolation=0,
                 actuation=None, substeps=8):
        A = np.asarray(sys.A, dtype=float)
        B = np.asarray(sys.B, dtype=float)
        if A.shape != (4, 4):
            raise ConfigurationError(f"the trial model needs the 4-state pendulum model, "
                                     f"got A {A.shape}")
        m = B.shape[1]
        act = (Actuation.FULL if m == 2 else Actuation.MOTOR) if actuation is None \
            else Actuation.parse(actuation)
        if len(act.channels) != m:
            raise ConfigurationError(f"the {act.value} reading has {len(act.channels)} inputs, "
                                     f"the model {m}")
        if placement not in ("fmu", "master"):
            raise ConfigurationError(f"placement must be 'fmu' or 'master', got {placement!r}")
        if interpolation not in (0, 1, 2):
            raise ConfigurationError(f"interpolation must be 0, 1 or 2, got {interpolation!r}")
        h = float(h)
        n = int(n_steps)
        if not (h > 0 and n >= 2):
            raise ConfigurationError(f"need h > 0 and at least 2 steps, got h={h}, N={n}")
        self.h, self.n, self.m = h, n, m
        self.sys, self.substeps = sys, int(substeps)
        self.t = np.arange(n + 1) * h
        self.actuation = act
        self.channels = list(act.channels)
        self.feedback, self.placement, self.interpolation = feedback, placement, interpolation
        K = None
        rate = 0.0
        if feedback is not None:
            if np.any(getattr(feedback, "K_prev", 0.0)):
                # its state would be missing here: the model would not be the loop that runs
                raise ConfigurationError("the trial model has no state for the feedback's "
                                         "previous-output gain K_prev: use the hardware "
                                         "laws' SampledDelayedModel")
            K = act.restrict(feedback.K)
            rate = float(feedback.rate)
        self.time_invariant = K is None or rate == 0.0
        if K is None:
            Phi, Gam = polynomial_hold(A, B, h)
            steps = [(Phi, Gam)]
        elif placement == "master":
            Phi, Gam = polynomial_hold(A, B, h)
            lam = np.exp(rate * self.t[:-1])
            steps = [(Phi - w * Gam[:, :m] @ K, Gam) for w in
                     (lam[:1] if self.time_invariant else lam)]
        elif self.time_invariant:
            steps = [polynomial_hold(A - B @ K, B, h)]
        else:
            steps = self._ltv_steps(A, B, K, rate, self.t[:-1], h, substeps)
        if interpolation == 0:
            steps = [(P, G[:, :m]) for P, G in steps]
        self._steps = steps
        if self.time_invariant:
            Phi, Gam = steps[0]
            self.core = BlockToeplitz(markov_parameters((Phi, Gam, np.eye(4)), n))
        else:
            self.core = LTVSystem(np.array([s[0] for s in steps]),
                                  np.array([s[1] for s in steps]), np.eye(4))
        Sa, Sb, Sc = input_stencil(n + 1, h, interpolation)
        self._S = [Sa] if interpolation == 0 else [Sa, Sb, Sc]
        self.G = LinearOperator((4 * n, m * (n + 1)), matvec=self._gv, rmatvec=self._grv,
                                matmat=self._gmm, rmatmat=self._grmm, dtype=np.float64)

    @staticmethod
    def _ltv_steps(A, B, K, rate, t0, h, substeps):
        m = B.shape[1]
        dt = h / substeps
        Phi = np.broadcast_to(np.eye(4), (t0.size, 4, 4))
        Gam = np.zeros((t0.size, 4, 3 * m))
        for j in range(substeps):
            lam = np.exp(rate * (t0 + (j + 1) * dt))
            P, G = polynomial_hold(A[None] - lam[:, None, None] * (B @ K)[None], B, dt)
            Phi = P @ Phi
            Gam = P @ Gam + G @ _retime(m, j * dt)
        return list(zip(Phi, Gam, strict=True))

    # U: (n+1)*m x r  ->  W: n*(k m) x r
    def _stack(self, U):
        r = U.shape[1]
        U = np.asarray(U).reshape(self.n + 1, self.m * r)
        parts = [(S @ U).reshape(self.n, self.m, r) for S in self._S]
        return np.concatenate(parts, axis=1).reshape(-1, r)

    def _unstack(self, W):
        r = W.shape[1]
        k = len(self._S)
        W = np.asarray(W).reshape(self.n, k, self.m * r)
        U = sum(S.T @ W[:, j] for j, S in enumerate(self._S))
        return np.asarray(U).reshape(-1, r)

    def _gmm(self, U):
        return self.core.matmat(self._stack(np.asarray(U, dtype=float)))

    def _grmm(self, Y):
        return self._unstack(self.core.rmatmat(np.asarray(Y, dtype=float)))

    def _gv(self, u):
        return self._gmm(np.reshape(u, (-1, 1))).ravel()

    def _grv(self, y):
        return self._grmm(np.reshape(y, (-1, 1))).ravel()

    def simulate(self, u_ff):
        """Outputs ``y(t_1..t_N)`` (shape (N, 4)) for feedforward ``u_ff`` (N+1, m), x0 = 0."""
        u = np.asarray(u_ff, dtype=float)
        if u.shape != (self.n + 1, self.m):
            raise ConfigurationError(f"u_ff must have shape ({self.n + 1}, {self.m}), "
                                     f"got {u.shape}")
        return self.G.matvec(u.ravel()).reshape(self.n, 4)

    def dense(self):
        """Dense lifted matrix (small ``N`` only)."""
        return np.asarray(self.G.matmat(np.eye(self.G.shape[1])))


# ------------------------------------------------- exact finite-horizon norms
class StateSpaceStack:
    """A causal lifted operator given by a (time-varying) realisation.

    ``x_{k+1} = A_k x_k + B_k w_k``, ``z_k = C_k x_k + D_k w_k``,
    ``k = 0..N-1``, ``x_0 = 0``.  Each of ``A, B, C, D`` is one matrix
    (time-invariant) or a stack of ``N``.
    """

    def __init__(self, A, B, C, D, n):
        if n is None:
            raise ConfigurationError("the number of steps n is needed for time-invariant matrices")
        self.n = int(n)
        mats = []
        for name, X in (("A", A), ("B", B), ("C", C), ("D", D)):
            X = np.asarray(X, dtype=float)
            if X.ndim == 2:
                X = X[None]
            elif X.ndim != 3 or X.shape[0] != self.n:
                raise ConfigurationError(f"{name} must be one matrix or a stack of {self.n}")
            mats.append(X)
        self.A, self.B, self.C, self.D = mats

    def at(self, k):
        return tuple(X[k if X.shape[0] > 1 else 0] for X in (self.A, self.B, self.C, self.D))

    @classmethod
    def shift(cls, sysd, n):
        """The shift-convention lifted ``P`` of a discrete model."""
        A, B, Cs, Ds = shift_realization(sysd)
        return cls(A, B, Cs, Ds, n)

    @classmethod
    def previous_cycle(cls, sysd, gains, n=None):
        """``I - P L`` for block-diagonal ``L`` (gains: (n, m, p), or (m, p) and ``n``)."""
        A, B, Cs, Ds = shift_realization(sysd)
        L = np.asarray(gains, dtype=float)
        p = Cs.shape[0]
        BL = np.einsum("xm,...mp->...xp", B, L)
        DL = np.eye(p) - np.einsum("pm,...mq->...pq", Ds, L)
        n = L.shape[0] if L.ndim == 3 else n
        return cls(A, BL, -Cs, DL, n)

    @classmethod
    def current_cycle(cls, sysd, gains, n=None):
        """``(I + P L)^-1`` for block-diagonal ``L`` (gains as :meth:`previous_cycle`)."""
        A, B, Cs, Ds = shift_realization(sysd)
        L = np.asarray(gains, dtype=float)
        p = Cs.shape[0]
        M = np.linalg.inv(np.eye(p) + np.einsum("pm,...mq->...pq", Ds, L))
        BLM = np.einsum("xm,...mp,...pq->...xq", B, L, M)
        n = L.shape[0] if L.ndim == 3 else n
        return cls(A - np.einsum("...xq,qy->...xy", BLM, Cs), BLM,
                   -np.einsum("...pq,qy->...py", M, Cs), M, n)

    def bounded(self, gamma):
        """Whether ``||T|| < gamma`` (finite-horizon bounded-real Riccati test)."""
        return bool(self.bounded_many([gamma])[0])

    def bounded_many(self, gammas):
        """:meth:`bounded` for several ``gamma`` at once (one backward sweep).

        The cost-to-go ``X_k`` of ``max sum |z|^2 - gamma^2 |w|^2`` obeys
        ``X_k = A'X A + C'C + S R^-1 S'`` with ``R = gamma^2 I - D'D - B'X B``
        and ``S = A'X B + C'D`` (``X = X_{k+1}``, ``X_N = 0``); the norm is
        below ``gamma`` iff every ``R_k`` is positive definite.
        """
        g2 = np.asarray(gammas, dtype=float).ravel() ** 2
        ng = g2.size
        nx, m = self.B.shape[1:]
        if m > 2:
            return self._bounded_many_general(g2)
        # One product pair per step: with AB = [A B] and the constant
        # K = [[C'C, C'D], [D'C, D'D - g^2 I]],
        #   Z = AB' X AB + K = [[Q, S], [S', -R]],
        # Q = A'XA + C'C, and X_k = Q + S R^-1 S' (R of order m <= 2 by its
        # adjugate).  Batched over the gammas, stacked over time for LTV.
        AB = np.concatenate([np.broadcast_to(self.A, (max(self.A.shape[0], self.B.shape[0]),)
                                             + self.A.shape[1:]),
                             np.broadcast_to(self.B, (max(self.A.shape[0], self.B.shape[0]),)
                                             + self.B.shape[1:])], axis=2)
        CD = np.concatenate([np.broadcast_to(self.C, (max(self.C.shape[0], self.D.shape[0]),)
                                             + self.C.shape[1:]),
                             np.broadcast_to(self.D, (max(self.C.shape[0], self.D.shape[0]),)
                                             + self.D.shape[1:])], axis=2)
        ABt = np.ascontiguousarray(np.swapaxes(AB, 1, 2))
        AB = np.ascontiguousarray(AB)
        K = np.einsum("kpa,kpb->kab", CD, CD)
        G2 = np.zeros((ng, nx + m, nx + m))
        G2[:, np.arange(nx, nx + m), np.arange(nx, nx + m)] = g2[:, None]
        lti_ab, lti_k = AB.shape[0] == 1, K.shape[0] == 1
        Kg = K[0] - G2 if lti_k else None
        N = self.n
        na = np.empty((N, ng))
        det = np.empty((N, ng))
        J = np.array([[1.0, -1.0], [-1.0, 1.0]])
        X = np.zeros((ng, nx, nx))
        ok = np.ones(ng, dtype=bool)
        # buffers and their views made once: the loop's cost is numpy's per-call
        # overhead on these small stacks, not arithmetic
        XA = np.empty((ng, nx, nx + m))
        Z = np.empty((ng, nx + m, nx + m))
        Nm, S, St, Z11 = Z[:, nx:, nx:], Z[:, :nx, nx:], Z[:, nx:, :nx], Z[:, :nx, :nx]   # Nm = -R
        SR = np.empty((ng, nx, m))
        SRS = np.empty((ng, nx, nx))
        piv = np.empty((ng, 1, 1))
        if m == 2:
            a_, b_, d_ = Nm[:, 0, 0], Nm[:, 0, 1], Nm[:, 1, 1]
            adj = np.empty((ng, 2, 2))
            Nm_rev = Nm[:, ::-1, ::-1]
            bb = np.empty(ng)
        with np.errstate(all="ignore"):
            for k in range(N - 1, -1, -1):
                ia = 0 if lti_ab else k
                np.matmul(X, AB[ia], out=XA)
                np.matmul(ABt[ia], XA, out=Z)
                if lti_k:
                    Z += Kg
                else:
                    Z += K[k]
                    Z -= G2
                if m == 1:
                    na[k] = Nm[:, 0, 0]
                    det[k] = 1.0
                    piv[:, 0, 0] = Nm[:, 0, 0]
                    np.matmul(S, St, out=SRS)
                else:
                    na[k] = a_
                    dk = det[k]
                    np.multiply(a_, d_, out=dk)
                    np.multiply(b_, b_, out=bb)
                    dk -= bb
                    np.multiply(Nm_rev, J, out=adj)      # adj(-R); R^-1 = -adj / det
                    np.matmul(S, adj, out=SR)
                    np.matmul(SR, St, out=SRS)
                    piv[:, 0, 0] = dk
                SRS /= piv
                X = Z11 - SRS
                if k % 128 == 0:
                    ok = np.all((na[k:] < 0) & (det[k:] > 0), axis=0)
                    if not ok.any():
                        return ok
        return ok

    def _bounded_many_general(self, g2):
        ng = g2.size
        nx = self.A.shape[1]
        X = np.zeros((ng, nx, nx))
        ok = np.ones(ng, dtype=bool)
        lti = all(M.shape[0] == 1 for M in (self.A, self.B, self.C, self.D))
        with np.errstate(all="ignore"):
            for k in range(self.n - 1, -1, -1):
                if k == self.n - 1 or not lti:
                    A, B, C, D = self.at(k)
                    m = B.shape[1]
                    base = g2[:, None, None] * np.eye(m) - D.T @ D
                    CtC, CtD, At = C.T @ C, C.T @ D, A.T
                XB = X @ B
                R = base - B.T @ XB
                S = At @ XB + CtD
                ok &= np.all(np.linalg.eigvalsh(R) > 0, axis=1)
                R[~ok] = np.eye(m)
                Ri = np.linalg.inv(R)
                if not ok.any():
                    return ok
                X = At @ X @ A + CtC + S @ Ri @ np.swapaxes(S, 1, 2)
                X[~ok] = 0.0     # failed values: keep the recursion finite
        return ok

    def operator(self):
        """The operator as a :class:`LTVSystem`-like LinearOperator (matvec by recursion)."""
        return _StackOperator(self)


class _StackOperator(_MatmatOperator):
    def __init__(self, stack):
        self.s = stack
        self._recurrence = None
        p, m = stack.D.shape[1:]
        super().__init__(dtype=np.float64, shape=(stack.n * p, stack.n * m))

    def _states(self):
        if self._recurrence is None:
            A = self.s.A
            self._recurrence = LinearRecurrence(A[0] if A.shape[0] == 1 else A, self.s.n)
        return self._recurrence

    def _matmat(self, W):
        s = self.s
        r = W.shape[1]
        p, m = s.D.shape[1:]
        W = np.asarray(W, dtype=float).reshape(s.n, m, r)
        # x_{k+1} = A_k x_k + B_k w_k, x_0 = 0: x_1..x_n by the scan
        x = np.zeros((s.n, s.A.shape[1], r))
        x[1:] = self._states().forward(s.B @ W)[:-1]
        return (s.C @ x + s.D @ W).reshape(-1, r)

    def _rmatmat(self, Z):
        s = self.s
        r = Z.shape[1]
        p, m = s.D.shape[1:]
        Z = np.asarray(Z, dtype=float).reshape(s.n, p, r)
        # lam_k = A_k^T lam_{k+1} + C_k^T z_k (lam_n = 0) and w_k = B_k^T lam_{k+1} + D_k^T z_k
        c = np.swapaxes(s.C, 1, 2) @ Z
        b = np.zeros((s.n,) + c.shape[1:])
        b[:-1] = c[1:]
        lam_next = self._states().backward(b)      # lam_{k+1}, k = 0..n-1
        return (np.swapaxes(s.B, 1, 2) @ lam_next + np.swapaxes(s.D, 1, 2) @ Z).reshape(-1, r)


def lanczos_norm(op, steps=30, seed=0):
    """Lower bound on ``||op||`` from ``steps`` Lanczos steps on ``op^T op``.

    An operator whose products overflow (an unstable lifted loop over a long
    trial) has no finite bound: the result is ``inf``.
    """
    op = aslinearoperator(op)
    size = op.shape[1]
    steps = min(steps, size)
    # the basis in place (no copy per step); the products by einsum: these thin
    # ones only pay for waking BLAS threads (OpenBLAS threads dot products of
    # more than 1e4 numbers)
    Q = np.empty((steps + 1, size))
    q = np.random.default_rng(seed).standard_normal(size)
    Q[0] = q / np.sqrt(np.einsum("i,i", q, q))
    alpha, beta = [], []
    theta = 0.0
    for j in range(steps):
        with np.errstate(all="ignore"):
            w = op.rmatvec(op.matvec(Q[j]))
        if not np.all(np.isfinite(w)):
            return float("inf")
        alpha.append(float(np.einsum("i,i", Q[j], w)))
        Qm = Q[:j + 1]
        for _ in range(2):
            w = w - np.einsum("ij,i->j", Qm, np.einsum("ij,j->i", Qm, w))
        b = float(np.sqrt(np.einsum("i,i", w, w)))
        T = np.diag(alpha) + np.diag(beta, 1) + np.diag(beta, -1)
        theta = float(np.linalg.eigvalsh(T)[-1])
        if b <= 1e-14 * max(theta, 1e-300):
            break
        beta.append(b)
        Q[j + 1] = w / b
    return float(np.sqrt(max(theta, 0.0)))


def stack_norm(stack, op=None, rtol=1e-8, lanczos_steps=30, npoints=48):
    """Exact 2-norm of a causal lifted operator (:class:`StateSpaceStack`).

    A Lanczos lower bound brackets the norm; the finite-horizon
    bounded-real Riccati test (:meth:`StateSpaceStack.bounded`) bisects it
    to ``rtol``.  O(N n^3) per test, no N x N matrix: this is what handles
    the clustered top of a Toeplitz spectrum, where plain Lanczos needs
    about N iterations.

    Parameters
    ----------
    stack : StateSpaceStack
    op : LinearOperator, optional
        A fast operator for the same map (for the Lanczos bracket); the
        recursion :meth:`StateSpaceStack.operator` otherwise.
    rtol : float
        Relative width of the final bracket; the upper end is returned.
    lanczos_steps : int
        Lanczos steps for the first estimate (it only places the first grid).
    npoints : int
        Test values per Riccati sweep (all tested in one backward pass).

    Returns
    -------
    float
    """
    op = stack.operator() if op is None else op
    theta = lanczos_norm(op, lanczos_steps)
    d = max(float(np.linalg.norm(D, 2)) for D in stack.D)
    theta = max(theta, d, 1e-300)
    # Every test below is the exact Riccati test; the Lanczos value only places
    # the first grid: its own point (slightly lowered for round-off, normally
    # a lower bound, which the test confirms), then offsets growing
    # geometrically from rtol / 2 to 2e-3 -- one sweep when Lanczos has
    # converged, a bracket a few 1e-5 wide otherwise.
    lo = hi = None        # verified: ||T|| >= lo, ||T|| < hi
    base = theta * (1.0 - 1e-12)
    grid = base * (1.0 + np.concatenate([[0.0], np.geomspace(0.5 * rtol, 2e-3, npoints - 1)]))
    while True:
        ok = stack.bounded_many(grid)
        if not ok.any():
            lo = float(grid[-1])
            if hi is None:
                grid = np.geomspace(lo, 4.0 * lo, npoints + 1)[1:]
                continue
        else:
            i = int(np.argmax(ok))
            hi = float(grid[i])
            if i > 0:
                lo = float(grid[i - 1])
            elif lo is None:         # even the first point bounds the norm: step down
                grid = np.geomspace(hi * (1.0 - 2e-3), hi, npoints + 1)[:-1]
                continue
        if hi - lo <= max(rtol, 8 * np.finfo(float).eps) * hi:
            return hi
        grid = np.geomspace(lo, hi, npoints + 2)[1:-1]
