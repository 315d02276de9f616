"""Compiled inner loops of the exact Newton iteration (numba).

Why compiled: the box-constrained step (:func:`box_qp_kernel`) and the exact line
search (:func:`ray_min_kernel`) work on n ≤ a few tens of parameters and a few hundred
rows, so in numpy their cost is the interpreter's: ~25 array calls of ~1 µs per
active-set iteration.  Measured on the 680-row benchmark record (2-core Xeon, numpy
2.4): the nine box QPs of one diagnosis took 0.9 ms in numpy and 40 µs compiled; the
same algorithm, the same answers (tests/estimate/test_newton.py checks them against
scipy's BVLS and a dense scan of the ray).  numba is already a dependency of
python-ins, the reference integrator.

The kernels are plain loops over scalars (no numpy calls that need LAPACK), which keeps
numba's one-time compilation short, and they are cached on disk (``cache=True``): the
first diagnosis after an install compiles them (a few seconds, once), later processes
load them.  Where no cache directory is writable they are compiled once per process.

When they run compiled (issue 13 §2): the same functions also run as plain Python, with
the same answers to the bit (the kernels use only scalar IEEE arithmetic; the diagnoses
of the benchmark records were compared whole).  Loading numba and its cached machine
code costs a process about 0.5–0.9 s of CPU (``import numba`` and its target context,
measured on the 2-core machine), more than a whole small diagnosis spends in these loops
as Python (about 0.3 s on the 1,340-row demo record).  So a process starts in Python and
engages numba (:func:`engage`) once that would have paid: at a call on
:data:`ENGAGE_ROWS` rows or more, or once the kernels have spent :data:`ENGAGE_AFTER_S`
of CPU in Python — the rent-or-buy rule, which never spends more than about twice the
better choice.  A one-off ``faultiso diagnose`` of a test record then never imports
numba; an audit worker or a station loop (``Diagnoser.warm_up``) engages it at once.

The functions here take contiguous float64 arrays; the typed entry points, with their
documentation, are :func:`faultiso.estimate.newton.box_qp` and
:func:`faultiso.estimate.newton.ray_min`.
"""

from __future__ import annotations

import functools
import threading
import time

import numpy as np

#: CPU the kernels may spend as Python in one process before numba is engaged [s]: about the
#: cost of engaging it (``import numba`` and loading the cached kernels: 0.5–0.9 s of CPU on the
#: 2-core machine, `faultiso bench cli`).
ENGAGE_AFTER_S = 0.6
#: A call on at least this many rows engages numba first [rows]: as Python, the class iteration
#: costs about 40 µs per row and call (demo record, 1,340 rows), so such a call alone would cost
#: about what loading does.
ENGAGE_ROWS = 4000

#: The Python functions of every kernel and helper, by name (what numba compiles).
_PYTHON: dict = {}
#: numba's dispatchers of the entry points once engaged, by name.
_COMPILED: dict = {}
_state = {"engaged": False, "python_s": 0.0, "cache": True}
_ENTRIES: set = set()
_engage_lock = threading.Lock()


def _jit(fn):
    """Register a helper the kernels call: a module global that :func:`engage` replaces by its
    numba dispatcher, so that compiled kernels call compiled helpers."""
    _PYTHON[fn.__name__] = fn
    return fn


def _entry(rows_of):
    """Register an entry point (called from outside this module, never by another kernel):
    it runs as Python until numba is engaged, then compiled.  ``rows_of(args)`` is the
    number of rows a call works on, for :data:`ENGAGE_ROWS`."""

    def deco(fn):
        name = fn.__name__
        _PYTHON[name] = fn
        _ENTRIES.add(name)

        @functools.wraps(fn)
        def call(*args):
            if not _state["engaged"]:
                if rows_of(args) < ENGAGE_ROWS and _state["python_s"] < ENGAGE_AFTER_S:
                    t0 = time.thread_time()
                    try:
                        return fn(*args)
                    finally:
                        _state["python_s"] += time.thread_time() - t0
                engage()
            try:
                return _COMPILED[name](*args)
            except OSError:
                # numba could not write its on-disk cache while compiling (a full disk, a
                # file-size limit, a cache directory that turned read-only): compile in
                # memory instead, as where no cache directory is writable at all.
                if not _state["cache"]:
                    raise
                _jit_all(cache=False)
                return _COMPILED[name](*args)

        call.py_func = fn
        return call

    return deco


