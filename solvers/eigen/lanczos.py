"""Thick-restarted block Lanczos (Krylov-Schur) for a symmetric operator, BLAS-3.

Used on the shift-invert operator ``T = (A~ - sigma I)^-1`` of a band
(:mod:`solvers.eigen.slicing`); it knows nothing about shifts or bands.
"""
from __future__ import annotations

import numpy as np

__all__ = ["orthonormalise", "BlockLanczos"]


def orthonormalise(W, thr):
    """W = Q R by CholQR2.  Returns None when W is (nearly) rank deficient."""
    G = W.T @ W
    if np.sqrt(max(float(np.min(np.diag(G))), 0.0)) <= thr:
        return None
    try:
        R1 = np.linalg.cholesky(G).T
        Q = W @ np.linalg.inv(R1)
        R2 = np.linalg.cholesky(Q.T @ Q).T
        Q = Q @ np.linalg.inv(R2)
    except np.linalg.LinAlgError:
        return None
    R = R2 @ R1
    if np.min(np.abs(np.diag(R))) <= thr or not np.all(np.isfinite(R)):
        return None
    return np.asfortranarray(Q), R


class BlockLanczos:
    """Thick-restarted block Lanczos (Krylov-Schur) with full
    reorthogonalisation for a symmetric operator T.

    After ``step()``, ``T Q_k = Q_k H_k + Q_next R E^T`` (E: the last block);
    ``H_k`` is block tridiagonal, plus an "arrow" after a restart.
    ``ritz()`` returns the Ritz values of ``H_k``, the coefficient vectors and
    the residual norms ``||T y - theta y||``; ``restart(S_keep, theta_keep)``
    compresses the basis to the given Ritz vectors (plus the next block).
    """

    def __init__(self, apply_T, n, b, m_max, rng):
        self.apply_T = apply_T
        self.n, self.b, self.m_max, self.rng = n, b, m_max, rng
        self.Q = np.empty((n, m_max + b), order="F")
        self.H = np.zeros((m_max + b, m_max + b))
        self.Q[:, :b] = np.linalg.qr(rng.standard_normal((n, b)))[0]
        self.m = b  # basis vectors stored
        self.k = 0  # basis vectors whose image under T is known
        self.clo = 0  # the block being expanded couples to Q[:, clo:m-b]
        self.n_second = 0
        self.restarts = 0

    @property
    def full(self):
        """No room for another block."""
        return self.m > self.m_max or self.m + self.b > self.n

    def step(self):
        b, m, Q = self.b, self.m, self.Q
        j0 = m - b
        Qj = Q[:, j0:m]
        W = np.asarray(self.apply_T(Qj), dtype=np.float64, order="F")
        wnorm = float(np.max(np.linalg.norm(W, axis=0)))
        # the (block) recurrence: subtract the known couplings ...
        Aj = Qj.T @ W
        W -= Qj @ Aj
        if self.clo < j0:
            W -= Q[:, self.clo:j0] @ self.H[self.clo:j0, j0:m]
        # ... then one pass of full reorthogonalisation (its coefficients are at
        # the level of the loss of orthogonality, so one pass suffices)
        Qm = Q[:, :m]
        C = Qm.T @ W
        W -= Qm @ C
        Aj += C[j0:m]
        qr = orthonormalise(W, 1e-3 * wnorm)
        if qr is None:
            # strong cancellation or (near) rank deficiency: second full pass,
            # Householder QR, random fill-up of the directions that vanished
            self.n_second += 1
            thr = 1e-10 * max(wnorm, np.finfo(float).tiny)
            W2 = W - Qm @ (Qm.T @ W)
            U, s, _ = np.linalg.svd(W2, full_matrices=False)
            keep = s > thr
            nk = int(keep.sum())
            Y = np.empty((self.n, b), order="F")
            Y[:, :nk] = U[:, keep]
            Y[:, nk:] = self.rng.standard_normal((self.n, b - nk))
            for _ in range(2):
                Y -= Qm @ (Qm.T @ Y)
                Y = np.linalg.qr(Y)[0]
            Qn = np.asfortranarray(Y)
            R = Qn.T @ W
        else:
            Qn, R = qr
        self.H[j0:m, j0:m] = 0.5 * (Aj + Aj.T)
        self.H[m:m + b, j0:m] = R
        self.H[j0:m, m:m + b] = R.T
        self.k = m
        self.clo = j0
        Q[:, m:m + b] = Qn
        self.m = m + b

    def ritz(self):
        """Ritz values theta, coefficients S and ``RS = R S_last`` (b x k):
        ``T y_i - theta_i y_i = Q_next RS[:, i]``."""
        k, b = self.k, self.b
        theta, S = np.linalg.eigh(self.H[:k, :k], UPLO="L")
        RS = self.H[k:k + b, k - b:k] @ S[k - b:k, :]
        return theta, S, RS

    @property
    def next_block(self):
        return self.Q[:, self.k:self.k + self.b]

    def vectors(self, S_sel):
        return self.Q[:, :self.k] @ S_sel

    def restart(self, S_keep, theta_keep):
        """Keep the Ritz vectors ``Q_k S_keep`` (Ritz values ``theta_keep``)."""
        k, b, Q, H = self.k, self.b, self.Q, self.H
        p = S_keep.shape[1]
        E = H[k:k + b, k - b:k] @ S_keep[k - b:k, :]  # coupling to the next block
        Y = Q[:, :k] @ S_keep
        Qnext = Q[:, k:k + b].copy()
        Q[:, :p] = Y
        Q[:, p:p + b] = Qnext
        H[:, :] = 0.0
        H[:p, :p] = np.diag(theta_keep)
        H[p:p + b, :p] = E
        H[:p, p:p + b] = E.T
        self.k = p
        self.m = p + b
        self.clo = 0
        self.restarts += 1
