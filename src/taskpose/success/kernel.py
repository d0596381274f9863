"""Compiled kernels of the success model: the wrapped product Gaussian (paper Sec. 3.1).

The paper's estimator (eq. prob_grasp) is a Nadaraya-Watson ratio with the
product kernel of eq. G6D: a Gaussian G(u) = exp(-u²/2) on each translation
and, on each rotation component, the Gaussian summed over its 2π periodic
copies (the wrapped normal). Normalising constants cancel in the ratio, so
the kernels here leave them out (per axis the same constant for every pair).

Every rotation axis is evaluated in one of four exact forms, chosen per
bandwidth ``h`` by :func:`plan_axes`:

``PLAIN``
    a plain Gaussian, when no pair can see a copy: all differences lie in
    (-span, span) with span < π, and the nearest copy weighs
    exp(-4π(π - span)/(2h²)) < 1e-12 of the main term.
``WRAP``
    Δ wrapped into [-π, π), then the copies j = ±1, ±2, ... added until one
    weighs less than 1e-12 of the main term (scalar kernels; the rest are
    smaller still), or in the vectorised kernels j = ±1 (h <= 1.15 rad: ±2
    weigh < 1e-13) or ±1, ±2 (h <= H_FOURIER: the first copy left out, ±3,
    weighs < 1.4e-13 of the main term).
``FOURIER``
    for h > ``H_FOURIER``, where many copies overlap: the theta-series form of
    the same sum, Σ_j exp(-(Δ+2πj)²/(2h²)) ∝ 1 + 2 Σ_k exp(-k²h²/2) cos(kΔ),
    truncated where its terms fall below 1e-17 (scalar kernels), or the direct
    sum over j = 0, ±1, ..., ±13 (vectorised kernels; see ``_wrap_axis``).
``CONST``
    for h >= ``H_CONST`` that series is 1 to double precision: the axis drops out.

Two vectorised variants sum all pairs: ``plain`` (every axis PLAIN or CONST:
one exponential per pair) and ``wrapped`` (rotations with their copies). In
the wrapped kernel the copies of an axis are products with the main term,
exp(-(d+2πk)²/2h²) = exp(-d²/2h²)·exp(-2πkd/h²)·exp(-(2πk)²/2h²), so the pair
still takes a single exponential of all axes' exponents; for 0.2565 <= h <= 2
rad the factors exp(±2πd/h²) separate further into per-sample and per-query
exponentials (see ``_wrap_axis``): no exponential per copy at all. Other
bandwidths (a full-circle rotation narrower than 0.2565 rad or wider than 2
rad) take a slower exact form with one exponential per copy. The
neighbour-grid kernel has a vectorised plain branch and a scalar branch for
any other forms (``_pair_general``, with the theta series for FOURIER axes).

The LOO kernels also return the derivatives of every sum with respect to the
log-bandwidths, computed in the same pass, for the L-BFGS bandwidth search.
All loops run in parallel over queries (numba ``prange``); the exponential is a
branch-free polynomial (relative error < 1e-15) so the inner loops vectorise.

Large sample sets use the kernel's locality (:func:`loo_sums_local`): samples
are binned on a grid over the two most local scaled axes, successes and
failures apart, and sorted along a third, so each query visits only the
samples within a scaled (Mahalanobis) distance ``radius`` of it; pairs beyond
the radius are dropped. Dropping kernel mass W_drop moves p by at most
W_drop / (W_in + W_drop). Where the samples' density is locally uniform (nearly
so within a query's radius: the sampling designs, ``taskpose.sampling.procedure``,
draw from smooth densities over the task's limits), that share is the Gaussian
tail P(χ²_d > r²) / P(χ²_d <= r²) over the d local axes, largest at d = 6;
:func:`radius_for_budget` inverts it (r = 4.74 for a share of 1e-3; the model
takes a margin for sparse neighbourhoods, see ``SuccessModel``). The
guaranteed bound, (pairs dropped) · exp(-r²/2) / W_in, is far looser. The
model measures the real effect on a subset against the exact sums
(``SuccessModel.cutoff_effect_``).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["PLAIN", "WRAP", "FOURIER", "CONST", "H_FOURIER", "H_CONST", "COPY_TOL",
           "plan_axes", "loo_sums", "predict_sums", "loo_sums_local", "predict_sums_local",
           "wrapped_gaussian", "radius_for_budget"]

PLAIN, WRAP, FOURIER, CONST = 0, 1, 2, 3
COPY_TOL = 1e-12          # a periodic copy is dropped only below this fraction of the main term
LN_COPY = math.log(1.0 / COPY_TOL)
H_FOURIER = 2.0           # rad; above it the theta series needs fewer terms than the direct sum
H_CONST = 8.7             # rad; 2·exp(-h²/2) < 1e-16: the wrapped kernel is flat
_KMAX = 8                 # Fourier terms needed at h = H_FOURIER: exp(-k²h²/2) < 1e-17 for k >= 5
_TWO_PI = 2.0 * math.pi
_FM = {"reassoc", "contract", "nsz", "arcp"}   # no finite-math assumptions: underflow to 0 is data
_NB = dict(fastmath=_FM, cache=True)


@intrinsic
def _bits_to_f64(typingctx, x):
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@nb.njit(inline="always", **_NB)
def _exp_neg(x):
    """exp(x) for x <= 0, as a polynomial that LLVM vectorises (libm's exp does not).

    Cody-Waite reduction x = n·ln2 + r, |r| <= ln2/2, degree-12 Taylor series
    (relative error < 1e-15), then 2^n built from its exponent bits. Values
    below exp(-708) return 0 (they would be subnormal).
    """
    t = x * 1.4426950408889634
    n = np.floor(t + 0.5)
    r = (x - n * 0.6931471803691238) - n * 1.9082149292705877e-10
    p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6 + r * (1.0 / 24 + r * (1.0 / 120 + r * (
        1.0 / 720 + r * (1.0 / 5040 + r * (1.0 / 40320 + r * (1.0 / 362880 + r * (
            1.0 / 3628800 + r * (1.0 / 39916800 + r * (1.0 / 479001600))))))))))))
    ni = np.int64(max(n, -1022.0))
    s = _bits_to_f64((ni + 1023) << 52)
    return p * s if x > -708.0 else 0.0


def plan_axes(h, span):
    """Choose the exact evaluation form of each axis (module docstring).

    Parameters
    ----------
    h : (6,) float, bandwidths (m, rad)
    span : (6,) float, the largest |θ_i - θ_j| that can occur on each axis
        (max - min over all samples and queries involved)

    Returns
    -------
    modes : (6,) int64, one of PLAIN, WRAP, FOURIER, CONST per axis
    """
    h = np.asarray(h, dtype=np.float64)
    modes = np.zeros(6, dtype=np.int64)
    for k in range(3, 6):
        if h[k] >= H_CONST:
            modes[k] = CONST
        elif h[k] > H_FOURIER:
            modes[k] = FOURIER
        elif span[k] < np.pi and 4 * np.pi * (np.pi - span[k]) / (2 * h[k] ** 2) >= LN_COPY:
            modes[k] = PLAIN
        else:
            modes[k] = WRAP
    return modes


def _fourier_coefs(h, modes):
    """exp(-k²h²/2), k = 1.._KMAX, per FOURIER axis (zeros elsewhere)."""
    c = np.zeros((6, _KMAX))
    k = np.arange(1, _KMAX + 1)
    for a in range(6):
        if modes[a] == FOURIER:
            c[a] = np.exp(-0.5 * (k * h[a]) ** 2)
    return c


def wrapped_gaussian(d, h):
    """Σ_j exp(-(d + 2πj)²/(2h²)) by the same exact rules as the kernels (NumPy, for checks).

    Parameters
    ----------
    d : array-like, rad; h : float, rad

    Returns
    -------
    ndarray like ``d``; for h > H_FOURIER scaled by √(2π)/h (the theta series).
    """
    d = np.asarray(d, dtype=np.float64)
    out = np.empty(d.shape)
    flat, res = d.ravel(), out.ravel()
    for n in range(flat.size):
        res[n] = _rot_factor_py(flat[n], h)
    return out


def _rot_factor_py(d, h):
    mode = WRAP if h <= H_FOURIER else (FOURIER if h < H_CONST else CONST)
    coef = _fourier_coefs(np.full(6, h), np.full(6, mode))[3]
    a, f, _ = _rot_factor(d, h, mode, coef)
    return math.exp(-0.5 * a) * f


# ----------------------------------------------------------------------------- per-pair pieces

@nb.njit(inline="always", **_NB)
def _rot_factor(d, h, mode, coef):
    """One rotation axis of eq. G6D for difference ``d`` (rad).

    Returns (a, f, g): the main-term exponent a = (d/h)² (0 when the form has
    none), the multiplicative factor f, and g = ∂ log(kernel)/∂ log h.
    """
    if mode == WRAP:
        d = d - _TWO_PI * np.floor((d + np.pi) / _TWO_PI)
        inv2h2 = 0.5 / (h * h)
        a = d * d / (h * h)
        s = 1.0
        gs = a
        ad = abs(d)
        for j in range(1, 64):
            dn = ad - _TWO_PI * j          # the copy on the near side of the seam
            dp = ad + _TWO_PI * j
            e1 = math.exp(-(dn * dn - d * d) * inv2h2)
            e2 = math.exp(-(dp * dp - d * d) * inv2h2)
            s += e1 + e2
            gs += (e1 * dn * dn + e2 * dp * dp) / (h * h)
            if e1 < COPY_TOL * 1e-2:
                break
        return a, s, gs / s
    if mode == FOURIER:
        c1 = math.cos(d)
        ckm, ck = 1.0, c1
        f = 1.0
        df = 0.0
        h2 = h * h
        for k in range(1, coef.shape[0] + 1):
            e = coef[k - 1]
            f += 2.0 * e * ck
            df += -2.0 * k * k * h2 * e * ck
            ckm, ck = ck, 2.0 * c1 * ck - ckm
        return 0.0, f, df / f
    return 0.0, 1.0, 0.0    # CONST


# ----------------------------------------------------------------------------- exact O(N·M) kernels

@nb.njit(inline="always", **_NB)
def _acc7(Z, lo, hi, z0, z1, z2, z3, z4, z5):
    # Deliberate specialisation: six plain axes unrolled by hand, no loop over axes, so the inner loop vectorises
    s = 0.0
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    g3 = 0.0
    g4 = 0.0
    g5 = 0.0
    for j in range(lo, hi):
        u0 = Z[0, j] - z0
        u1 = Z[1, j] - z1
        u2 = Z[2, j] - z2
        u3 = Z[3, j] - z3
        u4 = Z[4, j] - z4
        u5 = Z[5, j] - z5
        a0 = u0 * u0
        a1 = u1 * u1
        a2 = u2 * u2
        a3 = u3 * u3
        a4 = u4 * u4
        a5 = u5 * u5
        w = _exp_neg(-0.5 * (a0 + a1 + a2 + a3 + a4 + a5))
        s += w
        g0 += w * a0
        g1 += w * a1
        g2 += w * a2
        g3 += w * a3
        g4 += w * a4
        g5 += w * a5
    return s, g0, g1, g2, g3, g4, g5


@nb.njit(parallel=True, **_NB)
def _loo_plain(Z, npos, rows, out):
    """LOO sums at samples ``rows``, every axis PLAIN or CONST. Z (6, N) = θ/h, positives first."""
    n = Z.shape[1]
    for r in nb.prange(rows.shape[0]):
        i = rows[r]
        z0, z1, z2, z3, z4, z5 = Z[0, i], Z[1, i], Z[2, i], Z[3, i], Z[4, i], Z[5, i]
        # the sample itself is skipped by splitting the loop, not subtracted (no cancellation)
        if i < npos:
            a = _acc7(Z, 0, i, z0, z1, z2, z3, z4, z5)
            b = _acc7(Z, i + 1, npos, z0, z1, z2, z3, z4, z5)
            c = _acc7(Z, npos, n, z0, z1, z2, z3, z4, z5)
            for k in range(7):
                out[r, k] = a[k] + b[k]
                out[r, 7 + k] = c[k]
        else:
            a = _acc7(Z, 0, npos, z0, z1, z2, z3, z4, z5)
            b = _acc7(Z, npos, i, z0, z1, z2, z3, z4, z5)
            c = _acc7(Z, i + 1, n, z0, z1, z2, z3, z4, z5)
            for k in range(7):
                out[r, k] = a[k]
                out[r, 7 + k] = b[k] + c[k]


@nb.njit(inline="always", **_NB)
def _acc2(Z, lo, hi, z0, z1, z2, z3, z4, z5):
    # _acc7 without the derivatives: prediction does not pay for them (a loop of its own, deliberately)
    s = 0.0
    s2 = 0.0
    for j in range(lo, hi):
        u0 = Z[0, j] - z0
        u1 = Z[1, j] - z1
        u2 = Z[2, j] - z2
        u3 = Z[3, j] - z3
        u4 = Z[4, j] - z4
        u5 = Z[5, j] - z5
        w = _exp_neg(-0.5 * (u0 * u0 + u1 * u1 + u2 * u2 + u3 * u3 + u4 * u4 + u5 * u5))
        s += w
        s2 += w * w
    return s, s2


@nb.njit(parallel=True, **_NB)
def _predict_plain(Zq, Z, npos, out):
    """Prediction sums (Σ_pos w, Σ_neg w, Σ w²) at queries Zq (6, M), all axes PLAIN/CONST."""
    n = Z.shape[1]
    for i in nb.prange(Zq.shape[1]):
        z0, z1, z2, z3, z4, z5 = Zq[0, i], Zq[1, i], Zq[2, i], Zq[3, i], Zq[4, i], Zq[5, i]
        sp, sp2 = _acc2(Z, 0, npos, z0, z1, z2, z3, z4, z5)
        sn, sn2 = _acc2(Z, npos, n, z0, z1, z2, z3, z4, z5)
        out[i, 0] = sp
        out[i, 1] = sn
        out[i, 2] = sp2 + sn2


@nb.njit(inline="always", **_NB)
def _pair_general(X, j, x, h, modes, coef, g):
    """Weight of sample j for query x (raw θ), any modes; fills g (6,) with ∂log w/∂log h."""
    q = 0.0
    f = 1.0
    for k in range(6):
        d = X[k, j] - x[k]
        if modes[k] == PLAIN:
            a = (d / h[k]) ** 2
            q += a
            g[k] = a
        elif modes[k] == CONST:
            g[k] = 0.0
        else:
            a, fk, gk = _rot_factor(d, h[k], modes[k], coef[k])
            q += a
            f *= fk
            g[k] = gk
    return math.exp(-0.5 * q) * f


@nb.njit(inline="always", **_NB)
def _wrap_axis(dr, e, f, pq, pinv, inv, tt, kk, c, ck, c3k, cpk, form):
    """One rotation axis summed over its periodic copies, branch-free inside; ``form`` is a constant.

    dr = θ_j - θ_query on this axis (rad), wrapped here into d in [-π, π];
    v = |d|/h, T = 2π/h, K = T²/2. By the identity
    exp(-(v ∓ kT)²/2) = exp(-v²/2) · exp(±kvT - k²K), the k-th copy towards the
    seam weighs rn_k = exp(kvT - k²K) of the main term, the one away from it
    rf_k = exp(-kvT - k²K); the main term shares the pair's single exponential
    of all axes, and rn_2 = e^(-2K) rn², rf_2 = e^(-2K) rf².

    ``form`` (a constant) > 0 when every rotation has H_SEP_MIN <= h <= H_FOURIER:
    rn and rf need no exponential per pair either.
    vT = λ|d| with λ = 2π/h², and d = dr - 2πm, so exp(±λd) factors into
    e = exp(λθ_j), f = exp(-λθ_j) (per sample), pq = exp(-λx), pinv = exp(λx)
    (per query) and exp(∓2Km - K) (three constants): four products and two
    selects (their rounding: relative error below K·2e-16 <= 6e-14 per copy).
    Form 2 (T >= T_FORM2, h <= 1.15 rad) adds the ±1 copies, form 1
    also ±2, which covers h <= H_FOURIER: the first left out, near ±3, weighs
    e^(-3T²) < 1.4e-13 of the main term. Form 0 (few cases: a rotation with
    h < H_SEP_MIN) takes one exponential per copy and the copies up to ±2
    (form 3), or up to ±13 by recurrence when a rotation has h > 2 rad (form 0,
    h < H_CONST).

    Returns (u², S, G): the main-term exponent, the copy factor, and G = S ·
    ∂log(kernel)/∂log h (left unnormalised: the caller multiplies, no division).
    The constants of the axis: inv = 1/h, tt = T, kk = K, c = e^(-2K), ck = e^(-K),
    c3k = e^(-3K), cpk = e^(K).
    """
    m = np.rint(dr * (1.0 / _TWO_PI))
    d = dr - _TWO_PI * m
    u = d * inv
    v = abs(u)                          # in [0, T/2]: copies on the seam's side weigh more
    a = u * u
    if form == 1 or form == 2:
        c1 = cpk if m < 0 else (c3k if m > 0 else ck)     # exp(-2Km - K)
        c2 = c3k if m < 0 else (cpk if m > 0 else ck)     # exp(2Km - K)
        x1 = (e * pq) * c1              # exp(λd - K)
        x2 = (f * pinv) * c2            # exp(-λd - K)
        rn = x1 if d >= 0 else x2
        rf = x2 if d >= 0 else x1
        if form == 2:                   # T >= T_FORM2: the ±2 copies weigh < e^(-T²) <= 1e-13
            s = 1.0 + rn + rf
            g = a + rn * (v - tt) ** 2 + rf * (v + tt) ** 2
        else:
            r3 = c * rn * rn
            r4 = c * rf * rf
            s = 1.0 + rn + rf + r3 + r4
            # Σ w_k (v ± kT)² expanded (fewer live values; terms of like size at T <= 5.5)
            g = a * s - 2.0 * v * tt * (rn - rf + 2.0 * (r3 - r4)) + tt * tt * (rn + rf + 4.0 * (r3 + r4))
    else:
        rn = _exp_neg(v * tt - kk)
        rf = _exp_neg(-v * tt - kk)
        wn = c * rn * rn
        wf = c * rf * rf
        s = 1.0 + rn + rf + wn + wf
        g = a + rn * (v - tt) ** 2 + rf * (v + tt) ** 2 + wn * (v - 2 * tt) ** 2 + wf * (v + 2 * tt) ** 2
        cj = c
        for j in range(3, 14 if form == 0 else 3):
            cj *= c
            wn *= rn * cj
            wf *= rf * cj
            s += wn + wf
            g += wn * (v - j * tt) ** 2 + wf * (v + j * tt) ** 2
    return a, s, g


@nb.njit(inline="always", **_NB)
def _acc7w(Z, R, E, F, lo, hi, skip, z0, z1, z2, x, pq, pinv, cst, form):
    # _acc7 with the rotations' periodic copies: apart, deliberately, so the plain kernels carry none of them
    s = 0.0
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    g3 = 0.0
    g4 = 0.0
    g5 = 0.0
    x3, x4, x5 = x[0], x[1], x[2]
    q3, q4, q5 = pq[0], pq[1], pq[2]
    p3, p4, p5 = pinv[0], pinv[1], pinv[2]
    i3, t3, k3, c3, d3, e3_, f3 = cst[0, 0], cst[0, 1], cst[0, 2], cst[0, 3], cst[0, 4], cst[0, 5], cst[0, 6]
    i4, t4, k4, c4, d4, e4_, f4 = cst[1, 0], cst[1, 1], cst[1, 2], cst[1, 3], cst[1, 4], cst[1, 5], cst[1, 6]
    i5, t5, k5, c5, d5, e5_, f5 = cst[2, 0], cst[2, 1], cst[2, 2], cst[2, 3], cst[2, 4], cst[2, 5], cst[2, 6]
    for j in range(lo, hi):
        u0 = Z[0, j] - z0
        u1 = Z[1, j] - z1
        u2 = Z[2, j] - z2
        a0 = u0 * u0
        a1 = u1 * u1
        a2 = u2 * u2
        a3, s3, e3 = _wrap_axis(R[0, j] - x3, E[0, j], F[0, j], q3, p3, i3, t3, k3, c3, d3, e3_, f3, form)
        a4, s4, e4 = _wrap_axis(R[1, j] - x4, E[1, j], F[1, j], q4, p4, i4, t4, k4, c4, d4, e4_, f4, form)
        a5, s5, e5 = _wrap_axis(R[2, j] - x5, E[2, j], F[2, j], q5, p5, i5, t5, k5, c5, d5, e5_, f5, form)
        w0 = _exp_neg(-0.5 * (a0 + a1 + a2 + a3 + a4 + a5))
        w0 = 0.0 if j == skip else w0   # the left-out sample: masked, not subtracted
        s45 = s4 * s5
        w = w0 * s3 * s45
        s += w
        g0 += w * a0
        g1 += w * a1
        g2 += w * a2
        g3 += w0 * e3 * s45          # w · ∂log w/∂log h = w0 · Π S · G_k / S_k
        g4 += w0 * s3 * e4 * s5
        g5 += w0 * s3 * s4 * e5
    return s, g0, g1, g2, g3, g4, g5


@nb.njit(parallel=True, **_NB)
def _loo_wrapped(Z, R, E, F, npos, rows, cst, form, out):
    """LOO sums with the rotations' periodic copies (modes PLAIN, WRAP, FOURIER, CONST), vectorised.

    Z (3, N) scaled translations; R (3, N) rotations in [-π, π); E, F (3, N)
    exp(±λθ) (see :func:`_wrap_axis`); positives first; cst (3, 7) per rotation.
    """
    n = Z.shape[1]
    for r in nb.prange(rows.shape[0]):
        i = rows[r]
        z0, z1, z2 = Z[0, i], Z[1, i], Z[2, i]
        x = (R[0, i], R[1, i], R[2, i])     # tuples: no allocation per row in the threads
        pq = (F[0, i], F[1, i], F[2, i])
        pinv = (E[0, i], E[1, i], E[2, i])
        # one call per form with the form a literal: numba compiles _wrap_axis for each, without a branch per pair
        if form == 2:
            a = _acc7w(Z, R, E, F, 0, npos, i, z0, z1, z2, x, pq, pinv, cst, 2)
            b = _acc7w(Z, R, E, F, npos, n, i, z0, z1, z2, x, pq, pinv, cst, 2)
        elif form == 1:
            a = _acc7w(Z, R, E, F, 0, npos, i, z0, z1, z2, x, pq, pinv, cst, 1)
            b = _acc7w(Z, R, E, F, npos, n, i, z0, z1, z2, x, pq, pinv, cst, 1)
        elif form == 3:
            a = _acc7w(Z, R, E, F, 0, npos, i, z0, z1, z2, x, pq, pinv, cst, 3)
            b = _acc7w(Z, R, E, F, npos, n, i, z0, z1, z2, x, pq, pinv, cst, 3)
        else:
            a = _acc7w(Z, R, E, F, 0, npos, i, z0, z1, z2, x, pq, pinv, cst, 0)
            b = _acc7w(Z, R, E, F, npos, n, i, z0, z1, z2, x, pq, pinv, cst, 0)
        for k in range(7):
            out[r, k] = a[k]
            out[r, 7 + k] = b[k]


@nb.njit(inline="always", **_NB)
def _acc2w(Z, R, E, F, lo, hi, z0, z1, z2, x, pq, pinv, cst, form):
    # _acc7w without the derivatives, as _acc2 is _acc7's: prediction does not pay for them
    s = 0.0
    s2 = 0.0
    x3, x4, x5 = x[0], x[1], x[2]
    q3, q4, q5 = pq[0], pq[1], pq[2]
    p3, p4, p5 = pinv[0], pinv[1], pinv[2]
    i3, t3, k3, c3, d3, e3_, f3 = cst[0, 0], cst[0, 1], cst[0, 2], cst[0, 3], cst[0, 4], cst[0, 5], cst[0, 6]
    i4, t4, k4, c4, d4, e4_, f4 = cst[1, 0], cst[1, 1], cst[1, 2], cst[1, 3], cst[1, 4], cst[1, 5], cst[1, 6]
    i5, t5, k5, c5, d5, e5_, f5 = cst[2, 0], cst[2, 1], cst[2, 2], cst[2, 3], cst[2, 4], cst[2, 5], cst[2, 6]
    for j in range(lo, hi):
        u0 = Z[0, j] - z0
        u1 = Z[1, j] - z1
        u2 = Z[2, j] - z2
        a3, s3, e3 = _wrap_axis(R[0, j] - x3, E[0, j], F[0, j], q3, p3, i3, t3, k3, c3, d3, e3_, f3, form)
        a4, s4, e4 = _wrap_axis(R[1, j] - x4, E[1, j], F[1, j], q4, p4, i4, t4, k4, c4, d4, e4_, f4, form)
        a5, s5, e5 = _wrap_axis(R[2, j] - x5, E[2, j], F[2, j], q5, p5, i5, t5, k5, c5, d5, e5_, f5, form)
        w = _exp_neg(-0.5 * (u0 * u0 + u1 * u1 + u2 * u2 + a3 + a4 + a5)) * (s3 * s4 * s5)
        s += w
        s2 += w * w
    return s, s2


@nb.njit(parallel=True, **_NB)
def _predict_wrapped(Zq, Rq, Eq, Fq, Z, R, E, F, npos, cst, form, out):
    n = Z.shape[1]
    for i in nb.prange(Zq.shape[1]):
        z0, z1, z2 = Zq[0, i], Zq[1, i], Zq[2, i]
        x = (Rq[0, i], Rq[1, i], Rq[2, i])
        pq = (Fq[0, i], Fq[1, i], Fq[2, i])
        pinv = (Eq[0, i], Eq[1, i], Eq[2, i])
        # one call per form with the form a literal (see _loo_wrapped)
        if form == 2:
            sp, sp2 = _acc2w(Z, R, E, F, 0, npos, z0, z1, z2, x, pq, pinv, cst, 2)
            sn, sn2 = _acc2w(Z, R, E, F, npos, n, z0, z1, z2, x, pq, pinv, cst, 2)
        elif form == 1:
            sp, sp2 = _acc2w(Z, R, E, F, 0, npos, z0, z1, z2, x, pq, pinv, cst, 1)
            sn, sn2 = _acc2w(Z, R, E, F, npos, n, z0, z1, z2, x, pq, pinv, cst, 1)
        elif form == 3:
            sp, sp2 = _acc2w(Z, R, E, F, 0, npos, z0, z1, z2, x, pq, pinv, cst, 3)
            sn, sn2 = _acc2w(Z, R, E, F, npos, n, z0, z1, z2, x, pq, pinv, cst, 3)
        else:
            sp, sp2 = _acc2w(Z, R, E, F, 0, npos, z0, z1, z2, x, pq, pinv, cst, 0)
            sn, sn2 = _acc2w(Z, R, E, F, npos, n, z0, z1, z2, x, pq, pinv, cst, 0)
        # constant factors per CONST axis cancel in p, and in Σw² / (Σw)²: both scale alike
        out[i, 0] = sp
        out[i, 1] = sn
        out[i, 2] = sp2 + sn2


H_SEP_MIN = 0.2565   # rad; 2π²/h² <= 300 keeps exp(±λθ) products within double range (e^(±600))
T_FORM2 = math.sqrt(math.log(1e13))   # 5.47: at T = 2π/h above it the ±2 copies weigh < 1e-13


def _wrapped_args(theta, h, modes):
    """Kernel inputs for the wrapped path.

    Returns Z (3, N) scaled translations, R (3, N) rotations wrapped into
    [-π, π), E, F (3, N) = exp(±λR) with λ = 2π/h² (ones when not separable),
    cst (3, 7) per rotation [1/h, T, K, e^(-2K), e^(-K), e^(-3K), e^(K)] (a
    CONST axis: 1/h = 0, a constant factor), and the form of :func:`_wrap_axis`.
    """
    hr = h[3:]
    active = modes[3:] != CONST
    inv = np.where(active, 1.0 / hr, 0.0)
    tt = _TWO_PI * inv
    kk = 0.5 * tt * tt
    sep = bool(np.all(~active | ((hr >= H_SEP_MIN) & (hr <= H_FOURIER))))
    if sep:
        form = 2 if np.all(~active | (tt >= T_FORM2)) else 1
    else:
        form = 3 if np.all(~active | (hr <= H_FOURIER)) else 0
    cst = np.ascontiguousarray(np.column_stack([inv, tt, kk, np.exp(-2 * kk), np.exp(-kk), np.exp(-3 * kk),
                                                np.exp(kk) if sep else np.ones(3)]))
    Z = np.ascontiguousarray((theta[:, :3] / h[:3]).T)
    R = theta[:, 3:] - _TWO_PI * np.floor((theta[:, 3:] + np.pi) / _TWO_PI)
    R = np.ascontiguousarray(R.T)
    if sep:
        lam = (_TWO_PI * inv * inv)[:, None]
        E, F = np.exp(lam * R), np.exp(-lam * R)
    else:
        E = F = np.ones_like(R)
    return Z, R, E, F, cst, form


def _span(*arrays):
    lo = np.min([a.min(axis=0) for a in arrays], axis=0)
    hi = np.max([a.max(axis=0) for a in arrays], axis=0)
    return hi - lo


def _scaled(theta, h, modes):
    inv = np.where(modes == CONST, 0.0, 1.0 / h)
    return np.ascontiguousarray((theta * inv).T)


def loo_sums(theta, npos, h, rows=None):
    """Leave-one-out kernel sums and their log-bandwidth derivatives, exact.

    Parameters
    ----------
    theta : (N, 6) float, samples (m, rad), the ``npos`` successes first
    npos : int
    h : (6,) float, bandwidths (m, rad)
    rows : None or (R,) int, the samples to leave out in turn (default all)

    Returns
    -------
    sums : (R, 14) float; columns 0..6 over the other successes, 7..13 over the
        other failures: [Σ w, Σ w·∂log w/∂log h_k for k = 0..5].
    modes : (6,) int, the evaluation form used per axis
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    rows = np.arange(theta.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    modes = plan_axes(h, _span(theta))
    out = np.empty((rows.shape[0], 14))
    if np.all((modes == PLAIN) | (modes == CONST)):
        _loo_plain(_scaled(theta, h, modes), int(npos), rows, out)
    else:
        Z, R, E, F, cst, form = _wrapped_args(theta, h, modes)
        _loo_wrapped(Z, R, E, F, int(npos), rows, cst, form, out)
    return out, modes


def predict_sums(query, theta, npos, h):
    """Kernel sums at query poses, exact.

    Parameters
    ----------
    query : (M, 6) float; theta : (N, 6) float, successes first; npos : int; h : (6,) float

    Returns
    -------
    sums : (M, 3) float, [Σ_successes w, Σ_failures w, Σ w²]
    """
    query = np.ascontiguousarray(query, dtype=np.float64)
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    out = np.zeros((query.shape[0], 3))
    if query.shape[0] == 0:
        return out
    modes = plan_axes(h, _span(theta, query))
    if np.all((modes == PLAIN) | (modes == CONST)):
        _predict_plain(_scaled(query, h, modes), _scaled(theta, h, modes), int(npos), out)
    else:
        Zq, Rq, Eq, Fq, cst, form = _wrapped_args(query, h, modes)
        Z, R, E, F, _, _ = _wrapped_args(theta, h, modes)
        _predict_wrapped(Zq, Rq, Eq, Fq, Z, R, E, F, int(npos), cst, form, out)
    return out


# ----------------------------------------------------------------------------- local (cut-off) kernels

class _Grid:
    """Samples binned for neighbour search in scaled coordinates.

    Cells of width >= ``radius`` / 3 on the two most selective scaled axes (a, b);
    within a cell the successes come first, each part sorted along a third
    axis c, so the samples of a cell within ``radius`` along c are two
    contiguous windows. A query visits the cells of its 7 x 7 block that
    come within ``radius`` of it.
    """

    def __init__(self, theta, npos, h, radius, modes):
        n = theta.shape[0]
        self.modes = modes
        self.plain = bool(np.all((modes == PLAIN) | (modes == CONST)))
        self.inv = np.where((modes == PLAIN), 1.0 / h, 0.0)
        z = theta * self.inv
        spans = np.where(modes == PLAIN, z.max(axis=0) - z.min(axis=0), -1.0)
        order = np.argsort(-spans, kind="stable")
        a, b, c = (int(k) for k in order[:3])
        self.axes = np.array([a, b, c], dtype=np.int64)
        self.lo = z.min(axis=0)
        width = float(radius) / 3.0
        ncell = lambda w, k: int(max(spans[k], 0.0) // w) + 1  # noqa: E731
        while ncell(width, a) * ncell(width, b) > max(n, 16):
            width *= 1.5
        self.width = width
        self.reach = int(math.ceil(float(radius) / width - 1e-12))   # cells to visit on each side
        self.na, self.nb = ncell(width, a), ncell(width, b)
        ca = np.minimum(((z[:, a] - self.lo[a]) // width).astype(np.int64), self.na - 1)
        cb = np.minimum(((z[:, b] - self.lo[b]) // width).astype(np.int64), self.nb - 1)
        key = (ca * self.nb + cb) * 2 + (np.arange(n) >= npos)
        perm = np.lexsort((z[:, c], key))
        self.perm = perm.astype(np.int64)                 # grid position -> index into theta
        self.pos = np.empty(n, dtype=np.int64)            # index into theta -> grid position
        self.pos[self.perm] = np.arange(n)
        self.starts = np.searchsorted(key[perm], np.arange(2 * self.na * self.nb + 1)).astype(np.int64)
        self.Z = np.ascontiguousarray(z[perm].T)          # scaled, PLAIN axes only (others 0)
        self.X = np.ascontiguousarray(theta[perm].T)      # raw, for the non-PLAIN axes


@nb.njit(inline="always", **_NB)
def _window(Zc, s, e, lo, hi):
    """[first, last) of the sorted Zc[s:e] within [lo, hi]."""
    a, b = s, e
    while a < b:
        m = (a + b) >> 1
        if Zc[m] < lo:
            a = m + 1
        else:
            b = m
    first = a
    b = e
    while a < b:
        m = (a + b) >> 1
        if Zc[m] <= hi:
            a = m + 1
        else:
            b = m
    return first, a


@nb.njit(inline="always", **_NB)
def _cell_gap(z, lo, width, i):
    """Distance from z to the cell [lo + i·width, lo + (i+1)·width] along one axis."""
    left = lo + i * width
    return max(left - z, 0.0, z - (left + width))


@nb.njit(inline="always", **_NB)
def _loc7(Z, lo, hi, skip, z0, z1, z2, z3, z4, z5, r2):
    # _acc7 with the cut-off and the left-out sample masked; kept apart so that the exact
    # kernels, the hottest loop, carry no mask
    s = 0.0
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    g3 = 0.0
    g4 = 0.0
    g5 = 0.0
    for j in range(lo, hi):
        u0 = Z[0, j] - z0
        u1 = Z[1, j] - z1
        u2 = Z[2, j] - z2
        u3 = Z[3, j] - z3
        u4 = Z[4, j] - z4
        u5 = Z[5, j] - z5
        a0 = u0 * u0
        a1 = u1 * u1
        a2 = u2 * u2
        a3 = u3 * u3
        a4 = u4 * u4
        a5 = u5 * u5
        q = a0 + a1 + a2 + a3 + a4 + a5
        w = _exp_neg(-0.5 * q)
        w = w if (q <= r2) and (j != skip) else 0.0
        s += w
        g0 += w * a0
        g1 += w * a1
        g2 += w * a2
        g3 += w * a3
        g4 += w * a4
        g5 += w * a5
    return s, g0, g1, g2, g3, g4, g5


@nb.njit(inline="always", **_NB)
def _loc3(Z, lo, hi, z0, z1, z2, z3, z4, z5, r2):
    # _acc2 with the cut-off and a count of the kept pairs; apart, deliberately, so the exact kernels carry no mask
    s = 0.0
    s2 = 0.0
    cnt = 0.0
    for j in range(lo, hi):
        u0 = Z[0, j] - z0
        u1 = Z[1, j] - z1
        u2 = Z[2, j] - z2
        u3 = Z[3, j] - z3
        u4 = Z[4, j] - z4
        u5 = Z[5, j] - z5
        q = u0 * u0 + u1 * u1 + u2 * u2 + u3 * u3 + u4 * u4 + u5 * u5
        keep = q <= r2
        w = _exp_neg(-0.5 * q) if keep else 0.0
        s += w
        s2 += w * w
        cnt += 1.0 if keep else 0.0
    return s, s2, cnt


@nb.njit(parallel=True, **_NB)
def _local_sums(Zq, Xq, selfpos, Z, X, starts, axes, na, nb_, lo, width, reach, r2, plain, h, modes, coef,
                loo, out):
    """Kernel sums over neighbours within scaled distance sqrt(r2) of each query.

    ``loo``: out (M, 14) as :func:`loo_sums`, leaving out grid position
    ``selfpos[i]`` (-1: none); else out (M, 4) [pos Σw, neg Σw, Σw², pairs kept].
    """
    a, b, c = axes[0], axes[1], axes[2]
    rr = math.sqrt(r2)
    for i in nb.prange(Zq.shape[1]):
        z = Zq[:, i].copy()
        x = Xq[:, i].copy()
        z0, z1, z2, z3, z4, z5 = z[0], z[1], z[2], z[3], z[4], z[5]
        g = np.zeros(6)
        acc = np.zeros(16)
        ca = int(math.floor((z[a] - lo[a]) / width))
        cb = int(math.floor((z[b] - lo[b]) / width))
        me = selfpos[i]
        for ia in range(max(ca - reach, 0), min(ca + reach + 1, na)):
            ga = _cell_gap(z[a], lo[a], width, ia)
            for ib in range(max(cb - reach, 0), min(cb + reach + 1, nb_)):
                gb = _cell_gap(z[b], lo[b], width, ib)
                if ga * ga + gb * gb > r2:
                    continue             # the cell lies beyond the radius
                for lab in range(2):     # successes, then failures
                    cell = (ia * nb_ + ib) * 2 + lab
                    j0, j1 = _window(Z[c], starts[cell], starts[cell + 1], z[c] - rr, z[c] + rr)
                    if j1 <= j0:
                        continue
                    if plain and loo:
                        r = _loc7(Z, j0, j1, me, z0, z1, z2, z3, z4, z5, r2)
                        for k in range(7):
                            acc[7 * lab + k] += r[k]
                    elif plain:
                        s, s2, cnt = _loc3(Z, j0, j1, z0, z1, z2, z3, z4, z5, r2)
                        acc[7 * lab] += s
                        acc[14] += s2
                        acc[15] += cnt
                    else:
                        for j in range(j0, j1):
                            if j == me:
                                continue
                            q = 0.0
                            for k in range(6):
                                if modes[k] == PLAIN:
                                    u = Z[k, j] - z[k]
                                    q += u * u
                            if q > r2:
                                continue
                            w = _pair_general(X, j, x, h, modes, coef, g)
                            acc[7 * lab] += w
                            for k in range(6):
                                acc[7 * lab + 1 + k] += w * g[k]
                            acc[14] += w * w
                            acc[15] += 1.0
        if loo:
            for k in range(14):
                out[i, k] = acc[k]
        else:
            out[i, 0] = acc[0]
            out[i, 1] = acc[7]
            out[i, 2] = acc[14]
            out[i, 3] = acc[15]


def _local(query, theta, npos, h, radius, selfidx, span, loo):
    h = np.asarray(h, dtype=np.float64)
    modes = plan_axes(h, span)
    if not np.any(modes == PLAIN):
        raise ValueError("no axis is local at these bandwidths; use the exact kernel")
    grid = _Grid(theta, npos, h, radius, modes)
    zq = np.ascontiguousarray((query * grid.inv).T)
    selfpos = np.where(selfidx >= 0, grid.pos[np.maximum(selfidx, 0)], -1).astype(np.int64)
    out = np.empty((query.shape[0], 14 if loo else 4))
    _local_sums(zq, np.ascontiguousarray(query.T), selfpos, grid.Z, grid.X, grid.starts, grid.axes, grid.na,
                grid.nb, grid.lo, grid.width, grid.reach, float(radius) ** 2, grid.plain, h, modes,
                _fourier_coefs(h, modes), bool(loo), out)
    return out


def loo_sums_local(theta, npos, h, radius, rows=None):
    """As :func:`loo_sums`, dropping pairs beyond scaled distance ``radius``.

    Returns
    -------
    sums : (R, 14) float (see :func:`loo_sums`); pairs with
        Σ_k (Δ_k/h_k)² > radius² over the PLAIN axes are left out.
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    rows = np.arange(theta.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    span = _span(theta)
    if not np.any(plan_axes(h, span) == PLAIN):
        return loo_sums(theta, npos, h, rows)[0]
    return _local(theta[rows], theta, npos, h, radius, rows.astype(np.int64), span, True)


def predict_sums_local(query, theta, npos, h, radius, return_counts=False):
    """As :func:`predict_sums`, dropping pairs beyond scaled distance ``radius``.

    Returns
    -------
    sums : (M, 3) float, or (M, 4) with the number of pairs kept when ``return_counts``
    """
    query = np.ascontiguousarray(query, dtype=np.float64)
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    if query.shape[0] == 0:
        return np.zeros((0, 4 if return_counts else 3))
    span = _span(theta, query)
    if not np.any(plan_axes(h, span) == PLAIN):
        s = predict_sums(query, theta, npos, h)
        return np.column_stack([s, np.full(len(s), theta.shape[0])]) if return_counts else s
    out = _local(query, theta, npos, h, radius, np.full(query.shape[0], -1, dtype=np.int64), span, False)
    return out if return_counts else out[:, :3]


def radius_for_budget(budget, dims=6):
    """Cut-off radius whose dropped kernel mass is ``budget`` of the kept mass, for locally uniform samples.

    With samples of locally uniform density around a query, the Gaussian
    weight beyond scaled distance r is the χ² tail: W_drop / W_in =
    P(χ²_d > r²) / P(χ²_d <= r²), and |Δp| <= W_drop / (W_in + W_drop)
    (dropping mass W_drop moves the ratio p by at most its share). The tail
    grows with d, so d = 6 bounds every case with fewer local axes.

    Parameters
    ----------
    budget : float in (0, 1), the largest share of kernel mass to drop
    dims : int, number of local (Gaussian) dimensions

    Returns
    -------
    radius : float, in scaled units (about 4.74 for 1e-3 in 6-D)
    """
    from scipy.stats import chi2

    return float(np.sqrt(chi2.isf(budget / (1.0 + budget), dims)))