def engaged() -> bool:
    """Whether the kernels run compiled in this process."""
    return _state["engaged"]


def engage() -> None:
    """From now on, in this process, run the kernels compiled: numba.njit with the on-disk
    cache (without it where no cache directory is writable).  Each kernel is compiled, or
    loaded from the cache, at its first compiled call (:func:`compile_kernels` does all now)."""
    with _engage_lock:
        if _state["engaged"]:
            return
        _jit_all(cache=True)
        _state["engaged"] = True


def _jit_all(cache: bool) -> None:
    """numba.njit every kernel and helper, with the on-disk cache or without it."""
    import numba

    def jit(fn):
        if cache:
            try:
                return numba.njit(cache=True, nogil=True)(fn)
            except RuntimeError:  # numba finds no writable cache location: compile in each process
                pass
        return numba.njit(nogil=True)(fn)

    module = globals()
    for name, fn in _PYTHON.items():
        if name in _ENTRIES:            # an entry point: its wrapper stays, and calls this
            _COMPILED[name] = jit(fn)
        else:                           # a helper: compiled kernels resolve it as a global
            module[name] = jit(fn)
    _state["cache"] = cache


# ----------------------------------------------------------------------------------------
# Small symmetric positive semidefinite solves
# ----------------------------------------------------------------------------------------

@_jit
def _cholesky_solve(a, rhs, x):
    """x = a⁻¹ rhs by Cholesky (a symmetric); False when a is not positive definite.

    The same test as LAPACK's dpotrf: a pivot that is not > 0 stops the factorisation.
    """
    k = rhs.size
    low = np.zeros((k, k))
    for j in range(k):
        s = a[j, j]
        for p in range(j):
            s -= low[j, p] * low[j, p]
        if not s > 0.0:
            return False
        ljj = np.sqrt(s)
        low[j, j] = ljj
        for i in range(j + 1, k):
            t = a[i, j]
            for p in range(j):
                t -= low[i, p] * low[j, p]
            low[i, j] = t / ljj
    for i in range(k):
        t = rhs[i]
        for p in range(i):
            t -= low[i, p] * x[p]
        x[i] = t / low[i, i]
    for i in range(k - 1, -1, -1):
        t = x[i]
        for p in range(i + 1, k):
            t -= low[p, i] * x[p]
        x[i] = t / low[i, i]
    for i in range(k):
        if not np.isfinite(x[i]):
            return False
    return True


@_jit
def _least_norm_solve(a, rhs, x, rcond):
    """x = a⁺ rhs, the least-norm least-squares solution, for symmetric a.

    Cyclic Jacobi rotations (Golub & Van Loan, *Matrix Computations*, 4th ed., §8.5)
    diagonalise a = V Λ Vᵀ; eigenvalues with |λ| ≤ rcond · max |λ| count as zero, as in
    numpy.linalg.lstsq's rcond (for a symmetric matrix the singular values are |λ|).
    O(k³) per sweep, a few sweeps: k is at most the number of parameters.
    """
    k = rhs.size
    w = a.copy()
    v = np.eye(k)
    for _ in range(100):
        off = 0.0
        total = 0.0
        for p in range(k):
            for q in range(k):
                total += w[p, q] * w[p, q]
                if q != p:
                    off += w[p, q] * w[p, q]
        if off <= 1e-30 * total or total == 0.0:
            break
        for p in range(k):
            for q in range(p + 1, k):
                if w[p, q] == 0.0:
                    continue
                theta = (w[q, q] - w[p, p]) / (2.0 * w[p, q])
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                # The rotation of columns p, q, then rows p, q, then V's columns, element by
                # element as written (the same arithmetic compiled or as Python; as Python the
                # slices cost ~k times less than a loop over r).
                wp = w[:, p].copy()
                wq = w[:, q].copy()
                w[:, p] = c * wp - s * wq
                w[:, q] = s * wp + c * wq
                wp = w[p, :].copy()
                wq = w[q, :].copy()
                w[p, :] = c * wp - s * wq
                w[q, :] = s * wp + c * wq
                vp = v[:, p].copy()
                vq = v[:, q].copy()
                v[:, p] = c * vp - s * vq
                v[:, q] = s * vp + c * vq
    lam_max = 0.0
    for i in range(k):
        lam_max = max(lam_max, abs(w[i, i]))
    cut = rcond * lam_max
    coef = np.zeros(k)
    for i in range(k):
        if abs(w[i, i]) > cut:
            t = 0.0
            for r in range(k):
                t += v[r, i] * rhs[r]
            coef[i] = t / w[i, i]
    for r in range(k):
        t = 0.0
        for i in range(k):
            t += v[r, i] * coef[i]
        x[r] = t


