"""Matrix exponentials of stacks of small matrices, in numpy alone.

Its own module so that the sampled-loop checks (:mod:`ilc.analysis.sampled`)
discretise without importing scipy, which :mod:`ilc.analysis.lifted` needs.
"""

import numpy as np

__all__ = ["expm_stack"]

_PADE13 = (64764752532480000., 32382376266240000., 7771770303897600., 1187353796428800.,
           129060195264000., 10559470521600., 670442572800., 33522128640., 1323241920.,
           40840800., 960960., 16380., 182., 1.)


def expm_stack(M):
    """Matrix exponentials of a stack of small matrices (Pade 13, scaling and squaring).

    One common scaling for the whole stack and numpy's stacked products:
    much faster than a loop of :func:`scipy.linalg.expm` calls for
    thousands of 10 x 10 matrices (a stack of one does not wake OpenBLAS's
    threads as scipy's products of small matrices do).  One matrix (2-D)
    goes to :func:`scipy.linalg.expm`.
    """
    M = np.asarray(M, dtype=float)
    if M.ndim == 2:
        import scipy.linalg as sla  # slow to import: only for a single matrix

        return sla.expm(M)
    nrm = float(np.max(np.sum(np.abs(M), axis=-2))) if M.size else 0.0
    s = max(0, int(np.ceil(np.log2(nrm / 5.371920351148152)))) if nrm > 0 else 0
    X = M / 2.0 ** s
    eye = np.eye(M.shape[-1])
    b = _PADE13
    X2 = X @ X
    X4 = X2 @ X2
    X6 = X4 @ X2
    U = X @ (X6 @ (b[13] * X6 + b[11] * X4 + b[9] * X2) + b[7] * X6 + b[5] * X4
             + b[3] * X2 + b[1] * eye)
    V = X6 @ (b[12] * X6 + b[10] * X4 + b[8] * X2) + b[6] * X6 + b[4] * X4 + b[2] * X2 \
        + b[0] * eye
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E
