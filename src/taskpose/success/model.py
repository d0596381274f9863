"""The success model P(X=1|θ): Nadaraya-Watson with the wrapped product Gaussian (paper Sec. 3.1).

p̂_h(θ) = Σ y_i K_h(θ_i − θ) / Σ K_h(θ_i − θ)           (paper eq. prob_grasp)

with K_h the product Gaussian of eq. G6D (rotations summed over their 2π
copies; see :mod:`taskpose.success.kernel`). The bandwidth h maximises the
total leave-one-out log-likelihood of the samples jointly over its six
components (paper, LOO cross-validation), by L-BFGS-B on log h with the
analytic gradient, from Scott's rule. Beyond the sampling limits the task
always fails (paper Sec. 3.2), so p = 0 there.

Search domain: log h within [1e-4, 100] x the range of each axis; a rotation
whose range is below a tenth of the largest bandwidth needing no 2π copy
(about 0.8 rad for Table 1 limits) is searched only up to that bandwidth,
which is flat across its data. Above 10,000 samples the search starts from
the optimum on a random 10,000-sample subset, shrunk by (10^4/N)^(1/(d+4)).
Any bandwidth can still be given and is evaluated exactly.

After the joint optimum, the one-standard-error rule (Breiman et al. 1984;
Hastie, Tibshirani & Friedman, ESL Sec. 7.10) smooths out every axis whose
removal costs at most one paired standard error of LOO log-likelihood, and the
other axes are re-optimised (:meth:`SuccessModel._one_se`; ``fit_info_["one_se"]``
records each step). On finite data the LOO optimum often keeps an irrelevant
axis at a fraction of its range, fitting noise; the rule removes it. Checked
on the shipped task samples against the controlled-experiment success rates,
it leaves Tasks 2 and 4 unchanged. Above 10,000 samples the rule is decided on
the warm-start subset and its smoothed axes stay flat.
"""
from __future__ import annotations

import json
import time
import warnings
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from ..files import atomic_write
from ..inputs import parse_json
from ..tasks import AXES, check_limits
from . import kernel

__all__ = ["SuccessModel", "FORMAT", "FORMAT_VERSION", "P_CLIP"]

FORMAT = "taskpose.success_model"
FORMAT_VERSION = 1
P_CLIP = 1e-12          # p is clipped to [P_CLIP, 1 - P_CLIP] inside the log-likelihood
LOCAL_AUTO_N = 20_000   # neighbors="auto" uses the kernel's locality above this many samples
WARM_START_N = 10_000   # above this many samples the search starts from a subset's optimum
CUTOFF_MARGIN = 0.01    # the cut-off's expected dropped share is this fraction of its budget (see ``cutoff_budget``)
FTOL_NATS = 1e-3        # the search stops when an iteration gains less than this total LOO log-likelihood
#                         (times N / 10,000 above that: the objective's own noise grows as sqrt(N))