@_jit
def _indices(mask, want, idx):
    """Write into idx the i with mask[i] == want, in order; returns how many."""
    k = 0
    for i in range(mask.size):
        if mask[i] == want:
            idx[k] = i
            k += 1
    return k


@_jit
def _solve_block(h, idx, k, rhs, x):
    """Solve h[idx, idx] x = rhs for the first k indices: Cholesky, else least norm.

    Returns True when the block was positive definite (Cholesky succeeded).
    """
    block = np.empty((k, k))
    for p in range(k):
        for q in range(k):
            block[p, q] = h[idx[p], idx[q]]
    if _cholesky_solve(block, rhs, x):
        return True
    _least_norm_solve(block, rhs, x, 1e-12)
    return False


# ----------------------------------------------------------------------------------------
# The box-constrained quadratic program
# ----------------------------------------------------------------------------------------

@_jit
def _objective(h, b, z):
    n = b.size
    f = 0.0
    for i in range(n):
        t = 0.0
        for p in range(n):
            t += h[i, p] * z[p]
        f += z[i] * t - 2.0 * b[i] * z[i]
    return f


@_entry(lambda args: 0)  # n ≤ a few tens: cheap as Python; the CPU rule decides
def box_qp_kernel(h, b, lo, hi, z0, max_iter, warm):
    """The primal active-set method of :func:`faultiso.estimate.newton.box_qp`, compiled."""
    n = b.size
    z = np.empty(n)
    for i in range(n):
        z[i] = min(max(z0[i], lo[i]), hi[i])
    pinned = np.zeros(n, np.bool_)
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, abs(h[i, i]))
        if h[i, i] <= 0.0:
            # A zero diagonal means a zero row and column (H is PSD): the objective is
            # linear in this coordinate, −2bᵢzᵢ, so it goes to the bound b's sign picks.
            pinned[i] = True
            if b[i] != 0.0:
                z[i] = hi[i] if b[i] > 0.0 else lo[i]
        if lo[i] >= hi[i]:
            pinned[i] = True
    idx = np.empty(n, np.int64)
    rhs = np.empty(n)
    sol = np.empty(n)
    if not warm:
        # The unconstrained minimiser over the live coordinates, clipped: a better start
        # when its objective is lower.
        k = _indices(pinned, False, idx)
        if k > 0:
            for p in range(k):
                t = b[idx[p]]
                for i in range(n):
                    if pinned[i]:
                        t -= h[idx[p], i] * z[i]
                rhs[p] = t
            _solve_block(h, idx, k, rhs[:k], sol[:k])
            zu = z.copy()
            for p in range(k):
                i = idx[p]
                zu[i] = min(max(sol[p], lo[i]), hi[i])
            if _objective(h, b, zu) < _objective(h, b, z):
                z = zu
    fixed = np.empty(n, np.bool_)
    zmax = 0.0
    bmax = 0.0
    for i in range(n):
        fixed[i] = pinned[i] or z[i] <= lo[i] or z[i] >= hi[i]
        zmax = max(zmax, abs(z[i]))
        bmax = max(bmax, abs(b[i]))
    tol = 1e-12 * (dmax * (1.0 + zmax) + bmax + 1e-300)
    g = np.empty(n)
    d = np.zeros(n)
    stationary = False
    ray = False
    released = -1
    k = 0
    for _ in range(max_iter):
        for i in range(n):                  # half the gradient, Hz − b
            t = -b[i]
            for p in range(n):
                t += h[i, p] * z[p]
            g[i] = t
        ray = False
        if not stationary:
            k = _indices(fixed, False, idx)
            for i in range(n):
                d[i] = 0.0
            if k > 0:
                for p in range(k):
                    rhs[p] = -g[idx[p]]
                regular = _solve_block(h, idx, k, rhs[:k], sol[:k])
                if not regular:
                    # The least-norm step, and the part of −g the free block cannot reach
                    # (its null space), if any, to follow to a bound.
                    miss2 = 0.0
                    g2 = 0.0
                    gm = 0.0
                    miss = np.empty(k)
                    for p in range(k):
                        t = -rhs[p]
                        for q in range(k):
                            t += h[idx[p], idx[q]] * sol[q]
                        miss[p] = t
                        miss2 += t * t
                        g2 += rhs[p] * rhs[p]
                        gm -= rhs[p] * t
                    # A null-space component: a relative residual far above what rounding
                    # leaves in an ill-conditioned but regular block (ε·cond ≈ 1e-9 at 1e7).
                    if miss2 > 1e-12 * g2 + 1e-300 and gm > 0.0:
                        for p in range(k):
                            sol[p] = -miss[p]
                        ray = True
                dmx = 0.0
                zmx = 0.0
                for p in range(k):
                    d[idx[p]] = sol[p]
                    dmx = max(dmx, abs(sol[p]))
                for i in range(n):
                    zmx = max(zmx, abs(z[i]))
                stationary = (not ray) and dmx <= 1e-14 * (1.0 + zmx)
            else:
                stationary = True
        if stationary:
            # Multipliers of the bounds in the working set must be ≥ 0.
            j = -1
            worst = np.inf
            for i in range(n):
                if fixed[i] and not pinned[i]:
                    mult = g[i] if z[i] <= lo[i] else -g[i]
                    if mult < worst:
                        worst = mult
                        j = i
            if j < 0 or worst >= -tol:
                return z
            fixed[j] = False
            stationary = False
            released = j
            continue
        # Ratio test: the step length at which each moving coordinate meets its bound.
        j = -1
        t_max = np.inf
        for i in range(n):
            if d[i] > 0.0:
                t = (hi[i] - z[i]) / d[i]
            elif d[i] < 0.0:
                t = (lo[i] - z[i]) / d[i]
            else:
                continue
            if t < t_max:
                t_max = t
                j = i
        if j == released and t_max <= 1e-12:
            # Rounding in an ill-conditioned block made the step push the coordinate just
            # released back out through its bound (in exact arithmetic it points inward, its
            # multiplier being negative): minimise along that coordinate alone instead.
            z[j] = min(max(z[j] - g[j] / h[j, j], lo[j]), hi[j])
            fixed[j] = z[j] <= lo[j] or z[j] >= hi[j]
            released = -1
            continue
        released = -1
        if ray and j < 0:
            return z                        # unbounded below: impossible in a finite box
        alpha = t_max if ray else min(1.0, t_max)
        for i in range(n):
            z[i] = min(max(z[i] + alpha * d[i], lo[i]), hi[i])
        if alpha >= t_max:
            z[j] = hi[j] if d[j] > 0.0 else lo[j]
            fixed[j] = True
        else:
            stationary = True               # a full Newton step: stationary on this working set
    return z


