"""A success model with parametric boundaries: soft faces and soft star-shaped bodies around θ = 0 (issue 17).

The paper's Nadaraya-Watson estimate (:mod:`taskpose.success.model`) smooths
every edge of the success region over one bandwidth per axis; with 3,300
samples in six dimensions that bandwidth is a sizeable share of each axis, so
steep edges come out soft and the canonical grasp is averaged with its failing
neighbours (Task 1: p(0) = 0.78 where the cell succeeds 100 of 100). This model
instead writes the region's boundary down and fits it by maximum likelihood:

    p(θ) = p0 · Π_m σ(α_m − β_m · u) · Π_j σ((1 − d_j(u)) / s_j),          p = 0 beyond the limits,

    d_j(u) = (Σ_k (|u_k| / c_jk^{sign u_k})^{q_j})^{1/q_j},

with u the displacement in units of the task's limits on its side of 0
(u_k = θ_k / hi_k for θ_k >= 0, θ_k / |lo_k| below), σ the logistic function.

- **Faces** (``faces``, F of them): each σ(α − β·u) is a soft half-space
  β·u < α; their product is a soft convex polytope around θ = 0. Twelve
  axis-aligned faces make a box (the product shape), tilted faces take
  constraints that mix axes (a translation and a rotation that add up at the
  hole), and the softness of every face is its own (1 / |β|).
- **Stars** (``stars``, S of them): a soft ℓ_q body with 12 per-side scales
  c, exponent q in [0.3, 64] and softness s: q → ∞ is a box, 2 an ellipsoid,
  1 a diamond, q < 1 a cross that reaches far along each axis but fails soon
  off-axis (measured on Task 1: tz succeeds alone up to 0.85 of its limit, and
  fails from 0.1 with small displacements on the other axes).
- p0 ≤ 1 is the success rate at the heart of the region.

Every factor is 1 − O(e^{−1/s}) at θ = 0 and falls along the rays away from it,
so the region is star-shaped about the canonical grasp: p(t·v) does not rise
with t by more than 1 − σ(min α) (α >= ``ALPHA_MIN`` by a bound); d_j is
non-decreasing in every |u_k|, so the stars are also monotone axis by axis.

**The limits fail** (``limit_trials``). The paper found each axis's limits "by
manually guiding the end effector away from the canonical grasp pose along
each dimension until the task execution always failed" (Sec. 3.2, Table 1).
That is a measurement the samples rarely see (few of them lie near one axis
far from 0), so it enters the likelihood as ``limit_trials`` failures at each
of the 12 single-axis limit points (default 10, the paper's trials per point;
0 leaves it out).

**Fit**: L-BFGS-B on the penalised negative log-likelihood with its analytic
gradient, scales and softnesses on a log scale, ``n_starts`` starts (the first
an axis-aligned box at 0.8 of the limits, softness 0.1; the rest with random
tilted faces and star scales; the best objective wins). The penalty
``penalty`` · Σ|β|² keeps faces finite on separable data (without it a clean
edge drives |β| → ∞). The default size, 12 faces and no star, had the best
held-out log-likelihood summed over the four tasks on 4-fold cross-validation
of the shipped samples (a fifth held out, ``scripts/study_models.py``): per
sample -0.787 against -0.800 with one star and -0.857 with 20 faces and one
star. A star helps Tasks 1 and 2 and on the synthetic ellipsoids (the tests
use one), and costs on Tasks 3 and 4 at three starts.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy.special import expit, log_expit

from ..errors import InputError
from ..inputs import parse_json
from ..tasks import check_limits, limit_units
from .model import (P_CLIP, check_labels, check_theta, model_box, model_metadata, read_model_file, restore_fitted,
                    save_model_file)

__all__ = ["BoundaryModel", "FORMAT", "FORMAT_VERSION"]

FORMAT = "taskpose.boundary_model"
FORMAT_VERSION = 1
#: The members of a model file: dtype kinds and shape (None: any length), as ``model._read_members`` checks them.
MEMBERS = {"format": ("U", ()), "format_version": ("iu", ()), "params": ("f", (None,)),
           "structure": ("iu", (2,)), "limits": ("f", (6, 2)), "metadata": ("U", ())}
Q_MIN, Q_MAX = 0.3, 64.0          # a star's exponent: a cross ... a box
ALPHA_MIN = 2.0                    # a face passes at least this many softnesses outside θ = 0: σ(2) = 0.88
SCALE_BOUNDS = (0.02, 20.0)        # a star's scales, in limit units
SOFT_BOUNDS = (2e-3, 2.0)          # a star's softness, in units of d
LOGIT_P0_BOUNDS = (-4.0, 14.0)
INIT_EDGE, INIT_SOFT = 0.8, 0.1    # the first start: a box at 0.8 of the limits, softness 0.1


class _Layout:
    """Where each parameter lives in the flat vector x.

    [α (F), β (F·6), log c (S·12), η_q (S), log s (S), logit p0]; q = Q_MIN + exp(η_q).
    """

    def __init__(self, faces, stars):
        self.F, self.S = int(faces), int(stars)
        self.a = slice(0, self.F)
        self.b = slice(self.F, 7 * self.F)
        o = 7 * self.F
        self.c = slice(o, o + 12 * self.S)
        self.q = slice(o + 12 * self.S, o + 13 * self.S)
        self.s = slice(o + 13 * self.S, o + 14 * self.S)
        self.p0 = o + 14 * self.S
        self.n = self.p0 + 1

    def bounds(self):
        b = [(ALPHA_MIN, None)] * self.F + [(None, None)] * (6 * self.F)
        b += [tuple(np.log(SCALE_BOUNDS))] * (12 * self.S)
        b += [(np.log(1e-3), np.log(Q_MAX - Q_MIN))] * self.S
        b += [tuple(np.log(SOFT_BOUNDS))] * self.S
        return b + [LOGIT_P0_BOUNDS]


def _log_p(x, lay, u, grad=False):
    """log p at scaled poses u (N, 6), and with ``grad`` the pieces of its gradient.

    Returns (log p (N,), pieces): for the faces σ(−Z) (N, F), Z = α − u·βᵀ;
    for each star the (N,) and (N, 6) terms of its chain rule (``_objective``).
    """
    n = u.shape[0]
    lp = np.full(n, float(log_expit(x[lay.p0])))
    parts = {}
    if lay.F:
        A = x[lay.a]
        B = x[lay.b].reshape(lay.F, 6)
        Z = A[None, :] - u @ B.T
        lp += log_expit(Z).sum(axis=1)
        if grad:
            parts["faces"] = expit(-Z)
    if lay.S:
        au = np.abs(u)
        pos = u >= 0
        zero = au <= 0.0
        with np.errstate(divide="ignore"):
            la = np.where(zero, -np.inf, np.log(np.where(zero, 1.0, au)))
        logc = x[lay.c].reshape(lay.S, 6, 2)
        stars = []
        for j in range(lay.S):
            q = Q_MIN + np.exp(x[lay.q][j])
            s = np.exp(x[lay.s][j])
            ell = la - np.where(pos, logc[j, :, 1], logc[j, :, 0])
            m = ell.max(axis=1)
            allz = ~np.isfinite(m)
            m = np.where(allz, 0.0, m)
            e = np.exp(q * (ell - m[:, None]))
            S = np.where(allz, 1.0, e.sum(axis=1))
            logd = m + np.log(S) / q
            d = np.where(allz, 0.0, np.exp(logd))
            z = (1.0 - d) / s
            lp += log_expit(z)
            if grad:
                w = e / S[:, None]
                dq = np.where(allz, 0.0, (np.sum(w * np.where(zero, 0.0, ell), axis=1) - logd) / q)
                sig = expit(-z)
                stars.append(dict(dlogd=sig * (-d / s), w=w, pos=pos, dq=dq * (q - Q_MIN), ds=sig * (-z)))
        if grad:
            parts["stars"] = stars
    return lp, parts


def _objective(x, lay, u, y, wt, penalty):
    """Penalised negative log-likelihood and its gradient in x."""
    lp, parts = _log_p(x, lay, u, grad=True)
    p = np.exp(lp)
    pc = np.minimum(p, 1.0 - P_CLIP)
    ll = np.where(y == 1, lp, np.log1p(-pc))
    g = np.where(y == 1, 1.0, np.where(p < 1.0 - P_CLIP, -p / (1.0 - pc), 0.0)) * wt      # ∂ℓ/∂log p
    grad = np.zeros_like(x)
    if lay.F:
        E = parts["faces"] * g[:, None]
        grad[lay.a] = E.sum(axis=0)
        grad[lay.b] = -(E.T @ u).ravel()
    for j, st in enumerate(parts.get("stars", [])):
        base = g * st["dlogd"]
        gc = -(base[:, None] * st["w"])                      # ∂ℓ/∂log c of the side in use
        gj = np.stack([np.where(~st["pos"], gc, 0.0).sum(axis=0), np.where(st["pos"], gc, 0.0).sum(axis=0)], axis=1)
        grad[lay.c.start + 12 * j: lay.c.start + 12 * (j + 1)] = gj.ravel()
        grad[lay.q.start + j] = (base * st["dq"]).sum()
        grad[lay.s.start + j] = (g * st["ds"]).sum()
    grad[lay.p0] = (g * expit(-x[lay.p0])).sum()
    f = -float((ll * wt).sum())
    grad = -grad
    if lay.F and penalty:
        B = x[lay.b]
        f += penalty * float(B @ B)
        grad[lay.b] += 2.0 * penalty * B
    return f, grad


def _start(lay, rng, first):
    """A starting vector: the axis box (``first``), else random tilted faces and star scales."""
    x = np.zeros(lay.n)
    a = np.full(lay.F, 1.0 / INIT_SOFT)
    B = np.zeros((lay.F, 6))
    for m in range(lay.F):
        if m < 12 and first:
            k, side = divmod(m, 2)
            B[m, k] = (1.0 if side else -1.0) / (INIT_EDGE * INIT_SOFT)
        else:
            v = rng.normal(size=6)
            if m < 12:
                k, side = divmod(m, 2)
                v[k] += (3.0 if side else -3.0)
            B[m] = v / np.linalg.norm(v) / (rng.uniform(0.5, 1.2) * INIT_SOFT)
    x[lay.a], x[lay.b] = a, B.ravel()
    if lay.S:
        if first:
            x[lay.c] = np.log(1.0)
            x[lay.q] = np.log(2.0 - Q_MIN)
        else:
            x[lay.c] = rng.normal(np.log(1.0), 0.5, 12 * lay.S)
            x[lay.q] = np.log(rng.uniform(0.4, 4.0, lay.S) - Q_MIN + 1e-3)
        x[lay.s] = np.log(INIT_SOFT)
    x[lay.p0] = 4.0
    lo = np.array([b[0] if b[0] is not None else -np.inf for b in lay.bounds()])
    hi = np.array([b[1] if b[1] is not None else np.inf for b in lay.bounds()])
    return np.clip(x, lo + 1e-9, hi - 1e-9)


class BoundaryModel:
    """P(X=1|θ) as a soft polytope times soft ℓ_q bodies around θ = 0, fitted by maximum likelihood.

    Parameters
    ----------
    limits : None or (6, 2) float, optional
        Sampling limits (m, rad) of the task; p = 0 outside, and the unit of
        u. None takes the samples' bounding box, with a warning.
    faces : int
        Soft half-spaces (the first start puts 12 of them on the axes).
    stars : int
        Soft ℓ_q bodies with per-side scales and a learned exponent.
    penalty : float
        Weight of Σ|β|² (β in 1 / limit units) against the log-likelihood.
    limit_trials : float
        Failures counted at each of the 12 single-axis limit points (the
        paper's definition of the limits); 0 leaves them out.
    n_starts : int
        Starts of the optimiser; the best penalised objective is kept.
    max_iter : int
        L-BFGS-B iterations per start.
    random_state : None, int or Generator
        For the random starts.

    Attributes
    ----------
    limits_ : (6, 2) float, m and rad
    limits_from_data_ : bool
    params_ : (P,) float, the flat parameter vector (see ``faces_`` etc. for its parts)
    p0_ : float, success rate at the heart of the region
    alpha_ : (F,) float, beta_ : (F, 6) float (1 / limit units), the faces σ(α − β·u)
    star_scale_ : (S, 6, 2) float, per axis [below 0, above 0], limit units
    star_q_ : (S,) float, star_softness_ : (S,) float
    fit_info_ : dict, objective, log_likelihood, n_iter, converged, time_s, starts (objective per start), ...
    metadata_ : dict, provenance written into the model file

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> lim = np.tile([-1.0, 1.0], (6, 1))
    >>> theta = rng.uniform(-1, 1, (1500, 6))
    >>> y = (np.abs(theta[:, 0]) < 0.5).astype(int)
    >>> model = BoundaryModel(limits=lim, faces=12, stars=0, n_starts=1, random_state=0).fit(theta, y)
    >>> float(model.predict_proba(np.zeros((1, 6)))[0]) > 0.95
    True
    """

    def __init__(self, *, limits=None, faces=12, stars=0, penalty=1e-3, limit_trials=10.0, n_starts=3,
                 max_iter=500, random_state=0):
        self.limits = limits
        self.faces = faces
        self.stars = stars
        self.penalty = penalty
        self.limit_trials = limit_trials
        self.n_starts = n_starts
        self.max_iter = max_iter
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def _check_options(self):
        for name in ("faces", "stars", "n_starts", "max_iter"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= (1 if name in ("n_starts", "max_iter") else 0)):
                raise InputError(f"{name} must be a non-negative integer (n_starts, max_iter >= 1), got {v!r}",
                                 field=name)
        if self.faces + self.stars == 0:
            raise InputError("need at least one face or star", field="faces")
        for name in ("penalty", "limit_trials"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be finite and >= 0, got {v!r}", field=name)

    def fit(self, theta, y, *, provenance=None):
        """Fit to samples.

        Parameters
        ----------
        theta : (N, 6) float, grasp displacements (m, rad)
        y : (N,) int in {0, 1}, task outcome
        provenance : dict, optional
            Stored in ``metadata_`` and the model file (sample file hash,
            task name and hash, ``task_sampling_sha256``, setup, seed, ...).

        Returns
        -------
        self
        """
        from scipy.optimize import minimize

        self._check_options()
        theta = check_theta(theta)
        y = check_labels(y, theta.shape[0])
        n = theta.shape[0]
        npos = int(y.sum())
        if n < 2 or npos == 0 or npos == n:
            raise InputError(f"need samples of both outcomes, got {npos} successes of {n}", field="y")
        lim, self.limits_from_data_ = model_box(self.limits, theta)
        self.limits_ = lim
        t0 = time.perf_counter()
        th, yy, wt = theta, y.astype(np.float64), np.ones(n)
        n_lim = 0
        if self.limit_trials > 0:
            pts = []
            for k in range(6):
                for v in lim[k]:
                    if v != 0.0:
                        row = np.zeros(6)
                        row[k] = v
                        pts.append(row)
            n_lim = len(pts)
            th = np.vstack([theta, pts])
            yy = np.concatenate([yy, np.zeros(n_lim)])
            wt = np.concatenate([wt, np.full(n_lim, float(self.limit_trials))])
        u = limit_units(th, lim)
        lay = _Layout(self.faces, self.stars)
        rng = np.random.default_rng(self.random_state)
        bounds = lay.bounds()
        best, runs = None, []
        for k in range(int(self.n_starts)):
            x0 = _start(lay, rng, first=(k == 0))
            res = minimize(_objective, x0, args=(lay, u, yy, wt, float(self.penalty)), jac=True, method="L-BFGS-B",
                           bounds=bounds, options=dict(maxiter=int(self.max_iter), maxfun=4 * int(self.max_iter),
                                                       ftol=1e-6, gtol=1e-5))
            runs.append(dict(objective=float(res.fun), n_iter=int(res.nit), converged=bool(res.success)))
            if best is None or res.fun < best.fun:
                best = res
        self._set_params(best.x)
        lp = _log_p(best.x, lay, limit_units(theta, lim))[0]
        p = np.exp(lp)
        ll = float(np.where(y == 1, lp, np.log1p(-np.minimum(p, 1 - P_CLIP))).sum())
        self.fit_info_ = dict(objective=float(best.fun), log_likelihood=ll, n_iter=int(best.nit),
                              converged=bool(best.success), message=str(best.message), n_params=lay.n,
                              time_s=time.perf_counter() - t0, n_samples=n, n_success=npos,
                              limit_points=n_lim, starts=runs)
        self.metadata_ = self._metadata(provenance)
        return self

    def _set_params(self, x):
        lay = _Layout(self.faces, self.stars)
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (lay.n,) or not np.all(np.isfinite(x)):
            raise InputError(f"parameters: expected {lay.n} finite values for {lay.F} faces and {lay.S} stars, "
                             f"got shape {x.shape}", field="params")
        self._lay = lay
        self.params_ = x
        self.p0_ = float(expit(x[lay.p0]))
        self.alpha_ = x[lay.a].copy()
        self.beta_ = x[lay.b].reshape(lay.F, 6).copy()
        self.star_scale_ = np.exp(x[lay.c]).reshape(lay.S, 6, 2)
        self.star_q_ = Q_MIN + np.exp(x[lay.q])
        self.star_softness_ = np.exp(x[lay.s])

    # ------------------------------------------------------------------ using it
    def _check_fitted(self):
        if not hasattr(self, "params_"):
            raise RuntimeError("this BoundaryModel is not fitted yet: call fit(theta, y) or BoundaryModel.load(path)")

    def inside_limits(self, theta) -> np.ndarray:
        """(M,) bool: θ within the sampling limits (inclusive)."""
        self._check_fitted()
        theta = check_theta(theta)
        return np.all((theta >= self.limits_[:, 0]) & (theta <= self.limits_[:, 1]), axis=1)

    def predict_proba(self, theta, chunk: int = 65536, *, return_diagnostics: bool = False):
        """p(θ), 0 outside the limits. The model is not changed.

        Parameters
        ----------
        theta : (M, 6) float, m and rad
        chunk : queries evaluated at once (memory, not the result)
        return_diagnostics : also return what set p to 0

        Returns
        -------
        p : (M,) float in [0, 1]
        diagnostics : dict, only with ``return_diagnostics``: ``outside`` (queries outside the
            sampling limits; the model has no kernel weights to underflow)
        """
        self._check_fitted()
        theta = check_theta(theta)
        p = np.zeros(theta.shape[0])
        inside = self.inside_limits(theta)
        idx = np.flatnonzero(inside)
        for s in range(0, idx.size, chunk):
            rows = idx[s:s + chunk]
            p[rows] = np.exp(_log_p(self.params_, self._lay, limit_units(theta[rows], self.limits_))[0])
        p = np.clip(p, 0.0, 1.0)
        if return_diagnostics:
            return p, {"outside": int((~inside).sum())}
        return p

    def log_likelihood(self, theta, y) -> float:
        """Σ log p(y_i | θ_i) at given samples, p clipped to [1e-12, 1 − 1e-12]."""
        theta = check_theta(theta)
        y = check_labels(y, theta.shape[0])
        p = np.clip(self.predict_proba(theta), P_CLIP, 1 - P_CLIP)
        return float(np.where(y == 1, np.log(p), np.log1p(-p)).sum())

    # ------------------------------------------------------------------ files
    def _options(self):
        return dict(faces=int(self.faces), stars=int(self.stars), penalty=float(self.penalty),
                    limit_trials=float(self.limit_trials), n_starts=int(self.n_starts), max_iter=int(self.max_iter),
                    random_state=self.random_state if isinstance(self.random_state, (int, type(None))) else None)

    def _metadata(self, provenance):
        return model_metadata(FORMAT, FORMAT_VERSION, {
            "model": "boundary", "options": self._options(),
            "n_samples": int(self.fit_info_["n_samples"]), "n_success": int(self.fit_info_["n_success"]),
            "limits_from_data": bool(self.limits_from_data_), "p0": self.p0_,
            "fit": dict(self.fit_info_),
        }, provenance)

    def save(self, path) -> None:
        """Write the model as ``.npz`` (no pickles) with its JSON metadata, atomically."""
        self._check_fitted()
        save_model_file(path, FORMAT, FORMAT_VERSION, self.metadata_, params=self.params_,
                        structure=np.array([self._lay.F, self._lay.S], dtype=np.int64), limits=self.limits_)

    @classmethod
    def load(cls, path) -> "BoundaryModel":
        """Read a model written by :meth:`save`, checking format, version and shapes."""
        path = Path(path)
        arrays = read_model_file(path, FORMAT, FORMAT_VERSION, MEMBERS)  # names, dtypes, shapes checked before data
        meta = parse_json(str(arrays["metadata"]), path)  # bounded depth; malformed JSON is an InputError
        if not isinstance(meta, dict) or not isinstance(meta.get("options", {}), dict) \
                or not isinstance(meta.get("fit", {}), dict):
            raise InputError("metadata must be a JSON object (with objects for options and fit)", path=path,
                             field="metadata")
        structure = np.asarray(arrays["structure"])
        if structure.shape != (2,) or np.any(structure < 0):
            raise InputError(f"structure: expected [faces, stars], got {structure.tolist()}", path=path,
                             field="structure")
        opts = dict(meta.get("options", {}))
        opts.update(faces=int(structure[0]), stars=int(structure[1]))
        limits = check_limits(arrays["limits"], source=path, around_grasp=False)
        model = cls(limits=limits, **{k: v for k, v in opts.items() if k in
                                      ("faces", "stars", "penalty", "limit_trials", "n_starts", "max_iter",
                                       "random_state")})
        restore_fitted(model, limits, meta)
        try:
            model._set_params(arrays["params"])
        except InputError as exc:
            raise InputError(exc.reason, path=path, field="params") from None
        return model

    def __repr__(self):
        if hasattr(self, "params_"):
            return (f"BoundaryModel(faces={self._lay.F}, stars={self._lay.S}, p0={self.p0_:.4f}, "
                    f"q={[round(float(q), 2) for q in self.star_q_]})")
        return f"BoundaryModel(faces={self.faces}, stars={self.stars})"
