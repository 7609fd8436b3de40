"""Quadratic minimisation over a subspace ``x = x0 + B c`` with point constraints.

The problem, for a fixed symmetric positive semidefinite ``A`` (n×n, sparse), a diagonal
mass ``M`` and a right-hand side ``b`` (n×m) that changes every call::

    min_c  xᵀ A x − 2 xᵀ b            x = x0 + B c
    hard:  x_H = C                    (B_H c = C − x0_H)
    soft:  + (1/γ) Σ_i w_i ‖x_i − C_i‖²,  i ∈ H

``B = [B_1 | B_2 | ...]`` is given in blocks (n × k_j, float64 or float32) that are
never copied or concatenated. :class:`Subspace` forms the Gram matrices ``G = BᵀAB`` and
``W = BᵀMB`` once (a subspace extended by more blocks reuses those of its first blocks),
and removes the directions of ``B`` that are numerically dependent: with ``W``'s
eigen-decomposition (after scaling every column to unit M-norm) the directions whose
eigenvalue is below ``rank_tol`` times the largest are dropped, and
``T = D V Λ^{-1/2}`` maps coordinates ``y`` of the M-orthonormal basis ``B T`` to ``c``.
:class:`SubspaceProblem` then solves per call a k×k problem (k the subspace size): the
null-space method for the hard constraints (an SVD of ``(B T)_H`` once per handle set; the
part of the constraints outside the subspace is met in least squares), the normal
equations for the soft ones. The hard problem's solution is then one linear operator of
``h = Bᵀ b − Bᵀ A x0`` and the targets, ``c = W Wᵀ h + P_d D`` (``W = T Z U⁻¹``, ``Z`` the
null space of the constraints, ``UᵀU = Zᵀ (BT)ᵀA(BT) Z``), kept and bordered per
enrichment: two k × z products per call instead of six. Per call, only ``Bᵀ b`` and
``B c`` touch n: O(n·k).

Nothing here knows about meshes; :mod:`arap_gle.methods.subspace` builds the blocks.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from . import sparse_blocks as sb
from .block_passes import Blocks
from .dense import PARALLEL_MIN, T_PARALLEL_MIN, tall_matmul, tall_tmatmul
from .gram import rows_cross
from .local_step import PARALLEL_MIN as PASS_PARALLEL_MIN, PassChoice
from .threads import single_threaded_blas

__all__ = ["Subspace", "SubspaceProblem", "RANK_TOL", "gram_cross"]

_POOL = max(1, min(4, os.cpu_count() or 1))

#: directions of the unit-scaled mass Gram below this fraction of its largest eigenvalue are
#: dropped: functions whose part outside the rest of the span is below 1e-4 of their norm.
#: Measured (icosphere 2562, r = 300 + 90 lifted + 50 handle columns, 20 iterations):
#: 1e-10 kept 413 directions and float32 storage moved the result by 1.4e-6 of the
#: diagonal (the extra directions are float32 noise); 1e-8 kept 358, float32 within 4e-9,
#: and the energy 0.02 % higher
RANK_TOL = 1e-8

#: the tolerance of protected blocks (functions whose part outside the rest is 1e-7)
PROTECT_TOL = 1e-14

#: the serial / parallel choices of the weighted subspaces' passes, per (pass, rows, columns)
_PASS_CHOICES: dict = {}


def _orthonormal_coordinates(W, d, tol, absolute=False):
    """(k, r) ``T`` with ``Tᵀ W T = I`` for a PSD Gram ``W`` (k × k) of columns of norms
    ``d``: eigenvectors of the unit-scaled Gram, those below ``tol`` times the largest
    eigenvalue dropped (``absolute``: below ``tol``)."""
    k = W.shape[0]
    if k == 0:
        return np.zeros((0, 0))
    d = np.where(d > 0, d, 1.0)
    Ws = W / np.outer(d, d)
    lam, V = np.linalg.eigh(0.5 * (Ws + Ws.T))
    if lam[-1] <= 0:
        return np.zeros((k, 0))
    keep = lam > tol * (1.0 if absolute else lam[-1])
    return (V[:, keep] / np.sqrt(lam[keep])[None, :]) / d[:, None]


#: rows per slab of the Gram products (fixed: the sums do not depend on the thread count)
GRAM_SLAB = 8192


def _sparse_cross(F, S) -> np.ndarray:
    """(k, m) float64 ``Fᵀ S`` for a dense ``F`` (n, k) and a sparse ``S`` (n, m) with few
    rows in use (``A K[:, H]`` is ``E_H`` up to the null space): only those rows of ``F``
    are read, in float64 (``S.T @ F`` would first copy all of a float32 ``F`` to float64,
    most of a large handle-set change: docs/results/editor.md, "Thresholds in the code")."""
    if sp.issparse(F):  # a sparse block (solvers/sparse_blocks.py)
        return sb.cross(F, S)
    S = sp.csr_matrix(S)
    used = np.flatnonzero(np.diff(S.indptr))
    return np.asarray(S[used].T @ np.asarray(F[used], dtype=np.float64)).T


def _stiffness_mass(A, mass, X) -> np.ndarray:
    """(n, 2m) float64 ``[A X | M X]`` for a block ``X`` (n, m) and the diagonal ``mass``."""
    n, m = X.shape
    Y = np.empty((n, 2 * m))
    Y[:, :m] = A @ np.ascontiguousarray(X, dtype=np.float64)
    np.multiply(mass[:, None], X, out=Y[:, m:])
    return Y


def _wide_grams(wide, cross, G, W, e):
    """Write the Gram rows of blocks nonzero on most rows into ``G`` and ``W`` (k, k):
    ``wide`` lists ``(a, b, Y)`` with ``Y = [A B_j | M B_j]`` for the columns ``a:b``, and
    ``cross(Y)`` gives the first ``e`` rows of ``Bᵀ Y``: one product for all of them."""
    m = [b - a for a, b, _ in wide]
    R = cross(np.hstack([Yj[:, :mj] for (_, _, Yj), mj in zip(wide, m)]
                        + [Yj[:, mj:] for (_, _, Yj), mj in zip(wide, m)]))
    c, total = 0, sum(m)
    for (a, b, _), mj in zip(wide, m):
        s, t = R[:e, c:c + mj], R[:e, total + c:total + c + mj]
        G[:e, a:b], W[:e, a:b] = s, t
        G[a:b, :e], W[a:b, :e] = s.T, t.T
        c += mj


def gram_cross(F, Y):
    """``Fᵀ Y`` in float64 for a block ``F`` (n × k, float64 or float32) and a wide float64
    ``Y``: slabs of :data:`GRAM_SLAB` rows, each a one-thread BLAS product (a float32 slab
    upcast first: no n × k float64 copy), run on a pool of threads and summed in slab
    order. The result is then the same whatever the number of threads (a multi-threaded
    gemm's is not: 1e-12 relative differences, which iterations carry into the results
    that regression tests and reports compare), and the Gram matrices of float32 functions
    are exact to float64 round-off (float32 BLAS Gram matrices carry ~1e-6 relative noise,
    which hid near-dependences and changed the subspace)."""
    n = F.shape[0]
    starts = range(0, n, GRAM_SLAB)

    def part(a):
        Fa = F[a:a + GRAM_SLAB]
        if Fa.dtype != np.float64:
            Fa = Fa.astype(np.float64)
        return Fa.T @ Y[a:a + GRAM_SLAB]

    with single_threaded_blas():
        if n <= GRAM_SLAB:
            return part(0)
        with ThreadPoolExecutor(max_workers=_POOL) as ex:
            parts = list(ex.map(part, starts))
    out = parts[0]
    for p in parts[1:]:
        out += p
    return out


def _block_cross(F, Y) -> np.ndarray:
    """``Fᵀ Y`` of a block and a Gram factor (``[A X | M X]``): :func:`gram_cross` when both
    are dense (the same sums as before), :func:`solvers.sparse_blocks.cross` when either is
    sparse (a local frame)."""
    return sb.cross(F, Y) if sp.issparse(F) or sp.issparse(Y) else gram_cross(F, Y)


class Subspace:
    """The span of the blocks ``B = [B_1 | ...]`` with its Gram matrices (module docstring).

    Parameters
    ----------
    blocks : list of (n, k_j) arrays (float64 or float32; kept, not copied)
    A : (n, n) sparse symmetric positive semidefinite
    mass : (n,) diagonal of ``M`` (> 0)
    parent : Subspace, optional
        A subspace of the same ``A`` and ``mass`` whose blocks are the first ones of
        ``blocks``: its Gram matrices are reused, only those of the new blocks are formed
        (O(n·k·k_new) instead of O(n·k²)).
    stiffness : dict, optional
        ``{j: (S, P, Q)}``: ``A B_j = S − P Qᵀ`` known in advance (``S`` sparse n × k_j,
        ``P`` n × p, ``Q`` k_j × p), e.g. for columns of ``A⁺`` (``A A⁺ e_h = e_h −
        M N N_hᵀ``): the stiffness Gram of that block then costs O(nnz(S)·k + n·k·p), not
        a dense n × k × k_j product.
    gram : (G0, W0, p), optional
        ``BᵀAB`` and ``BᵀMB`` of the first ``p`` blocks, known in advance (e.g. of functions
        multiplied by a weight that is 1 on most of the mesh:
        :meth:`arap_gle.methods.subspace.SubspaceBuilder`'s region step).
    mass_known : dict, optional
        ``{(i, j): B_iᵀ M B_j}`` known in advance for a block ``j`` with known stiffness
        (e.g. an M-orthonormal eigenbasis against columns of ``A⁺``:
        ``Φᵀ M A⁺ e_h = φ(h)/λ``), so that the n × k_i × k_j product is skipped.
    protect : iterable of block indices, optional
        Blocks whose columns are dropped only when dependent to :data:`PROTECT_TOL` (the
        handle functions, which hard constraints need whole: 2,019 packed handles on the
        armadillo's hand have nearly dependent columns, and truncating them at
        ``rank_tol`` left the constraints satisfiable only in least squares); the other
        columns are made M-orthogonal to them before their own truncation. Store such
        blocks in float64.
    weight : (psi, q), optional
        The first ``q`` blocks stand for ``ψ∘B_j`` (rows scaled by the weight ``psi``, (n,)):
        they are stored unweighted (float64, C-contiguous, typically the per-editor blocks
        of a region subspace, never copied per handle set) and ``ψ`` is applied in every
        product (``Bᵀ Y = Fᵀ(ψ∘Y)``, ``B c = ψ∘(F c)``, rows ``ψ_H F_H``); then every dense
        float64 block is read in one pass per product (:class:`solvers.block_passes.Blocks`),
        serial or parallel by measurement (:class:`solvers.local_step.PassChoice`: the same
        bits either way). ``gram`` then gives the Gram matrices of the weighted blocks.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> n = 6
    >>> A = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tocsc()
    >>> S = Subspace([np.eye(n)[:, :3], np.eye(n)[:, :3]], A, np.ones(n))   # a repeated block
    >>> S.k, S.rank
    (6, 3)
    """

    def __init__(self, blocks, A, mass, parent=None, rank_tol=None, stiffness=None, protect=None,
                 mass_known=None, gram=None, packed=None, weight=None):
        #: the blocks as stored (a weighted block unweighted: :attr:`blocks` applies ψ)
        self.stored = [b if b.dtype in (np.float32, np.float64) else np.asarray(b, np.float64)
                       for b in blocks]
        #: (n,) the row weight of the first :attr:`weighted` blocks (``None``: none)
        self.psi = None
        self.weighted = 0
        if weight is not None:
            psi, q = weight
            self.psi = np.ascontiguousarray(psi, dtype=np.float64)
            self.weighted = int(q)
            if packed is not None:
                raise ValueError("weighted blocks are not packed (they are read in place)")
            for b in self.stored[:self.weighted]:
                if sp.issparse(b) or b.dtype != np.float64 or not b.flags.c_contiguous:
                    raise ValueError("weighted blocks must be dense C-contiguous float64 arrays")
        #: ``(P, q)``: the first ``q`` blocks are consecutive column slices of one C-contiguous
        #: array ``P`` (n × k_P), so that :meth:`project` and :meth:`expand` read them in one
        #: pass (five blocks of 300, 90, 1, 4 and 8 columns took 1.7–1.9× one packed pass at
        #: 164k: docs/subspace_regions.md); ``None``: every block on its own
        self.packed = None
        if packed is not None:
            P = packed
            q, w = 0, 0
            while q < len(self.stored) and w < P.shape[1]:
                w += self.stored[q].shape[1]
                q += 1
            if not P.flags.c_contiguous or w != P.shape[1] or P.shape[0] != self.stored[0].shape[0]:
                raise ValueError("packed must be a C-contiguous array whose column slices are the "
                                 "first blocks")
            self.packed = (P, q)
        self.A, self.mass = A, np.asarray(mass, dtype=np.float64)
        self.n = self.mass.size
        sizes = [b.shape[1] for b in self.stored]
        for b in self.stored:
            if b.ndim != 2 or b.shape[0] != self.n:
                raise ValueError(f"subspace block of shape {b.shape}; expected ({self.n}, k)")
        if self.psi is not None and self.psi.shape != (self.n,):
            raise ValueError(f"weight of shape {self.psi.shape}; expected ({self.n},)")
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.k = int(self.offsets[-1])
        self.dtype = np.float32 if any(b.dtype == np.float32 for b in self.stored) else np.float64
        self._setup_passes()
        #: eigenvalues of the scaled mass Gram below this fraction of the largest are dropped
        self.rank_tol = float(RANK_TOL if rank_tol is None else rank_tol)
        k = self.k
        G = np.empty((k, k))
        W = np.empty((k, k))
        start = 0
        if parent is not None:
            p = len(parent.stored)
            if len(self.stored) < p or any(a is not b for a, b in zip(parent.stored, self.stored)) \
                    or parent.weighted or self.weighted:
                raise ValueError("parent's blocks must be the first blocks of this subspace")
            start = parent.k
            G[:start, :start], W[:start, :start] = parent.G, parent.W
            first = p
        elif gram is not None:
            # the Gram matrices of the first blocks, made by the caller some cheaper way
            G0, W0, first = gram
            start = int(self.offsets[first])
            G[:start, :start], W[:start, :start] = G0, W0
        else:
            first = 0
        # Gram of the new blocks with every block (the old ones included)
        stiffness = stiffness or {}
        mass_known = mass_known or {}
        if self.packed is not None and first < self.packed[1] and not any(
                first <= j < self.packed[1] for j in stiffness) and not any(
                first <= j < self.packed[1] for _, j in mass_known):
            # the new packed columns against all packed ones: the blocks nonzero on most rows
            # in one pass over P (one gemm of n × k_P × 2m instead of one per pair of
            # blocks), each of the others over the rows where it or its A-product is nonzero
            # (a region's functions vanish away from it)
            P, q = self.packed
            e = int(self.offsets[q])
            wide = []
            for j in range(first, q):
                a, b = int(self.offsets[j]), int(self.offsets[j + 1])
                Y = _stiffness_mass(A, self.mass, P[:, a:b])
                used = np.flatnonzero(np.any(Y != 0, axis=1))
                if 2 * used.size > self.n:
                    wide.append((a, b, Y))
                    continue
                R = gram_cross(P[used], Y[used])
                G[:e, a:b], W[:e, a:b] = R[:, :b - a], R[:, b - a:]
                G[a:b, :e], W[a:b, :e] = R[:, :b - a].T, R[:, b - a:].T
            if wide:
                _wide_grams(wide, lambda Y: gram_cross(P, Y), G, W, e)
            first = q
        if self.weighted and self.weighted <= first < len(self.stored) and not any(
                j >= first for j in stiffness) and not any(j >= first for _, j in mass_known):
            first = self._weighted_new_grams(first, G, W)
        for jn in range(first, len(self.stored)):
            X = self.stored[jn]
            a, b = self.offsets[jn], self.offsets[jn + 1]
            known = stiffness.get(jn)
            # [A X | M X] (M X alone with a known stiffness); sparse for a sparse block
            Y = sb.gram_rhs(X, A, self.mass, stiffness=known is None)
            for jo in range(jn + 1):
                Fo = self.stored[jo]
                c, d = self.offsets[jo], self.offsets[jo + 1]
                given = mass_known.get((jo, jn))
                if given is not None and known is not None:
                    W[c:d, a:b] = given
                    P = None
                else:
                    P = _block_cross(Fo, self._weigh(jo, Y))
                if known is None:
                    G[c:d, a:b], W[c:d, a:b] = P[:, :b - a], P[:, b - a:]
                else:
                    Sk, Pk, Qk = known
                    Sk = self._weigh(jo, Sk if sp.issparse(Sk) else np.asarray(Sk, dtype=np.float64))
                    FtS = _sparse_cross(Fo, Sk) if sp.issparse(Sk) else _block_cross(Fo, Sk)
                    G[c:d, a:b] = FtS - (self._cross(parent, jo, Pk) @ Qk.T if Pk.shape[1] else 0.0)
                    if P is not None:
                        W[c:d, a:b] = P
                G[a:b, c:d], W[a:b, c:d] = G[c:d, a:b].T, W[c:d, a:b].T
        self.G = 0.5 * (G + G.T)
        self.W = 0.5 * (W + W.T)
        dw = np.sqrt(np.maximum(np.diag(self.W), 0.0))
        if np.any(dw == 0):
            j = int(np.flatnonzero(dw == 0)[0])
            raise ValueError(f"subspace column {j} is zero")
        # protected columns first (kept down to PROTECT_TOL), then the others with the part
        # in the protected span removed (their M-Gram is the Schur complement), truncated at
        # rank_tol
        prot = np.zeros(k, dtype=bool)
        self.protect = tuple(protect or ())
        for j in self.protect:
            prot[self.offsets[j]:self.offsets[j + 1]] = True
        P, O = np.flatnonzero(prot), np.flatnonzero(~prot)
        # k × k work on one BLAS thread: OpenBLAS threads at this size cost more than they
        # give, and seconds when the other core is busy (docs/results/editor.md)
        with single_threaded_blas():
            TP = _orthonormal_coordinates(self.W[np.ix_(P, P)], dw[P], PROTECT_TOL)
            # coefficients of the other columns minus their M-projection on the protected span
            Q = np.zeros((k, O.size))
            Q[O, np.arange(O.size)] = 1.0
            if TP.shape[1]:
                Q[P] -= TP @ (TP.T @ self.W[np.ix_(P, O)])
            WO = Q.T @ self.W @ Q
            TO = _orthonormal_coordinates(WO, dw[O], self.rank_tol)
            T = np.zeros((k, TP.shape[1] + TO.shape[1]))
            T[P, :TP.shape[1]] = TP
            T[:, TP.shape[1]:] = Q @ TO
            #: (k, rank): c = T y for coordinates y of the M-orthonormal basis B T
            self.T = T
            self.rank = T.shape[1]
            #: the stiffness in those coordinates, (B T)ᵀ A (B T)
            Gt = self.T.T @ self.G @ self.T
        self.Gt = 0.5 * (Gt + Gt.T)

    @property
    def blocks(self) -> list:
        """The blocks of ``B`` as arrays; a weighted block materialised (``ψ∘F``: an n × k_j
        copy, for inspection and tests: the products never form it)."""
        if not self.weighted:
            return list(self.stored)
        return [self.psi[:, None] * b if j < self.weighted else b for j, b in enumerate(self.stored)]

    def _weigh(self, j, Y):
        """``ψ∘Y`` (rows scaled) when block ``j`` is weighted, else ``Y``: ``(ψ∘F)ᵀ Y = Fᵀ(ψ∘Y)``."""
        if j >= self.weighted:
            return Y
        if sp.issparse(Y):
            return sp.csr_matrix(sp.diags(self.psi) @ Y)
        return np.multiply(self.psi[:, None], Y)

    def _all_cross(self, Y) -> np.ndarray:
        """(k, m) ``Bᵀ Y`` for a wide ``Y`` by the Gram products (:func:`gram_cross`: BLAS
        slabs whose sums do not depend on the thread count)."""
        P, q = self.packed if self.packed is not None else (None, 0)
        parts = [] if P is None else [gram_cross(P, Y)]
        Yw = self._weigh(0, Y) if self.weighted else Y
        return np.vstack(parts + [_block_cross(self.stored[j], Yw if j < self.weighted else Y)
                                  for j in range(q, len(self.stored))])

    def _weighted_new_grams(self, first, G, W) -> int:
        """The Gram rows of the dense blocks from ``first`` on (new per handle set, after the
        weighted ones whose Gram is given) against every block, written into ``G`` and ``W``:
        a block nonzero on most rows (with its A-product) in one product with all blocks
        (``Fᵀ(ψ∘Y)`` for the weighted ones: no ``ψ∘F`` formed), the others over the rows
        where they are nonzero (a region's functions vanish away from it). Returns the first
        block not done (a sparse one: the general loop)."""
        A, e = self.A, self.k
        wide = []
        j = first
        while j < len(self.stored) and not sp.issparse(self.stored[j]):
            a, b = int(self.offsets[j]), int(self.offsets[j + 1])
            Y = _stiffness_mass(A, self.mass, self.stored[j])
            used = np.flatnonzero(np.any(Y != 0, axis=1))
            if 2 * used.size > self.n:
                wide.append((a, b, Y))
            else:
                R = rows_cross(self.stored,
                               [self.psi if i < self.weighted else None
                                for i in range(len(self.stored))], used, Y[used])
                G[:e, a:b], W[:e, a:b] = R[:, :b - a], R[:, b - a:]
                G[a:b, :e], W[a:b, :e] = R[:, :b - a].T, R[:, b - a:].T
            j += 1
        if wide:
            _wide_grams(wide, self._all_cross, G, W, e)
        return j

    def _setup_passes(self):
        """With weighted blocks: every dense float64 C-contiguous block in one
        :class:`solvers.block_passes.Blocks` (one pass per product), the others apart."""
        self._fused = None
        if self.psi is None:
            return
        idx = [j for j, b in enumerate(self.stored)
               if not sp.issparse(b) and b.dtype == np.float64 and b.flags.c_contiguous]
        rest = [j for j in range(len(self.stored)) if j not in idx]
        rows = np.concatenate([np.arange(self.offsets[j], self.offsets[j + 1]) for j in idx])
        whole = rows.size == self.k
        self._fused = (Blocks([self.stored[j] for j in idx], [j < self.weighted for j in idx],
                              self.psi), None if whole else rows, rest)

    def _pass(self, kind, m, f):
        """``f(parallel)``: serial below :data:`solvers.local_step.PARALLEL_MIN` rows, else the
        variant a :class:`~solvers.local_step.PassChoice` measures faster (both give the same
        bits). The choices are kept per (pass, rows, columns) across subspaces: a new handle
        set of the same domain starts from what the last one measured instead of timing both
        variants again (two calls of each, a parallel one waiting for a busy core)."""
        if self.n < PASS_PARALLEL_MIN:
            return f(False)
        key = (kind, self.n, m)
        c = _PASS_CHOICES.get(key)
        if c is None:
            if len(_PASS_CHOICES) > 256:   # many domains in one process: forget old ones
                _PASS_CHOICES.clear()
            c = _PASS_CHOICES[key] = PassChoice()
        return c.run(lambda: f(False), lambda: f(True))

    #: index of the block that :meth:`extend` grows (``None``: not extended yet)
    _grown = None

    def extend(self, Z) -> "Subspace":
        """This subspace with the block ``Z`` (n × m) appended, **nested**: the kept
        directions ``B T`` stay the first columns of the new basis, and only the parts of
        ``Z`` M-orthogonal to them that are above :attr:`rank_tol` of ``Z``'s norms are
        added (a fresh :class:`Subspace` of all the blocks would truncate them together and
        could drop an old direction, so that a minimiser over the old span left the new
        one). O(n·k·m) for the Gram rows of ``Z`` and O(k²·rank) for the new stiffness.
        ``Z`` joins the block of earlier extensions (one block, the same columns in the same
        order), so that :meth:`project` and :meth:`expand` make one pass over all of them."""
        Z = np.asarray(Z, dtype=np.float64)
        if Z.ndim != 2 or Z.shape[0] != self.n:
            raise ValueError(f"subspace block of shape {Z.shape}; expected ({self.n}, m)")
        m, k = Z.shape[1], self.k
        Y = np.hstack([np.asarray(self.A @ Z), self.mass[:, None] * Z])
        X = np.vstack([self._all_cross(Y), Z.T @ Y])  # (k + m, 2m)
        new = object.__new__(Subspace)
        new.__dict__.update({key: v for key, v in self.__dict__.items() if key != "_cross_memo"})
        q_packed = max(0 if self.packed is None else self.packed[1], self.weighted)
        if self._grown is not None and self._grown == len(self.stored) - 1 >= q_packed:
            # the functions of earlier extensions and these in one block (the same columns in
            # the same order): project and expand make one pass over them, not one per round
            # (a pass over n × 3 waits for a time slice of the other core on a busy machine
            # like a large one: 11 rounds on the armadillo made 12 passes per product)
            new.stored = self.stored[:-1] + [np.hstack([self.stored[-1], Z])]
            new.offsets = np.append(self.offsets[:-1], k + m)
        else:
            new.stored = self.stored + [Z]
            new.offsets = np.append(self.offsets, k + m)
        new._grown = len(new.stored) - 1
        new.k = k + m
        new._setup_passes()
        G = np.empty((k + m, k + m))
        W = np.empty((k + m, k + m))
        G[:k, :k], W[:k, :k] = self.G, self.W
        G[:, k:], W[:, k:] = X[:, :m], X[:, m:]
        G[k:, :k], W[k:, :k] = X[:k, :m].T, X[:k, m:].T
        new.G, new.W = 0.5 * (G + G.T), 0.5 * (W + W.T)
        with single_threaded_blas():
            # the new columns minus their M-projection on the kept basis B T
            y = self.T.T @ X[:k, m:]                               # (rank, m)
            WZ = new.W[k:, k:] - y.T @ y
            dz = np.sqrt(np.maximum(np.diag(new.W[k:, k:]), 0.0))
            # a new direction is kept when its part outside the old span is above rank_tol
            # of its norm² (absolute, not relative to the largest new one: directions
            # already in the span leave only round-off)
            TZ = _orthonormal_coordinates(WZ, dz, self.rank_tol, absolute=True) if m else \
                np.zeros((0, 0))
            Q = np.vstack([-self.T @ y, np.eye(m)]) @ TZ           # (k + m, m')
            T = np.zeros((k + m, self.rank + Q.shape[1]))
            T[:k, :self.rank] = self.T
            T[:, self.rank:] = Q
            new.T, new.rank = T, T.shape[1]
            GQ = new.G @ Q
            cross = T[:k, :self.rank].T @ GQ[:k]
            Gt = np.block([[self.Gt, cross], [cross.T, Q.T @ GQ]])
        new.Gt = 0.5 * (Gt + Gt.T)
        return new

    def _cross(self, parent, j, P) -> np.ndarray:
        """``F_jᵀ P`` for block ``j``; kept on ``parent`` for its own blocks, so that a
        matrix passed again (the same array, e.g. ``M N`` of every handle set's known
        stiffness) costs no pass over them."""
        if parent is None or j >= len(parent.stored):
            return _block_cross(self.stored[j], self._weigh(j, P))
        memo = parent.__dict__.setdefault("_cross_memo", {})
        hit = memo.get((j, id(P)))
        if hit is None or hit[0] is not P:
            hit = memo[(j, id(P))] = (P, _block_cross(self.stored[j], P))
        return hit[1]

    def rows(self, H) -> np.ndarray:
        """(l, k) float64 rows ``B_H`` (a weighted block's ``ψ_H F_H``)."""
        H = np.asarray(H, dtype=np.int64)
        if not self.weighted:
            return np.hstack([sb.rows(b, H) for b in self.stored])
        w = self.psi[H][:, None]
        return np.hstack([w * sb.rows(b, H) if j < self.weighted else sb.rows(b, H)
                          for j, b in enumerate(self.stored)])

    def project(self, Y) -> np.ndarray:
        """(k, m) ``Bᵀ Y``: one pass over every block (with weighted blocks one pass over all
        dense ones, ``Fᵀ(ψ∘Y)``)."""
        if self._fused is not None:
            Bf, rows, rest = self._fused
            Y = np.ascontiguousarray(Y, dtype=np.float64)
            part = self._pass("project", Y.shape[1], lambda par: Bf.project(Y, parallel=par))
            if rows is None:
                return part
            out = np.empty((self.k, Y.shape[1]))
            out[rows] = part
            for j in rest:
                out[self.offsets[j]:self.offsets[j + 1]] = sb.tmatmul(self.stored[j], Y)
            return out
        # all dense blocks on all threads when they are large together (as for expand);
        # sparse blocks (a local frame) cost O(nnz): solvers/sparse_blocks.py
        par = True if self.n * sb.dense_columns(self.stored) >= T_PARALLEL_MIN else None
        P, q = self.packed if self.packed is not None else (None, 0)
        parts = [] if P is None else [tall_tmatmul(P, Y, parallel=par)]
        return np.vstack(parts + [sb.tmatmul(b, Y, parallel=par) for b in self.stored[q:]])

    def expand(self, c) -> np.ndarray:
        """(n, m) ``B c`` for coefficients ``c`` (k, m): one pass over every block (with
        weighted blocks ``ψ∘(F c_F) + E c_E`` in one pass over all dense ones)."""
        c = np.asarray(c, dtype=np.float64)
        if self._fused is not None:
            Bf, rows, rest = self._fused
            cf = c if rows is None else c[rows]
            out = self._pass("expand", c.shape[1], lambda par: Bf.expand(cf, parallel=par))
            for j in rest:
                out += sb.matmul(self.stored[j], c[self.offsets[j]:self.offsets[j + 1]])
            return out
        out = None
        # all blocks on all threads when they are large together (serial, the small blocks
        # took half of a large expansion: docs/results/editor.md)
        par = True if self.n * sb.dense_columns(self.stored) >= PARALLEL_MIN else None
        P, q = self.packed if self.packed is not None else (None, 0)
        if P is not None:
            out = tall_matmul(P, c[:P.shape[1]], parallel=par)
        for j in range(q, len(self.stored)):
            b = self.stored[j]
            part = sb.matmul(b, c[self.offsets[j]:self.offsets[j + 1]], parallel=par)
            out = part if out is None else out + part
        return out


class SubspaceProblem:
    """The constrained k×k problem of the module docstring for one handle set.

    Parameters
    ----------
    subspace : Subspace
    H : (l,) handle rows; w : (l,) weights of the soft constraints; gamma : 0 (hard) or > 0
    x0 : (n, m) the offset of ``x = x0 + B c``
    BtAx0 : (k, m), optional
        ``Bᵀ A x0`` when the caller has it (a subspace extending a kept one: only the new
        blocks' rows need a pass over n)
    rows : (Q, R), optional, hard constraints only
        The constraints in compressed form ``R c = Q (C − x0_H)``: ``Q`` (p, l) sparse,
        ``R`` (p, k) with ``Q B_H = R`` and ``B_H c = D ⟺ R c = Q D`` for the targets the
        caller passes (e.g. a handle region whose rows span only ``[1, x, y, z]`` times
        four functions: ``Q`` the pseudo-inverse of its ``[1, x, y, z]`` rows, for affine
        targets). The constraint SVD is then p × rank instead of l × rank.

    Attributes
    ----------
    constraint_rank : rank of ``(B T)_H``: with ``l`` hard handles and rank ``l`` they are
        met exactly, otherwise in least squares.
    """

    #: ``(W, P_d)`` of the hard problem's solution operator ``c = W Wᵀ h + P_d D``
    #: (:meth:`solve`); ``None`` for soft constraints and the pseudo-inverse fallback
    _W = _Pd = None

    def __init__(self, subspace: Subspace, H, w, gamma, x0, BtAx0=None, rows=None):
        S = self.S = subspace
        self.H = np.asarray(H, dtype=np.int64)
        self.w = np.asarray(w, dtype=np.float64)
        self.gamma = float(gamma)
        self.x0 = np.asarray(x0, dtype=np.float64)
        self.x0H = self.x0[self.H]
        #: Bᵀ A x0 (the fixed part of the linear term; given when the caller keeps it)
        self.BtAx0 = S.project(np.asarray(S.A @ self.x0)) if BtAx0 is None else \
            np.asarray(BtAx0, dtype=np.float64)
        if self.BtAx0.shape != (S.k, self.x0.shape[1]):
            raise ValueError(f"BtAx0 of shape {self.BtAx0.shape}; expected ({S.k}, {self.x0.shape[1]})")
        self._Q = None
        #: the compressed constraints ``(Q, R)`` when given (kept: an enriched subspace
        #: extends ``R`` by its new columns' rows)
        self.rows = rows
        if rows is not None:
            if self.gamma > 0:
                raise ValueError("compressed constraint rows are for hard constraints (gamma = 0)")
            self._Q = sp.csr_matrix(rows[0])
            if self._Q.shape[1] != self.H.size or rows[1].shape != (self._Q.shape[0], S.k):
                raise ValueError(f"rows of shapes {self._Q.shape} and {rows[1].shape}; expected "
                                 f"(p, {self.H.size}) and (p, {S.k})")
        with single_threaded_blas():  # small products: the same result for any thread count
            BH = (S.rows(self.H) if rows is None else np.asarray(rows[1], dtype=np.float64)) @ S.T
            self.BH = BH
            self._factor(S.Gt, BH)

    def extend(self, S, BtAx0, rows=None) -> "SubspaceProblem":
        """The problem over ``S``, a :meth:`Subspace.extend` of this one's subspace (``BtAx0``
        and ``rows`` for it), updated instead of factored again when it can be: with hard
        constraints whose new columns lie in the range of the old ones (then the old
        minimum-norm particular solution still meets them), the null space gains one vector
        per new direction, ``[−V Σ⁻¹ Uᵀ B_n; I]``, and the Cholesky factor of the reduced
        stiffness gains their rows, and the solution operator ``W`` its columns ``(T E −
        [W; 0] X) Y⁻¹`` (``[[U, X], [0, Y]]`` the bordered factor): O(k²·m) instead of O(k³)
        per enrichment (test: equal to a fresh factorisation to round-off). Otherwise a
        new :class:`SubspaceProblem`."""
        fresh = lambda: SubspaceProblem(S, self.H, self.w, self.gamma, self.x0, BtAx0=BtAx0,  # noqa: E731
                                        rows=rows)
        r0 = self.S.rank
        m = S.rank - r0
        # (S is nested by construction: its first r0 directions are this subspace's)
        if self.gamma > 0 or self._chol is None or self._W is None or m < 0 or self.S.k > S.k:
            return fresh()
        if m == 0:
            # every new column was in the span already (its T rows are zero): the same
            # problem, its operator padded with zero rows for the new columns
            new = object.__new__(SubspaceProblem)
            new.__dict__.update(self.__dict__)
            new.S, new.BtAx0, new.rows = S, np.asarray(BtAx0, dtype=np.float64), rows
            new._Q = None if rows is None else sp.csr_matrix(rows[0])
            new.BH = self.BH
            pad = lambda X: np.vstack([X, np.zeros((S.k - X.shape[0], X.shape[1]))])  # noqa: E731
            new._W, new._Pd = pad(self._W), pad(self._Pd)
            return new
        with single_threaded_blas():
            BH = (S.rows(self.H) if rows is None else np.asarray(rows[1], dtype=np.float64)) @ S.T
            Bn = BH[:, r0:]
            Ur, sr, Vr = self._Ur, self._sr, self._Vr
            UtB = Ur.T @ Bn
            if np.abs(Bn - Ur @ UtB).max(initial=0.0) > 1e-10 * max(float(sr[0]) if sr.size else 1.0, 1.0):
                return fresh()
            Wn = -Vr @ (UtB / sr[:, None]) if sr.size else np.zeros((r0, m))
            E = np.vstack([Wn, np.eye(m)])                     # (r0 + m, m)
            Gt = S.Gt
            GE = Gt @ E
            Zo = self._Z
            Cx = Zo.T @ GE[:r0]                               # (z0, m)
            D = E.T @ GE
            c, lower = self._chol
            Uo = np.triu(c)
            X = sla.solve_triangular(Uo, Cx, trans="T", lower=False)
            try:
                Y = sla.cholesky(0.5 * (D - X.T @ X + (D - X.T @ X).T), lower=False)
            except np.linalg.LinAlgError:
                return fresh()
            z0 = Zo.shape[1]
            cn = np.zeros((z0 + m, z0 + m))
            cn[:z0, :z0], cn[:z0, z0:], cn[z0:, z0:] = Uo, X, Y
            Z = np.zeros((r0 + m, z0 + m))
            Z[:r0, :z0] = Zo
            Z[:, z0:] = E
            GtZ = np.empty((r0 + m, z0 + m))
            GtZ[:r0, :z0] = self._GtZ
            GtZ[r0:, :z0] = Gt[r0:, :r0] @ Zo
            GtZ[:, z0:] = GE
        new = object.__new__(SubspaceProblem)
        new.__dict__.update(self.__dict__)
        new.S, new.BtAx0, new.rows, new.BH = S, np.asarray(BtAx0, dtype=np.float64), rows, BH
        new._Q = None if rows is None else sp.csr_matrix(rows[0])
        new._Vr = np.vstack([Vr, np.zeros((m, Vr.shape[1]))])
        new._Z, new._GtZ, new._chol, new._pinv = Z, GtZ, (cn, False), None
        with single_threaded_blas():
            # the solution operator bordered as the factor is: W's old columns are the old
            # W (its new rows zero), the new ones (T E − [W; 0] X) Y⁻¹; O(k²·m)
            Wo = self._W
            k0 = Wo.shape[0]
            Wn = S.T @ E
            Wn[:k0] -= Wo @ X
            Wn = sla.solve_triangular(Y, Wn.T, trans="T", lower=False).T
            W = np.zeros((S.k, z0 + m))
            W[:k0, :z0] = Wo
            W[:, z0:] = Wn
            new._W = W
            new._Pd = new._particular()
        return new

    def _factor(self, Gt, BH):
        if self.gamma > 0:
            Hs = Gt + (BH.T * (self.w / self.gamma)) @ BH
            self._chol = sla.cho_factor(0.5 * (Hs + Hs.T))
            self.constraint_rank = int(np.linalg.matrix_rank(BH)) if BH.size else 0
            return
        # thin when there are more constraint rows than directions (handle regions: tens of
        # thousands of rows): Vt is then square all the same, and no l × l U is made
        U, s, Vt = np.linalg.svd(BH, full_matrices=BH.shape[0] < BH.shape[1]) if BH.size else (
            np.zeros((0, 0)), np.zeros(0), np.eye(Gt.shape[0]))
        tol = s[0] * max(BH.shape) * np.finfo(float).eps * 1e3 if s.size else 0.0
        r = int(np.sum(s > tol))
        self.constraint_rank = r
        self._Ur, self._sr, self._Vr = U[:, :r], s[:r], Vt[:r].T
        Z = Vt[r:].T                               # (rank, rank − r): B_H Z = 0
        self._Z = Z
        Gz = Z.T @ Gt @ Z
        Gz = 0.5 * (Gz + Gz.T)
        self._GtZ = Gt @ Z
        try:
            self._chol = sla.cho_factor(Gz) if Gz.size else None
            self._pinv = None
        except np.linalg.LinAlgError:
            # a direction of the subspace the constraints leave free and A does not see (a
            # constant on a component without handles): the minimum-norm minimiser
            self._chol, self._pinv = None, np.linalg.pinv(Gz, rcond=1e-12, hermitian=True)
        self._W = self._Pd = None
        if self._chol is not None or not Z.shape[1]:
            # the whole solve as one operator (``c = W Wᵀ h + P_d D``): two products of
            # k × z with the m right-hand sides instead of six (module docstring of solve)
            if Z.shape[1]:
                U = np.triu(self._chol[0])
                self._chol = (U, False)
                TZ = self.S.T @ Z
                self._W = sla.solve_triangular(U, TZ.T, trans="T", lower=False).T
            else:
                self._W = np.zeros((self.S.k, 0))
            self._Pd = self._particular()

    def _particular(self) -> np.ndarray:
        """(k, p) ``P_d``: the coefficients' part that the (compressed) targets ``D``
        determine, ``T (I − Z Gz⁻¹ (G Z)ᵀ) V Σ⁻¹ Uᵀ`` with ``Gz⁻¹ Zᵀ = U⁻¹ U⁻ᵀ Zᵀ`` of
        the reduced factor (``W = T Z U⁻¹``): ``T yp − W U⁻ᵀ (G Z)ᵀ yp``."""
        S = self.S
        yp = self._Vr * (1.0 / self._sr)[None, :] @ self._Ur.T if self._sr.size else \
            np.zeros((S.rank, self._Ur.shape[0]))
        Pd = S.T @ yp
        if self._W.shape[1]:
            s = sla.solve_triangular(self._chol[0], self._GtZ.T @ yp, trans="T", lower=False)
            Pd -= self._W @ s
        return Pd

    def solve(self, b, C) -> np.ndarray:
        """(k, m) coefficients ``c`` of the minimiser for right-hand side ``b`` (n, m) and
        targets ``C`` (l, m)."""
        S = self.S
        h = S.project(b) - self.BtAx0              # (k, m)
        D = np.asarray(C, dtype=np.float64) - self.x0H
        if self._Q is not None:
            D = self._Q @ D
        if self._W is not None:
            # c = T (yp + Z Gz⁻¹ (Zᵀ Tᵀ h − (G Z)ᵀ yp)) = W Wᵀ h + P_d D, yp = V Σ⁻¹ Uᵀ D
            return self._W @ (self._W.T @ h) + self._Pd @ D
        g = S.T.T @ h                              # (rank, m)
        if self.gamma > 0:
            y = sla.cho_solve(self._chol, g + self.BH.T @ ((self.w / self.gamma)[:, None] * D))
            return S.T @ y
        yp = self._Vr @ ((self._Ur.T @ D) / self._sr[:, None]) if self._sr.size else \
            np.zeros((S.rank, D.shape[1]))
        if self._Z.shape[1]:
            rhs = self._Z.T @ g - self._GtZ.T @ yp
            z = sla.cho_solve(self._chol, rhs) if self._chol is not None else self._pinv @ rhs
            yp = yp + self._Z @ z
        return S.T @ yp

    def positions(self, b, C) -> np.ndarray:
        """(n, m) ``x = x0 + B c`` of the minimiser."""
        return self.x0 + self.S.expand(self.solve(b, C))