# ----------------------------------------------------------------------------------------
# The exact line search along a ray
# ----------------------------------------------------------------------------------------

@_jit
def _dphi(m, r, d, lin, t):
    """φ'(t) = −Σ ψ_M(rᵢ − t dᵢ) dᵢ − lin, with ψ_M(u) = 2 clip(u, −M, M)."""
    s = 0.0
    for i in range(r.size):
        u = r[i] - t * d[i]
        if u > m:
            u = m
        elif u < -m:
            u = -m
        s += 2.0 * u * d[i]
    return -s - lin


@_entry(lambda args: args[1].size)
def ray_min_kernel(m, r, d, lin, t_max, max_kinks):
    """:func:`faultiso.estimate.newton.ray_min` on sorted kinks, compiled.

    Returns (t, status): status 0 with the minimiser t, or 1 when more than
    ``max_kinks`` rows cross ±M in (0, t_max) (the caller brackets the root instead).
    """
    dphi0 = _dphi(m, r, d, lin, 0.0)
    if not dphi0 < 0.0:
        return 0.0, 0
    if _dphi(m, r, d, lin, t_max) <= 0.0:
        return t_max, 0                     # still descending at the end (a full Newton step)
    rows = r.size
    # Each row's first and second crossing of ±M in (0, t_max), and which it is.
    count = 0
    t_first = t_max
    for i in range(rows):
        di = d[i]
        if di == 0.0:
            continue
        tp = (r[i] - m) / di
        tm = (r[i] + m) / di
        if (0.0 < tp < t_max) or (0.0 < tm < t_max):
            count += 1
            for t in (tp, tm):
                if 0.0 < t < t_max and t < t_first:
                    t_first = t
    if count > max_kinks:
        return 0.0, 1
    tau = 0.5 * t_first
    kappa0 = 0.0                            # slope of φ' on the first piece: 2 Σ dᵢ² inside
    kinks = np.empty(2 * count)
    deltas = np.empty(2 * count)
    nk = 0
    for i in range(rows):
        di = d[i]
        d2 = 2.0 * di * di
        inside0 = abs(r[i] - tau * di) <= m
        if inside0:
            kappa0 += d2
        if di == 0.0:
            continue
        tp = (r[i] - m) / di
        tm = (r[i] + m) / di
        ok_p = 0.0 < tp < t_max
        ok_m = 0.0 < tm < t_max
        if not (ok_p or ok_m):
            continue
        sign0 = -d2 if inside0 else d2      # the first crossing: the row leaves or enters
        if ok_p and ok_m:
            kinks[nk] = min(tp, tm)
            deltas[nk] = sign0
            kinks[nk + 1] = max(tp, tm)
            deltas[nk + 1] = -sign0
            nk += 2
        else:
            kinks[nk] = tp if ok_p else tm
            deltas[nk] = sign0
            nk += 1
    order = np.argsort(kinks[:nk], kind="mergesort")
    edge = 0.0
    slope = kappa0
    at_edge = dphi0
    for q in range(nk + 1):
        nxt = kinks[order[q]] if q < nk else t_max
        s = max(slope, 0.0)                 # rounding of the running sum
        at_next = at_edge + s * (nxt - edge)
        if at_next >= 0.0:
            if s <= 0.0:
                return edge, 0
            return min(edge - at_edge / s, nxt), 0
        edge = nxt
        at_edge = at_next
        if q < nk:
            slope += deltas[order[q]]
    return t_max, 0