def check_theta(theta, name="theta", source=None) -> np.ndarray:
    """(N, 6) finite float64 poses, or an InputError naming the first bad row and field."""
    try:
        arr = np.asarray(theta, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: not numeric ({exc})", path=source) from None
    if arr.ndim == 1 and arr.shape[0] == 6:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise InputError(f"{name}: expected shape (N, 6) (tx, ty, tz, rx, ry, rz), got {arr.shape}",
                         path=source)
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(f"{name}: not finite ({arr[row, col]})", path=source, row=int(row), field=AXES[col])
    return arr


def check_labels(y, n, source=None) -> np.ndarray:
    """(N,) labels in {0, 1} as int8."""
    try:
        arr = np.asarray(y, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"y: not numeric ({exc})", path=source, field="y") from None
    if arr.ndim != 1 or arr.shape[0] != n:
        raise InputError(f"y: expected shape ({n},), got {arr.shape}", path=source, field="y")
    bad = ~((arr == 0) | (arr == 1))
    if bad.any():
        row = int(np.argmax(bad))
        raise InputError(f"label must be 0 or 1, got {arr[row]}", path=source, row=row, field="y")
    return arr.astype(np.int8)


def check_bandwidth(h, source=None) -> np.ndarray:
    """A positive finite bandwidth per axis, (6,) float (a scalar is broadcast)."""
    arr = np.asarray(h, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(6, float(arr))
    if arr.shape != (6,):
        raise InputError(f"bandwidth: expected 6 values (m, m, m, rad, rad, rad), got shape {arr.shape}",
                         path=source, field="bandwidth")
    for k, axis in enumerate(AXES):
        if not (np.isfinite(arr[k]) and arr[k] > 0):
            raise InputError(f"bandwidth must be positive and finite, got {arr[k]}", path=source,
                             field=f"bandwidth.{axis}")
    return arr


def model_box(limits, theta) -> tuple[np.ndarray, bool]:
    """The box a task model is fitted in (p is 0 outside it), and whether it was measured from the samples.

    ``limits`` checked as a model's box (``tasks.check_limits(around_grasp=False)``); when None,
    the bounding box of ``theta`` (N, 6), with a warning.

    Returns
    -------
    limits : (6, 2) float, m and rad; from_data : bool
    """
    if limits is None:
        warnings.warn("no sampling limits given: using the samples' bounding box; p is 0 outside it",
                      UserWarning, stacklevel=3)
        return np.stack([theta.min(axis=0), theta.max(axis=0)], axis=1), True
    return check_limits(limits, around_grasp=False), False


def restore_fitted(model, limits, meta: dict) -> None:
    """What every task model's ``load`` restores from its file: ``limits_``, ``limits_from_data_``,
    ``metadata_`` and ``fit_info_`` (the fit's record in the metadata)."""
    model.limits_ = limits
    model.limits_from_data_ = bool(meta.get("limits_from_data", False))
    model.metadata_ = meta
    model.fit_info_ = meta.get("fit", {})


def _inside_only(theta, y, lim, drop: bool, source):
    """The samples within the limits (inclusive), refused or dropped (with a warning) when some are not.

    Returns (theta, y, number dropped). The error names how many samples lie
    outside and the worst of them: the largest excess over its axis's range.
    """
    below = np.maximum(lim[:, 0] - theta, 0.0)
    above = np.maximum(theta - lim[:, 1], 0.0)
    excess = np.maximum(below, above) / np.maximum(lim[:, 1] - lim[:, 0], 1e-300)
    outside = excess.max(axis=1) > 0
    k = int(outside.sum())
    if not k:
        return theta, y, 0
    if drop:
        warnings.warn(f"dropped {k} of {theta.shape[0]} samples outside the task's limits", UserWarning, stacklevel=3)
        return theta[~outside], y[~outside], k
    row, col = np.unravel_index(int(np.argmax(excess)), excess.shape)
    raise InputError(f"{k} of {theta.shape[0]} samples lie outside the task's sampling limits; the worst, sample {row} "
                     f"(from 0), has {AXES[col]} = {theta[row, col]:.6g} for limits "
                     f"[{lim[col, 0]:.6g}, {lim[col, 1]:.6g}] "
                     "(are these samples of another task?); drop_outside=True drops them", path=source,
                     field=AXES[col])


class SuccessModel:
    """P(X=1|θ) from grasp samples (θ_i, y_i): the paper's Nadaraya-Watson estimator.

    Parameters
    ----------
    bandwidth : None, float or (6,) float, optional
        Kernel scales h (m, m, m, rad, rad, rad). None searches them by LOO
        log-likelihood; a value skips the search.
    limits : None or (6, 2) float, optional
        Sampling limits (m, rad) of the task; p = 0 outside. None takes the
        samples' bounding box, with a warning (``limits_from_data_``).
    neighbors : {"auto", "exact", "local"}
        "exact" sums over all pairs; "local" drops pairs beyond scaled
        distance ``radius`` (neighbour grid); "auto" is local above 20,000 samples.
    radius : None or float
        Cut-off in scaled (Mahalanobis) distance sqrt(Σ (Δ_k/h_k)²) for "local";
        None derives it from ``cutoff_budget`` (:func:`kernel.radius_for_budget`).
    cutoff_budget : float
        Largest effect of the cut-off on p. Dropping kernel mass moves p by at
        most W_drop / (W_in + W_drop); for locally uniform samples that share
        is the 6-D χ² tail beyond the radius (:func:`kernel.radius_for_budget`).
        The radius makes the expected share 1 % of the budget (5.75 for 1e-3):
        where a query's neighbourhood is sparse its kept mass is a handful of
        samples and the share scatters around its expectation, so the
        expectation is kept well below the budget. The fit measures the real
        effect on 500 samples against exact sums (``cutoff_effect_``;
        ``benchmarks/bench_success.py`` prints it for large fits).
    max_iter : int
        L-BFGS-B iterations of the bandwidth search.
    loo_subsample : None or int
        Evaluate the LOO objective over this many randomly chosen samples (all
        N samples still enter every sum); None uses all. For very large N only.
    one_se : bool or "widen"
        True: after the joint LOO optimum, smooth out each axis whose removal
        costs at most one standard error of LOO log-likelihood (the one-
        standard-error rule; see :meth:`_one_se`), then re-optimise the rest.
        "widen": also widen each weakly supported axis (smoothing it out cost
        at most 3 SE) to the largest bandwidth within one SE; this oversmooths
        weak but real structure (the shipped Task 4 model: mean |p - empirical
        rate| 0.349 -> 0.380), so it is not the default. False keeps the
        joint optimum.
    random_state : None, int or Generator
        For ``loo_subsample`` and the cut-off check.

    Attributes
    ----------
    bandwidth_ : (6,) float
    limits_ : (6, 2) float
    limits_from_data_ : bool
    theta_ : (N, 6) float, y_ : (N,) int8, the samples
    fit_info_ : dict
        objective (total LOO log-likelihood), n_iter, n_eval, time_s, converged,
        start_bandwidth, warm_start, at_upper_bound, loo_underflow (samples whose
        LOO weights all underflowed: p_LOO = 0 there), method ("exact"/"local"),
        one_se (what the one-standard-error rule did: the joint optimum, each
        axis tried with its LOO loss and paired standard error, the axes smoothed)
    metadata_ : dict, provenance written into the model file
    cutoff_effect_ : dict or None, measured effect of the local cut-off on p

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> theta = rng.uniform(-0.01, 0.01, (500, 6))
    >>> y = (np.abs(theta[:, 0]) < 0.005).astype(int)
    >>> model = SuccessModel(bandwidth=0.002, limits=np.tile([-0.01, 0.01], (6, 1))).fit(theta, y)
    >>> float(model.predict_proba(np.zeros((1, 6)))[0]) > 0.9
    True
    """

    def __init__(self, bandwidth=None, limits=None, *, neighbors="auto", radius=None, cutoff_budget=1e-3,
                 max_iter=100, loo_subsample=None, one_se=True, random_state=None):
        self.bandwidth = bandwidth
        self.one_se = one_se
        self.limits = limits
        self.neighbors = neighbors
        self.radius = radius
        self.cutoff_budget = cutoff_budget
        self.max_iter = max_iter
        self.loo_subsample = loo_subsample
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def fit(self, theta, y, *, provenance=None, callback=None, drop_outside=False):
        """Fit to samples.

        Parameters
        ----------
        theta : (N, 6) float, grasp displacements (m, rad)
        y : (N,) int in {0, 1}, task outcome
        provenance : dict, optional
            Stored in ``metadata_`` and the model file (sample file hash, task
            name and hash, setup/simulator version, seed, ...).
        callback : callable(iteration, bandwidth, loo_log_likelihood), optional
            Called after each iteration of the bandwidth search (progress output).
        drop_outside : bool
            Samples outside the given ``limits`` are refused (InputError naming
            how many and the worst axis); True drops them instead, with a
            warning giving the count (``fit_info_["dropped_outside"]``).

        Returns
        -------
        self
        """
        source = (provenance or {}).get("sample_file")
        theta = check_theta(theta, source=source)
        y = check_labels(y, theta.shape[0], source=source)
        dropped = 0
        if self.limits is not None:
            box = check_limits(self.limits, around_grasp=False)
            theta, y, dropped = _inside_only(theta, y, box, drop_outside, source)
        n = theta.shape[0]
        if n < 2:
            raise InputError(f"need at least 2 samples, got {n}", path=source)
        npos = int(y.sum())
        if npos == 0 or npos == n:
            raise InputError(f"all {n} samples have y={int(y[0])}: both outcomes are needed to fit "
                             "a success probability", path=source, field="y")
        if self.neighbors not in ("auto", "exact", "local"):
            raise InputError(f"neighbors must be 'auto', 'exact' or 'local', got {self.neighbors!r}")
        if self.radius is None:
            if not (0 < self.cutoff_budget < 1):
                raise InputError(f"cutoff_budget must lie in (0, 1), got {self.cutoff_budget}", field="cutoff_budget")
            self.radius_ = kernel.radius_for_budget(self.cutoff_budget * CUTOFF_MARGIN)
        elif not (np.isfinite(self.radius) and self.radius > 0):
            raise InputError(f"radius must be positive, got {self.radius}", field="radius")
        else:
            self.radius_ = float(self.radius)
        lim, self.limits_from_data_ = model_box(self.limits, theta)
        self.limits_ = lim
        self.theta_, self.y_ = theta, y
        self._prepare()
        self._rng = np.random.default_rng(self.random_state)
        self._loo_rows = None
        if self.loo_subsample is not None and self.loo_subsample < n:
            self._loo_rows = np.sort(self._rng.choice(n, int(self.loo_subsample), replace=False))
        t0 = time.perf_counter()
        if self.bandwidth is not None:
            self.bandwidth_ = check_bandwidth(self.bandwidth)
            obj, _, _, under, _ = self._loo_terms(self.bandwidth_)
            info = dict(searched=False, n_iter=0, n_eval=1, converged=True, message="bandwidth given",
                        loo_underflow=under)
        else:
            self.bandwidth_, obj, info = self._search(callback)
        info.update(objective=float(obj), time_s=time.perf_counter() - t0, n_samples=n, dropped_outside=dropped,
                    n_success=npos, method=self._method(), loo_rows=None if self._loo_rows is None
                    else int(self._loo_rows.size))
        self.fit_info_ = info
        self.cutoff_effect_ = self._cutoff_effect() if self._method() == "local" else None
        self.metadata_ = self._metadata(provenance)
        return self

    def _prepare(self):
        order = np.argsort(1 - self.y_, kind="stable")   # successes first: the kernels' layout
        self._order = order
        self._theta_s = np.ascontiguousarray(self.theta_[order])
        self._npos = int(self.y_.sum())
        span = self.theta_.max(axis=0) - self.theta_.min(axis=0)
        self._degenerate = span <= 0          # an axis with one value carries no information
        self._range = np.where(self._degenerate, 1.0, np.maximum(span, self.limits_[:, 1] - self.limits_[:, 0]))

    def _method(self):
        if self.neighbors == "auto":
            return "local" if self.theta_.shape[0] > LOCAL_AUTO_N else "exact"
        return self.neighbors

    def _rows(self):
        """Sorted-order indices of the samples whose LOO terms enter the objective."""
        n = self._theta_s.shape[0]
        if self._loo_rows is None:
            return np.arange(n)
        inv = np.empty_like(self._order)
        inv[self._order] = np.arange(n)
        return np.sort(inv[self._loo_rows])

    def _sums(self, h, rows):
        if self._method() == "local":
            return kernel.loo_sums_local(self._theta_s, self._npos, h, self.radius_, rows=rows)
        return kernel.loo_sums(self._theta_s, self._npos, h, rows=rows)[0]

    def _loo_terms(self, h):
        """Total LOO log-likelihood, its gradient in log h, LOO p and underflow count (over ``_rows``)."""
        rows = self._rows()
        sums = self._sums(h, rows)
        ys = rows < self._npos
        a, b = sums[:, 0], sums[:, 0] + sums[:, 7]
        under = b <= 0
        bs = np.where(under, 1.0, b)
        p = np.where(under, 0.0, a / bs)
        pc = np.clip(p, P_CLIP, 1 - P_CLIP)
        ll = np.where(ys, np.log(pc), np.log1p(-pc))
        active = (p > P_CLIP) & (p < 1 - P_CLIP)          # the clip is flat: no gradient there
        pa = np.where(active, p, 0.5)
        dl = np.where(active, np.where(ys, 1.0 / pa, -1.0 / (1.0 - pa)), 0.0)
        ga = sums[:, 1:7]
        gb = ga + sums[:, 8:14]
        dp = (ga - p[:, None] * gb) / bs[:, None]
        grad = (dl[:, None] * dp).sum(axis=0)
        scale = self._theta_s.shape[0] / rows.size        # a subsample estimates the total
        return float(ll.sum()) * scale, grad * scale, p, int(under.sum()), rows

    def _loo_contrib(self, h):
        """Per-sample LOO log-likelihood terms over ``_rows`` (clipped as in the objective)."""
        _, _, p, _, rows = self._loo_terms(h)
        pc = np.clip(p, P_CLIP, 1 - P_CLIP)
        return np.where(rows < self._npos, np.log(pc), np.log1p(-pc))

    def _flat(self):
        """Per axis, a bandwidth at which the kernel is flat across the data (the axis smoothed out).

        100 x the range (the search's upper bound): the factor varies by < 5e-5
        over the range; rotations at least 1.1 H_CONST, where the kernel drops
        the axis exactly (and stays on the fast plain sums; the margin keeps
        exp(log h) from rounding below H_CONST).
        """
        flat = self._range * 100.0
        flat[3:] = np.maximum(flat[3:], 1.1 * kernel.H_CONST)
        return flat

    def _paired_loss(self, base, h, scale):
        """Loss D of bandwidth h against the best model's per-sample LOO terms ``base``, and its SE."""
        diff = base - self._loo_contrib(h)
        n_rows = diff.size
        se = float(np.sqrt(n_rows) * diff.std(ddof=1)) * scale if n_rows > 1 else 0.0
        return float(diff.sum()) * scale, se

    def _one_se(self, h_best, h, free, evaluate, stage, weak=()):
        """The one-standard-error rule over bandwidths (Breiman et al. 1984, Sec. 3.4.3; ESL Sec. 7.10).

        Prefer the simplest model whose LOO log-likelihood lies within one
        standard error of the best, the joint optimum ``h_best``. Simpler means
        smoother. The loss of a candidate h' is the paired difference of the
        per-sample LOO terms, D = Σ_i [ℓ_i(h_best) − ℓ_i(h')], with standard
        error sqrt(n) · sd(ℓ_i(h_best) − ℓ_i(h')) (the same samples under both
        models, so their common noise cancels).

        ``stage`` "remove": greedy over axes, smooth out (:meth:`_flat`) the
        one with the smallest D − SE if D <= SE, re-checking the others with
        it smoothed, until none qualifies; an axis whose D exceeds 3 SE is not
        tried again. ``stage`` "widen": then each axis of ``weak`` (kept, but
        smoothing it out cost at most 3 SE: weak evidence), weakest first,
        takes the largest bandwidth between its value and flat with D <= SE
        (bisection in log h, 8 steps): the rule's choice along a continuous
        complexity parameter. Axes with strong evidence keep their LOO optimum.
        Every comparison is with the joint optimum, so the final model is
        within one SE of it.

        Returns (h, steps, weak): the bandwidth, what was tried, and (stage
        "remove") the kept axes whose smoothing cost at most 3 SE, weakest first.
        """
        n_rows = self._rows().size
        scale = self._theta_s.shape[0] / n_rows
        flat = self._flat()
        base = self._loo_contrib(h_best)
        evaluate()
        h = h.copy()
        cand = [k for k in range(6) if free[k] and h[k] < flat[k]]
        steps = []
        if stage == "remove":
            trial = []
            while cand:
                trial = []
                for k in cand:
                    ht = h.copy()
                    ht[k] = flat[k]
                    d, se = self._paired_loss(base, ht, scale)
                    evaluate()
                    trial.append((d - se, k, d, se))
                trial.sort()
                _, k, d, se = trial[0]
                steps.append(dict(stage="remove", axis=AXES[k], loss=d, se=se, accepted=bool(d <= se),
                                  tried=[dict(axis=AXES[t[1]], loss=t[2], se=t[3]) for t in trial]))
                if d > se:
                    break
                h[k] = flat[k]
                trial = trial[1:]
                cand = [t[1] for t in trial if t[2] <= 3 * t[3]]
            return h, steps, [t[1] for t in sorted(trial) if t[2] <= 3 * t[3] and h[t[1]] < flat[t[1]]]
        for k in weak:
            if not (free[k] and h[k] < flat[k]):
                continue
            lo_e, hi_e = np.log(h[k]), np.log(flat[k])
            d0, se0 = self._paired_loss(base, h, scale)
            evaluate()
            if d0 > se0:
                steps.append(dict(stage="widen", axis=AXES[k], bandwidth=float(h[k]), loss=d0, se=se0))
                break        # the one-SE budget is spent
            best_e, best = lo_e, (d0, se0)
            for _ in range(8):
                mid = 0.5 * (lo_e + hi_e)
                ht = h.copy()
                ht[k] = np.exp(mid)
                d, se = self._paired_loss(base, ht, scale)
                evaluate()
                if d <= se:
                    lo_e, best_e, best = mid, mid, (d, se)
                else:
                    hi_e = mid
            steps.append(dict(stage="widen", axis=AXES[k], from_bandwidth=float(h[k]), bandwidth=float(np.exp(best_e)),
                              loss=best[0], se=best[1]))
            h[k] = np.exp(best_e)
        return h, steps, []

    def _scott(self):
        n = self.theta_.shape[0]
        d = max(1, int((~self._degenerate).sum()))
        sigma = self.theta_.std(axis=0, ddof=1)
        h = sigma * n ** (-1.0 / (d + 4))
        return np.where(self._degenerate | (h <= 0), 1.0, h)

    def _search(self, callback):
        from scipy.optimize import minimize

        n = self.theta_.shape[0]
        h0 = self._scott()
        free = ~self._degenerate
        warm = None
        fixed = np.zeros(6, dtype=bool)
        if n > WARM_START_N:
            # Many samples: start from the optimum of a random subset, shrunk by the
            # asymptotic rate n^(-1/(d+4)); the full-N search then needs few iterations.
            # Axes the subset's one-SE rule smoothed out stay smoothed (the rule is decided there).
            sub = np.sort(self._rng.choice(n, WARM_START_N, replace=False))
            ysub = self.y_[sub]
            if 0 < ysub.sum() < ysub.size:
                pilot = SuccessModel(limits=self.limits_, neighbors="exact", max_iter=self.max_iter,
                                     one_se=self.one_se).fit(self.theta_[sub], ysub)
                d = max(1, int(free.sum()))
                shrink = (WARM_START_N / n) ** (1.0 / (d + 4))
                at_top = np.array(pilot.fit_info_["at_upper_bound"])
                rule = pilot.fit_info_.get("one_se") or {}
                fixed = np.array([a in rule.get("smoothed", []) for a in AXES])
                keep = at_top | self._degenerate | fixed
                h0 = np.where(keep, pilot.bandwidth_, pilot.bandwidth_ * shrink)
                warm = dict(n=WARM_START_N, bandwidth=pilot.bandwidth_.tolist(), time_s=pilot.fit_info_["time_s"],
                            one_se=rule or None)
        lo = np.log(self._range * 1e-4)
        hi = np.log(self._range * 100.0)
        # A rotation kernel ten times wider than the data is flat across it; stopping where the
        # Gaussian needs no periodic copy keeps the search on the fast PLAIN kernels.
        span = np.maximum(self.theta_.max(axis=0) - self.theta_.min(axis=0), self.limits_[:, 1] - self.limits_[:, 0])
        h_plain = np.sqrt(np.maximum(4 * np.pi * (np.pi - span) / (2 * kernel.LN_COPY), 0.0)) * 0.99
        rot_cap = np.log(np.maximum(h_plain[3:], 1e-300))
        hi[3:] = np.where(h_plain[3:] >= 10 * self._range[3:], np.minimum(hi[3:], rot_cap), hi[3:])
        eta0 = np.log(h0)
        eta0 = np.where(fixed, eta0, np.clip(eta0, lo, hi))
        state = {"n_eval": 0, "it": 0, "under": {}}

        def run(eta_start, free_now):
            def full(x):
                eta = eta_start.copy()
                eta[free_now] = x
                return eta

            def fun(x):
                h = np.exp(full(x))
                ll, grad, _, under, _ = self._loo_terms(h)
                state["n_eval"] += 1
                state["last"] = (h, ll)
                state["under"][tuple(np.round(full(x), 12))] = under
                return -ll / n, -grad[free_now] / n

            def cb(xk):
                state["it"] += 1
                if callback is not None:
                    callback(state["it"], np.exp(full(xk)), state["last"][1])

            if not free_now.any():
                ll = self._loo_terms(np.exp(eta_start))
                state["n_eval"] += 1
                state["under"][tuple(np.round(eta_start, 12))] = ll[3]
                return eta_start, ll[0], dict(nit=0, success=True, message="no free axis")
            res = minimize(fun, eta_start[free_now], jac=True, method="L-BFGS-B",
                           bounds=list(zip(lo[free_now], hi[free_now])), callback=cb,
                           options=dict(maxiter=int(self.max_iter), ftol=FTOL_NATS * max(1.0, n / WARM_START_N) / n,
                                        gtol=1e-7))
            return full(res.x), -float(res.fun) * n, dict(nit=int(res.nit), success=bool(res.success),
                                                         message=str(res.message))

        search_free = free & ~fixed
        eta, obj, res = run(eta0, search_free)
        rule = None
        if self.one_se and not fixed.any():
            def count():
                state["n_eval"] += 1

            h_best = np.exp(eta)
            h_rule, steps, weak = self._one_se(h_best, h_best, search_free, count, "remove")
            smoothed = [AXES.index(s["axis"]) for s in steps if s["accepted"]]     # in the order chosen
            rule = dict(joint_objective=obj, joint_bandwidth=h_best.tolist(), smoothed=[AXES[k] for k in smoothed])
            if smoothed:
                # the remaining axes re-optimised with the smoothed ones held flat
                fixed = np.array([k in smoothed for k in range(6)])
                eta, obj, res2 = run(np.log(h_rule), search_free & ~fixed)
                res = dict(nit=res["nit"] + res2["nit"], success=res2["success"], message=res2["message"])
            steps2 = []
            if self.one_se == "widen":
                h_w, steps2, _ = self._one_se(h_best, np.exp(eta), search_free & ~fixed, count, "widen", weak)
                if np.any(h_w != np.exp(eta)):
                    eta = np.log(h_w)
                    obj = self._loo_terms(h_w)[0]
                    count()
            rule.update(mode="widen" if self.one_se == "widen" else "remove", steps=steps + steps2,
                        widened={s["axis"]: s["bandwidth"] for s in steps2 if "from_bandwidth" in s})
        elif fixed.any() and warm is not None:
            rule = dict(smoothed=[a for a, f in zip(AXES, fixed) if f], decided_on_subset=WARM_START_N)
        h = np.exp(eta)
        info = dict(searched=True, n_iter=res["nit"], n_eval=state["n_eval"], converged=res["success"],
                    message=res["message"], start_bandwidth=h0.tolist(), warm_start=warm,
                    loo_underflow=state["under"].get(tuple(np.round(eta, 12))),
                    at_upper_bound=[bool(free[k] and not fixed[k] and eta[k] >= hi[k] - 1e-9) for k in range(6)],
                    one_se=rule)
        if info["loo_underflow"] is None:
            info["loo_underflow"] = self._loo_terms(h)[3]
        return h, obj, info

    # ------------------------------------------------------------------ using it
    def _check_fitted(self):
        if not hasattr(self, "bandwidth_"):
            raise RuntimeError("this SuccessModel is not fitted yet: call fit(theta, y) or SuccessModel.load(path)")

    def loo_log_likelihood(self, bandwidth=None) -> float:
        """Total leave-one-out log-likelihood Σ log p̂_LOO(y_i | θ_i) (paper Sec. 3.1).

        p is clipped to [1e-12, 1 - 1e-12] inside the log.

        Parameters
        ----------
        bandwidth : None or (6,) float; None uses ``bandwidth_``
        """
        if bandwidth is None:
            self._check_fitted()
        h = self.bandwidth_ if bandwidth is None else check_bandwidth(bandwidth)
        if not hasattr(self, "_theta_s"):
            raise RuntimeError("this SuccessModel is not fitted yet: call fit(theta, y) first")
        return self._loo_terms(h)[0]

    def loo_proba(self, bandwidth=None) -> np.ndarray:
        """p̂_LOO(θ_i, i) for every sample, (N,) in the order of ``theta_`` (0 where all weights underflow)."""
        self._check_fitted()
        h = self.bandwidth_ if bandwidth is None else check_bandwidth(bandwidth)
        sums = self._sums(h, np.arange(self._theta_s.shape[0]))
        a, b = sums[:, 0], sums[:, 0] + sums[:, 7]
        p_sorted = np.where(b > 0, a / np.where(b > 0, b, 1.0), 0.0)
        p = np.empty_like(p_sorted)
        p[self._order] = p_sorted
        return p

    def inside_limits(self, theta) -> np.ndarray:
        """(M,) bool: θ within the sampling limits (inclusive)."""
        self._check_fitted()
        theta = check_theta(theta)
        return np.all((theta >= self.limits_[:, 0]) & (theta <= self.limits_[:, 1]), axis=1)

    def kernel_sums(self, theta) -> np.ndarray:
        """(M, 3) [Σ_success w, Σ_failure w, Σ w²] at θ (no limits applied)."""
        self._check_fitted()
        theta = check_theta(theta)
        if self._method() == "local":
            return kernel.predict_sums_local(theta, self._theta_s, self._npos, self.bandwidth_, self.radius_)
        return kernel.predict_sums(theta, self._theta_s, self._npos, self.bandwidth_)

    def predict_proba(self, theta, *, return_diagnostics: bool = False):
        """p̂_h(θ), paper eq. prob_grasp; 0 outside the limits and where every weight underflows.

        The model is not changed (a RuntimeWarning says how many queries underflowed).

        Parameters
        ----------
        theta : (M, 6) float, m and rad
        return_diagnostics : also return what set p to 0

        Returns
        -------
        p : (M,) float in [0, 1]
        diagnostics : dict, only with ``return_diagnostics``: ``outside`` (queries outside the
            sampling limits) and ``underflow`` (queries inside them where every kernel weight
            underflowed)
        """
        self._check_fitted()
        theta = check_theta(theta)
        inside = self.inside_limits(theta)
        p = np.zeros(theta.shape[0])
        sums = self.kernel_sums(theta[inside])
        b = sums[:, 0] + sums[:, 1]
        ok = b > 0
        p_in = np.zeros(b.shape)
        p_in[ok] = sums[ok, 0] / b[ok]
        p[inside] = np.clip(p_in, 0.0, 1.0)
        underflow = int((~ok).sum())
        if underflow:
            warnings.warn(f"{underflow} of {theta.shape[0]} queries are so far from every sample "
                          "that all kernel weights underflow: p = 0 there", RuntimeWarning, stacklevel=2)
        if return_diagnostics:
            return p, {"outside": int((~inside).sum()), "underflow": underflow}
        return p

    # ------------------------------------------------------------------ diagnostics hooks
    def _cutoff_effect(self, n_check=500):
        """The cut-off's effect on p at a random subset of samples, against exact sums.

        Reports max and mean |p_local - p_exact|, the dropped share of kernel
        mass W_drop / (W_in + W_drop) (exact: it bounds |Δp| at each query),
        the budget it was derived from, and the guaranteed but loose bound
        (pairs dropped) · exp(-radius²/2) / W_in.
        """
        n = self._theta_s.shape[0]
        rows = np.sort(self._rng.choice(n, min(n_check, n), replace=False))
        q = self._theta_s[rows]
        exact = kernel.predict_sums(q, self._theta_s, self._npos, self.bandwidth_)
        local = kernel.predict_sums_local(q, self._theta_s, self._npos, self.bandwidth_, self.radius_,
                                          return_counts=True)
        w_ex = exact[:, 0] + exact[:, 1]
        w_in = local[:, 0] + local[:, 1]
        pe = exact[:, 0] / np.maximum(w_ex, 1e-300)
        pl = local[:, 0] / np.maximum(w_in, 1e-300)
        # the exact and the grid kernels differ by constant factors on WRAP/FOURIER axes
        same_form = bool(np.all(np.isin(kernel.plan_axes(self.bandwidth_, kernel._span(self._theta_s)),
                                        (kernel.PLAIN, kernel.CONST))))
        dropped = np.clip(1.0 - w_in / np.maximum(w_ex, 1e-300), 0.0, 1.0) if same_form else np.full(1, np.nan)
        drop_bound = (n - local[:, 3]) * np.exp(-0.5 * self.radius_ ** 2)
        bound = drop_bound / (w_in + drop_bound)
        return dict(radius=float(self.radius_), budget=None if self.radius is not None else float(self.cutoff_budget),
                    n_checked=int(rows.size), max_abs_dp=float(np.max(np.abs(pe - pl))),
                    mean_abs_dp=float(np.mean(np.abs(pe - pl))), max_dropped_share=float(dropped.max()) if same_form else None,
                    mean_dropped_share=float(dropped.mean()) if same_form else None, max_bound=float(bound.max()),
                    mean_neighbours=float(local[:, 3].mean()))

    # ------------------------------------------------------------------ files
    def _metadata(self, provenance):
        return model_metadata(FORMAT, FORMAT_VERSION, {
            "n_samples": int(self.theta_.shape[0]), "n_success": int(self.y_.sum()),
            "bandwidth": self.bandwidth_.tolist(), "limits_from_data": bool(self.limits_from_data_),
            "neighbors": self.neighbors, "radius": float(self.radius_),
            "fit": {k: v for k, v in self.fit_info_.items()},
            "cutoff_effect": self.cutoff_effect_,
        }, provenance)

    def save(self, path) -> None:
        """Write the model as ``.npz`` (no pickles) with its JSON metadata, atomically."""
        self._check_fitted()
        save_model_file(path, FORMAT, FORMAT_VERSION, self.metadata_, theta=self.theta_,
                        y=self.y_.astype(np.int8), bandwidth=self.bandwidth_, limits=self.limits_)

    @classmethod
    def load(cls, path) -> "SuccessModel":
        """Read a model written by :meth:`save`, checking format, version, members, shapes and dtypes.

        Members outside the format are refused before anything is read, and
        each array's header (shape, dtype) is checked before its data is
        (``_read_members``), so a small file cannot make the reader allocate
        gigabytes.
        """
        path = Path(path)
        arrays = read_model_file(path, FORMAT, FORMAT_VERSION)
        meta = _check_metadata(parse_json(str(arrays["metadata"]), path), path)
        theta = check_theta(arrays["theta"], "theta", source=path)
        y = check_labels(arrays["y"], theta.shape[0], source=path)
        if meta.get("n_samples") != theta.shape[0]:
            raise InputError(f"metadata says {meta.get('n_samples')} samples, the file holds {theta.shape[0]}",
                             path=path, field="n_samples")
        h = check_bandwidth(arrays["bandwidth"], source=path)
        limits = check_limits(arrays["limits"], source=path, around_grasp=False)
        model = cls(bandwidth=h, limits=limits, neighbors=meta.get("neighbors", "auto"),
                    radius=float(meta.get("radius", 6.0)))
        model.radius_ = model.radius
        model.theta_, model.y_, model.bandwidth_ = theta, y, h
        restore_fitted(model, limits, meta)
        model.cutoff_effect_ = meta.get("cutoff_effect")
        model._loo_rows = None
        model._rng = np.random.default_rng(0)
        model._prepare()
        return model

    def __repr__(self):
        if hasattr(self, "bandwidth_"):
            return (f"SuccessModel(N={self.theta_.shape[0]}, bandwidth="
                    f"[{', '.join(f'{v:.4g}' for v in self.bandwidth_)}])")
        return f"SuccessModel(bandwidth={self.bandwidth!r}, limits={'given' if self.limits is not None else None})"


#: The members of a model file: dtype kinds allowed and shape (None: any length).
MEMBERS = {"format": ("U", ()), "format_version": ("iu", ()), "theta": ("f", (None, 6)), "y": ("iub", (None,)),
           "bandwidth": ("f", (6,)), "limits": ("f", (6, 2)), "metadata": ("U", ())}
#: Where a task model came from, in its metadata (None when unknown): every model form records these.
PROVENANCE_KEYS = ("sample_file", "sample_sha256", "task", "task_sha256", "task_sampling_sha256", "setup",
                   "simulator_version", "seed", "design")


def model_metadata(fmt: str, version: int, fields: dict, provenance=None) -> dict:
    """A task model file's JSON metadata: its format, taskpose's version, the time, the model's own
    ``fields``, the axes and units, and its provenance (``PROVENANCE_KEYS``, None when unknown)."""
    meta = {"format": fmt, "format_version": version, "taskpose_version": __version__,
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "axes": list(AXES), "units": ["m", "m", "m", "rad", "rad", "rad"], **fields}
    meta.update(dict.fromkeys(PROVENANCE_KEYS))
    meta.update(provenance or {})
    return meta


def save_model_file(path, fmt: str, version: int, metadata: dict, **arrays) -> None:
    """Write a task model as ``.npz`` (no pickles): its format, version, arrays and JSON metadata, atomically."""
    meta = json.dumps(metadata, sort_keys=True, default=str)
    with atomic_write(path, "wb") as fh:
        np.savez(fh, format=np.array(fmt), format_version=np.array(version), **arrays, metadata=np.array(meta))


def read_model_file(path: Path, fmt: str, version: int, members: dict | None = None) -> dict:
    """The arrays of a task model file (``save_model_file``): ``_read_members``, then its format and
    version checked (this taskpose reads versions 1..``version``); InputError naming file and field."""
    if not path.is_file():
        raise InputError("model file not found", path=path)
    arrays = _read_members(path, members)
    if str(arrays["format"]) != fmt:
        raise InputError(f"format {str(arrays['format'])!r} is not {fmt!r}", path=path, field="format")
    found = int(arrays["format_version"])
    if found > version or found < 1:
        raise InputError(f"model format version {found}; this taskpose ({__version__}) reads "
                         f"versions 1..{version}", path=path, field="format_version")
    return arrays


def _read_members(path: Path, members: dict | None = None) -> dict:
    """The arrays of a model file (``inputs.read_npz``): members outside ``members`` (default
    ``MEMBERS``) refused unread, each member's dtype and shape checked from its header, declared
    sizes capped, before any data is read. Every task model's format reads through here."""
    from ..inputs import read_npz

    return read_npz(path, MEMBERS if members is None else members, what="taskpose model file")


def _check_metadata(meta, path) -> dict:
    """The model's metadata: a JSON object whose keys used by ``load`` have the right types."""
    if not isinstance(meta, dict):
        raise InputError("metadata must be a JSON object", path=path, field="metadata")
    if meta.get("neighbors", "auto") not in ("auto", "exact", "local"):
        raise InputError(f"neighbors must be auto, exact or local, got {meta.get('neighbors')!r}", path=path,
                         field="metadata.neighbors")
    radius = meta.get("radius", 6.0)
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not (np.isfinite(radius) and radius > 0):
        raise InputError(f"radius must be a positive number, got {radius!r}", path=path, field="metadata.radius")
    for key, kind in (("fit", dict), ("cutoff_effect", (dict, type(None))), ("limits_from_data", bool)):
        if key in meta and not isinstance(meta[key], kind):
            raise InputError(f"wrong type {type(meta[key]).__name__}", path=path, field=f"metadata.{key}")
    return meta
