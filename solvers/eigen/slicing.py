"""Spectrum slicing: the eigenvalues of ``A~`` band by band, counted exactly by inertia.

(Vallet & Levy 2008, "Spectral geometry processing with manifold harmonics".) The
spectrum is cut into consecutive bands ``[c_0, c_1), [c_1, c_2), ...`` (``c_0 = -inf``).
For band ``j`` a shift ``sigma_j`` inside the band (the first one by inertia so that about
half the band lies below it, the later ones from the eigenvalue density seen so far) is
factorised (:class:`solvers.ldlt.ShiftedLDLT`) and block Lanczos
(:class:`solvers.eigen.lanczos.BlockLanczos`) on ``(A~ - sigma_j I)^-1`` converges the
eigenvalues around it. The band is accepted only when the inertia at its upper cut
``c_{j+1}``, put in a gap of the converged values, says it holds exactly the converged
eigenvalues found in it: ``N(c_{j+1}) - N(c_j)``.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..ldlt import ShiftedLDLT, SingularShift
from .lanczos import BlockLanczos
from .pencil import norm_est, spmm

__all__ = ["RESTART", "KEEP", "SOLVES", "CONV", "with_full_diagonal", "bands", "band",
           "choose_cut"]

DEBUG = False
RESTART = 3.0  # Krylov-Schur restart length / band size
KEEP = 1.5  # Ritz vectors kept at a restart / band size
SOLVES = 16  # solve budget of a band / band size
#: a band's residuals must be this fraction of the tolerance (room for the final
#: Rayleigh-Ritz), unless they cannot get there (their round-off floor)
MARGIN = 0.25
CONV = 0.2  # a Ritz pair has converged at a residual <= CONV * tol * ||A~||


def with_full_diagonal(At):
    """``A~`` on the pattern of ``A~ + I`` (every diagonal entry stored, for the shifts).

    The diagonal is computed as ``(a + 1) - 1``, as it always was: that changes its last
    bits, and with them every Lanczos run, so it stays (the results are compared with
    earlier runs to round-off)."""
    n = At.shape[0]
    K = (At + sp.eye(n, format="csc")).tocsc()
    K.sum_duplicates()
    K.sort_indices()
    cols = np.repeat(np.arange(n), np.diff(K.indptr))
    dpos = np.flatnonzero(K.indices == cols)
    assert dpos.size == n
    K.data[dpos] -= 1.0
    return K


def bands(At, r, tol, progress, band_size=None, block=None, seed=0, info=None, mass_total=None):
    """``(lam, Psi, normA)``: the ``r`` smallest eigenpairs of the scaled ``A~`` (one
    connected component), band by band, after a final Rayleigh-Ritz step on all of them;
    ``mass_total = trace(M)`` places the first shift by Weyl's law."""
    n = At.shape[0]
    normA = norm_est(At)
    stats = dict(bands=0, factorizations=0, solves=0, retries=0, krylov_dims=[], band_sizes=[])
    if normA == 0.0:  # A == 0: every vector is an eigenvector with eigenvalue 0
        Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((n, r)))
        stats["orthonormality"] = float(np.max(np.abs(Q.T @ Q - np.eye(r))))
        if info is not None:
            info.update(stats)
        return np.zeros(r), Q, normA
    if mass_total is None:
        mass_total = float(n)
    fac = ShiftedLDLT(with_full_diagonal(At))
    stats["backend"] = fac.backend
    rng = np.random.default_rng(seed)
    # band size: large bands have fewer slowly converging edges and need fewer
    # factorisations; the restarted Krylov basis (RESTART * band) must fit in
    # ~500 MB
    kb_mem = int(6e7 // max(n, 1) / RESTART)
    kb_nom = int(band_size) if band_size else int(max(10, min(max(30, (2 * r) // 3), 200, kb_mem)))
    b = int(block) if block else int(min(12, max(4, kb_nom // 8)))
    b = max(1, min(b, n // 4 if n >= 8 else 1))
    res_tol_abs = tol * normA  # acceptance, absolute in eigenvalue units

    def factor(sigma):
        for attempt in range(8):
            try:
                stats["factorizations"] += 1
                return sigma, fac.factor(sigma)
            except SingularShift:  # hit an eigenvalue / zero pivot: nudge
                sigma = sigma + (attempt + 1) * 1e-8 * max(abs(sigma), 1e-6 * normA)
        raise RuntimeError(f"spectrum slicing: could not factorise A~ - sigma I near sigma={sigma:.6e}")

    # A is PSD: no eigenvalue below a small negative shift
    s0, (_, n0) = factor(-1e-6 * normA)
    if n0 != 0:
        raise ValueError(
            f"A is not positive semidefinite: A~ - sigma I has {n0} negative pivots at sigma={s0:.3e} < 0")
    lam_acc, vec_acc = [], []
    count = 0  # exact number of eigenvalues below c_lo (inertia)
    c_lo = -np.inf  # lower end of the current band
    density = None
    while count < r:
        need = r - count
        if density is None:
            # first band, centred by the inertia: about kb/2 eigenvalues below
            # sigma.  Initial guess from Weyl's law for surfaces,
            # N(lam) ~ trace(M) lam / (4 pi), corrected by the counts.
            kb = min(kb_nom, need + max(4, need // 8)) if need < 1.5 * kb_nom else kb_nom
            target = max(1.0, 0.5 * kb)
            sigma = 4.0 * np.pi * target / max(mass_total, np.finfo(float).tiny)
            for _ in range(6):
                sigma, fs = factor(sigma)
                if 0.3 * kb <= fs[1] <= 0.7 * kb or (fs[1] <= 0.7 * kb and sigma > 0.5 * normA):
                    break
                sigma *= target / fs[1] if fs[1] > 0 else 4.0
            d = sigma
        else:
            kb = need + max(6, need // 8) if need + max(6, need // 8) <= 1.5 * kb_nom else kb_nom
            d = 0.5 * kb / density
            sigma, fs = factor(c_lo + d)
            d = sigma - c_lo
        out = None
        m_budget = int(max(SOLVES * max(kb, kb_nom) + 4 * b, 16 * b))  # solves per band
        for attempt in range(4):
            out = band(At, factor, fs, sigma, d, c_lo, count, need, kb, b, res_tol_abs,
                        normA, m_budget, rng, stats)
            if out is not None:
                break
            # Krylov budget exhausted: a narrower band, a larger budget
            stats["retries"] += 1
            m_budget = int(1.5 * m_budget)
            kb = max(4, kb // 2)
            d *= 0.5
            sigma, fs = factor((c_lo if np.isfinite(c_lo) else 0.0) + d)
        if out is None:
            raise RuntimeError(
                f"spectrum slicing: block Lanczos did not converge in the band above "
                f"{(c_lo if np.isfinite(c_lo) else 0.0):.6e} (found {count} of {r} eigenpairs)")
        lam_b, Y_b, c_next, n_next = out
        lam_acc.append(lam_b)
        vec_acc.append(Y_b)
        stats["band_sizes"].append(int(lam_b.size))
        # Weyl: the counting function of a surface grows linearly in lambda,
        # so the cumulative density is a stable estimate for the next band
        if c_next > 0 and n_next > 0:
            density = n_next / c_next
        elif density is None:
            density = 1.0 / max(abs(c_next), 1e-14 * normA)
        count = n_next
        c_lo = c_next
        stats["bands"] += 1
        if progress is not None:
            progress(min(count, r), r)
    lam = np.concatenate(lam_acc)
    Psi = np.concatenate(vec_acc, axis=1) if len(vec_acc) > 1 else vec_acc[0]
    order = np.argsort(lam, kind="stable")[:r]
    lam = lam[order]
    Psi = np.asfortranarray(Psi[:, order])
    # Rayleigh-Ritz on the computed (invariant to ~tol) subspace: orthonormal
    # to machine precision, eigenvalues unchanged to ~tol^2
    G = Psi.T @ Psi
    Hm = Psi.T @ spmm(At, Psi)
    try:
        lam, Z = sla.eigh(0.5 * (Hm + Hm.T), 0.5 * (G + G.T))
    except np.linalg.LinAlgError:
        raise RuntimeError("spectrum slicing: computed eigenvectors are linearly dependent") from None
    Psi = Psi @ Z
    # Gram matrix of the result (Psi Z)^T (Psi Z) = Z^T G Z, without another n r^2 product
    stats["orthonormality"] = float(np.max(np.abs(Z.T @ G @ Z - np.eye(r))))
    if info is not None:
        info.update(stats)
    return lam, Psi, normA


def band(At, factor, fs, sigma, d, lo, count, need, kb, b, res_tol_abs, normA,
          m_budget, rng, stats):
    """All eigenvalues in [lo, c_next) for the shift sigma = lo + d.

    ``fs = (solve, N(sigma))`` is the factorisation of ``A~ - sigma I``;
    exactly ``count`` eigenvalues lie below ``lo`` (``lo = -inf``, ``count =
    0`` for the first band, then ``d`` is the distance to 0), so exactly
    ``N(sigma) - count`` lie in [lo, sigma).  Once those and a contiguous run
    of eigenvalues above ``sigma`` have converged, a cut ``c_next`` is put in a
    gap of the converged values, ``A~ - c_next I`` is factorised, and the band
    is accepted when exactly ``N(c_next) - count`` converged Ritz values lie in
    [lo, c_next).

    Returns ``(lam, Y, c_next, N(c_next))`` or ``None`` if the Krylov budget
    ran out.

    Convergence: a Ritz pair with ``T y = theta y + Q_next R s`` has
    ``(A~ - lam) y = -(A~ - sigma) Q_next R s / theta``, so its residual is
    known from ``(A~ - sigma) Q_next`` (b sparse products) without forming
    ``y``; the accepted pairs are checked explicitly.
    """
    n = At.shape[0]
    solve, n_sigma = fs
    n_lower = n_sigma - count  # eigenvalues in [lo, sigma)

    def apply_T(X):
        stats["solves"] += X.shape[1]
        return solve(X)

    # restart length (Krylov-Schur); at most ~500 MB of basis vectors
    m_rst = int(max(RESTART * kb, 8 * b, kb + 4 * b))
    m_rst = int(max(min(m_rst, 6e7 // max(n, 1)), 4 * b))
    m_rst = max(min(m_rst, n - 2 * b), b)
    p_keep = int(min(m_rst - 2 * b, max(KEEP * kb, 2 * b)))
    lz = BlockLanczos(apply_T, n, b, m_rst, rng)
    gap_tol = max(100.0 * res_tol_abs, 1e-10 * normA)
    min_k = max(b, min(kb, m_rst - b))
    c_next = n_next = None
    solves0 = stats["solves"]
    # convergence is judged by the eigen-residual in lambda units, which the
    # Lanczos relation gives without forming Ritz vectors: for T y = theta y +
    # Q_next R s, (A~ - lam) y = -(A~ - sigma) Q_next R s / theta
    res_conv = CONV * res_tol_abs
    last = None
    while True:
        used = stats["solves"] - solves0
        if lz.full:
            if lz.m + lz.b > n or used >= m_budget or p_keep < b:
                return None
            theta_l, S_l = last if last is not None else lz.ritz()[:2]
            keep = np.sort(np.argsort(-np.abs(theta_l))[:p_keep])
            lz.restart(S_l[:, keep], theta_l[keep])
        last = None
        lz.step()
        if lz.k < min_k and not lz.full:
            continue
        theta, S, RS = lz.ritz()
        last = (theta, S)
        ok = theta != 0
        lam = np.full(theta.shape, np.inf)
        lam[ok] = sigma + 1.0 / theta[ok]
        Qn = lz.next_block
        Z = spmm(At, Qn) - sigma * Qn
        GZ = Z.T @ Z
        res_lam = np.full(theta.shape, np.inf)
        res_lam[ok] = np.sqrt(np.maximum(np.einsum("ij,ik,kj->j", RS[:, ok], GZ, RS[:, ok]), 0.0)) / np.abs(theta[ok])
        conv = ok & (res_lam <= res_conv)
        fin = np.isfinite(lam)
        if DEBUG:
            print(f"  k={lz.k} sigma={sigma:.5g} nconv={int(conv.sum())}")
        # ---- converged values, contiguous from the lower end of the band ----
        low = (lam >= lo) & (lam < sigma)
        if not np.all(conv[low]) or np.count_nonzero(low) < n_lower:
            continue
        up = np.flatnonzero((lam >= sigma) & fin)
        up = up[np.argsort(lam[up])]
        bad = np.flatnonzero(~conv[up])
        p = int(bad[0]) if bad.size else up.size
        Cw = np.concatenate([np.sort(lam[low]), lam[up[:p]]])
        nxt = lam[up[p]] if p < up.size else np.inf
        base = sigma
        if Cw.size == 0 and not np.isfinite(lo):
            continue
        if c_next is not None and np.min(np.abs(lam[fin] - c_next), initial=np.inf) < 0.5 * gap_tol:
            c_next = n_next = None  # a Ritz value moved onto the cut: choose another
        if c_next is None:
            relaxed = used >= 0.75 * m_budget
            c_try = choose_cut(Cw, nxt, base, lo, d, need, gap_tol,
                                final=(kb >= need and not relaxed))
            if c_try is None:
                continue  # no usable gap yet: more Ritz values have to converge
            c_next, (_, n_next) = factor(c_try)
            if np.min(np.abs(lam[fin] - c_next), initial=np.inf) < 0.5 * gap_tol:
                c_next = n_next = None
                continue
        # ---- verify the count in [lo, c_next) with the inertia ----
        sel = conv & (lam < c_next) & (lam >= lo)
        n_found = int(np.count_nonzero(sel))
        n_true = n_next - count
        if n_found < n_true:
            continue  # an eigenvalue below the cut has not converged yet
        if n_found > n_true:
            raise RuntimeError(
                f"spectrum slicing: {n_found} converged Ritz values in [{lo:.6e}, {c_next:.6e}) "
                f"but the inertia says there are {n_true} eigenvalues")
        idx = np.flatnonzero(sel)
        idx = idx[np.argsort(lam[idx])]
        Y = lz.vectors(S[:, idx])
        lam_sel = lam[idx]
        rn = np.linalg.norm(spmm(At, Y) - Y * lam_sel[None, :], axis=0)
        if np.any(rn > MARGIN * res_tol_abs):  # margin for the final Rayleigh-Ritz
            # the estimate was off (inexact solves): converge further
            stats["residual_retries"] = stats.get("residual_retries", 0) + 1
            if DEBUG:
                bad = np.argsort(-rn)[:3]
                print(f"  residual retry at sigma={sigma:.5g}: worst lam={lam_sel[bad]} "
                      f"rn/thr={rn[bad] / (MARGIN * res_tol_abs)}")
            res_conv *= min(0.5, 0.5 * MARGIN * res_tol_abs / float(np.max(rn)))
            if res_conv >= 1e-8 * res_tol_abs:
                continue
            if np.any(rn > res_tol_abs):
                raise RuntimeError(
                    f"spectrum slicing: relative residual {rn.max() / normA:.3e} above tol at "
                    f"shift {sigma:.6e}")
            # the residuals are at their round-off floor (the shift-invert solves' accuracy,
            # e.g. 5e-11 on the 164k icosphere without CHOLMOD), inside the tolerance but
            # not its margin: accepted; the final residual check still judges the result
            stats["residual_floor"] = max(stats.get("residual_floor", 0.0), float(rn.max() / normA))
        stats["krylov_dims"].append(int(lz.k))
        if DEBUG:
            print(f"band: sigma={sigma:.6g} lo={lo:.6g} c_next={c_next:.6g} found={lam_sel.size} "
                  f"K={lz.k} solves={stats['solves'] - solves0} restarts={lz.restarts} second={lz.n_second}")
        return lam_sel, Y, c_next, n_next


def choose_cut(Cw, nxt, base, lo, d, need, gap_tol, final=False):
    """A cut point in a gap of the converged values ``Cw`` (ascending).

    ``Cw`` holds every eigenvalue of the band from its lower end up to
    ``Cw[-1]`` (if nothing was missed; the inertia check decides), ``nxt`` is
    the next, unconverged Ritz value; the gap towards it is a last resort.
    ``base`` is the shift, ``d`` its distance to the lower end of the band.
    ``final``: the band is meant to reach the need-th eigenvalue, do not cut
    before it.  Returns None when no acceptable cut exists yet.
    """
    pad = 0
    if Cw.size == 0:
        Cw = np.array([lo])  # nothing in [lo, ...) converged yet: measure from lo
        pad = 1
    ext = np.append(Cw, nxt)
    gaps = np.diff(ext)
    with np.errstate(invalid="ignore"):
        gpt = 0.5 * (ext[1:] + ext[:-1])
    dd = d
    if not np.isfinite(nxt):
        gaps[-1] = np.inf
        gpt[-1] = Cw[-1] + max(gap_tol, 0.5 * dd)
    # never cut much further than the band was meant to reach
    gpt[-1] = min(gpt[-1], max(base + 1.2 * dd, Cw[-1] + gap_tol))
    valid = gaps > gap_tol
    inner = valid.copy()
    inner[-1] = False
    idx = np.arange(gaps.size)
    if Cw.size - pad >= need:
        # final band: the first gap above the need-th eigenvalue of the band
        cand = np.flatnonzero(inner & (idx >= need - 1 + pad))
        if not cand.size:
            cand = np.flatnonzero(valid & (idx >= need - 1 + pad))
        return float(gpt[cand[0]]) if cand.size else None
    if final:
        return None
    # the highest gap of decent size in the upper part of the band
    spacing = (Cw[-1] - Cw[0]) / max(Cw.size - 1, 1)
    upper = inner & (gpt >= base + 0.3 * dd)
    good = upper & (gaps >= 0.3 * spacing)
    if np.any(good):
        return float(gpt[np.flatnonzero(good)[-1]])
    if np.any(upper) and Cw[-1] >= base + 0.5 * dd:
        cand = np.flatnonzero(upper)
        return float(gpt[cand[np.argmax(gaps[cand] * (1.0 + 1e-3 * np.arange(cand.size)))]])
    if valid[-1] and gpt[-1] >= base + 0.3 * dd:
        return float(gpt[-1])
    return None