# ----------------------------------------------------------------------------------------
# Interval endpoints by class iteration
# ----------------------------------------------------------------------------------------

@_entry(lambda args: args[0].shape[0])
def class_endpoint_kernel(a, y, m, gram, cc, f_max, r_start, z_ref, lo, hi, live, max_rounds):
    """The class iteration of :func:`faultiso.estimate.intervals._class_endpoint`, compiled.

    Returns (settled, z, r, μ).  Each round: the frozen-class quadratic zᵀHz − 2bᵀz + k
    at the current classes (H from the Gram matrix less the outlier rows, or from the
    inlier rows when they are fewer), its constrained maximiser z = H⁻¹b + τH⁻¹cᶜ on the
    live coordinates, and the classes re-read at z.
    """
    rows, n = a.shape
    out = np.empty(rows, np.bool_)
    sgn = np.empty(rows)
    for i in range(rows):
        out[i] = abs(r_start[i]) > m
        sgn[i] = np.sign(r_start[i])
    idx = np.empty(n, np.int64)
    nl = _indices(live, True, idx)
    h = np.empty((n, n))
    b = np.empty(n)
    rhs = np.empty(nl)
    sol = np.empty(nl)
    z_c = np.empty(n)
    w = np.empty(n)
    z = np.empty(n)
    r = np.empty(rows)
    v = np.empty(rows)
    sel = np.empty(rows, np.int64)
    for _ in range(max_rounds):
        n_out = 0
        const = 0.0
        for i in range(rows):
            if out[i]:
                n_out += 1
                const += 2.0 * m * sgn[i] * y[i] - m * m
            else:
                const += y[i] * y[i]
        from_outliers = 2 * n_out <= rows
        # Ã is in Fortran order (RobustSystem): the loops below run down its columns.
        ns = 0                              # the rows that H removes (outliers) or adds (inliers)
        for i in range(rows):
            v[i] = m * sgn[i] if out[i] else y[i]
            if out[i] == from_outliers:
                sel[ns] = i
                ns += 1
        sign_h = -1.0 if from_outliers else 1.0
        for p in range(n):
            t = 0.0
            for i in range(rows):
                t += a[i, p] * v[i]
            b[p] = t
            for q in range(p, n):
                t = 0.0
                for s in range(ns):
                    t += a[sel[s], p] * a[sel[s], q]
                h[p, q] = (gram[p, q] if from_outliers else 0.0) + sign_h * t
        for p in range(n):
            for q in range(p):
                h[p, q] = h[q, p]
        for p in range(nl):
            rhs[p] = b[idx[p]]
        _solve_block(h, idx, nl, rhs, sol)
        for j in range(n):
            z_c[j] = z_ref[j]
            w[j] = 0.0
        for p in range(nl):
            z_c[idx[p]] = sol[p]
        for p in range(nl):
            rhs[p] = cc[idx[p]]
        _solve_block(h, idx, nl, rhs, sol)
        for p in range(nl):
            w[idx[p]] = sol[p]
        f_min = const
        qq = 0.0
        finite = True
        for j in range(n):
            f_min -= b[j] * z_c[j]
            qq += cc[j] * w[j]
            finite = finite and np.isfinite(z_c[j]) and np.isfinite(w[j])
        if not (qq > 0.0 and f_max > f_min and finite):
            return False, z, r, 0.0
        tau = np.sqrt((f_max - f_min) / qq)
        for j in range(n):
            z[j] = z_c[j] + tau * w[j]
            if z[j] < lo[j] or z[j] > hi[j]:
                return False, z, r, 0.0
        for i in range(rows):
            r[i] = y[i]
        for p in range(n):
            zp = z[p]
            for i in range(rows):
                r[i] -= a[i, p] * zp
        same = True
        for i in range(rows):
            t = r[i]
            o = abs(t) > m
            s = np.sign(t)
            if o != out[i] or (o and s != sgn[i]):
                same = False
            out[i] = o
            sgn[i] = s
        if same:
            return True, z, r, 1.0 / (2.0 * tau)
    return False, z, r, 0.0


# ----------------------------------------------------------------------------------------
# The Kalman innovations pass of the coloured-noise whitening
# ----------------------------------------------------------------------------------------

@_entry(lambda args: args[5].size)
def filter_run_kernel(phi_tab, q_tab, step_trans, h_tab, step_pos, rows, r_var, use, p0, data, out, s_out):
    """One Kalman innovations pass over a run of :func:`faultiso.model.stochastic.whiten`,
    compiled once numba pays: the pass is sequential in time, 13 states by (columns), and
    as numpy it costs ~10 µs of interpreter overhead per sample and channel — over half of
    a whitened diagnosis (fleet audits, `faultiso bench audit`).

    Whitens the rows ``rows[ch, i]`` of ``data`` into ``out`` (innovation / √s) and their
    innovation variances into ``s_out``; returns Σ log s over the rows used.
    """
    n_ch, m = rows.shape
    cov = p0.copy()
    x = np.zeros((p0.shape[0], data.shape[1]))
    log_det = 0.0
    for i in range(m):
        j = step_trans[i]
        if j >= 0:
            phi = phi_tab[j]
            x = phi @ x
            cov = phi @ cov @ phi.T + q_tab[j]
        hs = h_tab[step_pos[i]]
        for ch in range(n_ch):
            r = rows[ch, i]
            if not use[r]:
                continue
            h = hs[ch]
            ph = cov @ h
            s = np.dot(h, ph) + r_var[r]
            e = data[r] - h @ x
            out[r] = e / np.sqrt(s)
            g = ph / s
            x += np.outer(g, e)
            cov -= np.outer(g, ph)
            s_out[r] = s
            log_det += np.log(s)
    return log_det


def filter_levels(phi_tab, q_tabs, step_trans, h_tab, step_pos, rows, r_var, use, p0s, data, outs, s_outs):
    """:func:`filter_run_kernel` for K process-noise levels of one run at once: ``q_tabs``
    (K, …), ``p0s`` (K, 13, 13), ``outs`` (K, rows, columns) and ``s_outs`` (K, rows) hold
    one level each; the transitions and output rows are the levels' common tables.
    Returns the K sums of log s.

    Compiled (numba engaged, or a call that engages it), the compiled kernel runs once per
    level.  As Python, the K filters advance together through one loop of batched numpy
    products: the pass's cost is the interpreter's, per sample and channel, not the
    arithmetic, so five levels cost 1.8 times one (demo record: 0.116 s against 0.064 s of
    CPU).  The arithmetic is the kernel's, level by level; its time counts toward
    :data:`ENGAGE_AFTER_S` as the kernel's does.
    """
    k_levels = len(q_tabs)
    if (k_levels == 1 or _state["engaged"] or rows.size >= ENGAGE_ROWS
            or _state["python_s"] >= ENGAGE_AFTER_S):
        return np.array([filter_run_kernel(phi_tab, q_tabs[k], step_trans, h_tab, step_pos, rows, r_var, use,
                                           p0s[k], data, outs[k], s_outs[k]) for k in range(k_levels)])
    t0 = time.thread_time()
    try:
        n_ch, m = rows.shape
        cov = np.array(p0s, dtype=float)                        # (K, 13, 13)
        x = np.zeros((k_levels, p0s.shape[1], data.shape[1]))   # (K, 13, columns)
        log_det = np.zeros(k_levels)
        for i in range(m):
            j = step_trans[i]
            if j >= 0:
                phi = phi_tab[j]
                x = phi @ x
                cov = phi @ cov @ phi.T + q_tabs[:, j]
            hs = h_tab[step_pos[i]]
            for ch in range(n_ch):
                r = rows[ch, i]
                if not use[r]:
                    continue
                h = hs[ch]
                ph = cov @ h                                    # (K, 13)
                sv = ph @ h + r_var[r]                          # (K,)
                e = data[r] - h @ x                             # (K, columns)
                outs[:, r] = e / np.sqrt(sv)[:, None]
                g = ph / sv[:, None]
                x += g[:, :, None] * e[:, None, :]
                cov -= g[:, :, None] * ph[:, None, :]
                s_outs[:, r] = sv
                log_det += np.log(sv)
        return log_det
    finally:
        _state["python_s"] += time.thread_time() - t0


def compile_kernels() -> None:
    """Engage numba and compile every kernel now (or load it from numba's cache), on a
    2-parameter problem.

    numba compiles a function, and everything it calls, at its first call; a caller that
    must not pay that inside a timed section (an audit worker under a per-record time
    limit, a station loop's first test) calls this first.
    """
    engage()
    h = np.array([[2.0, 1.0], [1.0, 1.0]])
    ones = np.ones(2)
    box_qp_kernel(h, ones, -ones, ones, np.zeros(2), 20, False)
    ray_min_kernel(1.0, ones, ones, 0.0, 1.0, 4096)
    a = np.asfortranarray(np.eye(2))             # RobustSystem keeps Ã in Fortran order
    class_endpoint_kernel(a, ones, 1.0, a.T @ a, ones, 4.0, ones, np.zeros(2), -4.0 * ones, 4.0 * ones,
                          np.ones(2, np.bool_), 2)
    eye = np.eye(13)[None]
    filter_run_kernel(eye, eye * 0.0, np.zeros(2, np.int64), np.ones((1, 1, 13)), np.zeros(2, np.int64),
                      np.arange(2, dtype=np.int64)[None], ones, np.ones(2, np.bool_), np.eye(13),
                      np.ones((2, 2)), np.zeros((2, 2)), np.zeros(2))
