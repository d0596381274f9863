"""The active sampling design: attempts where the current task model is least certain (issue 17).

A run of the ``active`` design is a sequence of blocks of attempt indices:

- the **warm start**, attempts 0 .. W−1: the centred design's draws
  (``design_theta(..., "centred")``), the same displacements a centred run of
  the same seed makes, so that the first model sees a space-filling sample;
- then **batches** of B attempts. Before batch b the task model
  (``BoundaryModel``, refit on every valid sample of the attempts before the
  batch) chooses the batch's model slots from a pool of candidates drawn from
  the centred design: those that most reduce the variance of its p̂ where the
  model is used, averaged over the centred design (where pose estimates land,
  and where the held-out off-axis checks are drawn) and the six axes (the
  controlled experiments), in the Fisher-information approximation at the
  fitted parameters (``variance_reducing_batch``: a sequential I-optimal
  design). Where success has steep edges, an attempt's information lies at
  the edge, so the picks go to the success boundary where the model is least
  sure of it, and spread along it.
- A share ``explore`` of every batch's slots (spread evenly through the batch)
  keeps the centred design's own draw at that index: the samples keep a
  density that is positive over the whole box, so a model fitted on them stays
  consistent where the current model is confidently wrong, and the held-out
  off-axis checks (drawn from the centred design) are not left without
  samples nearby.

Batch b's displacements are a function of the run seed and of the outcomes
of the attempts before it, and of nothing else (not the budget N, the number
of workers or where a run was interrupted): so the first N attempts of a run
are the active design's N-attempt sample, any number of workers gives the
same log, and a resumed run recomputes its current batch from the logged
outcomes and continues it byte for byte. The refit is deterministic (fixed
starts); the proposals are whole candidates of a seeded pool, so a last-bit
difference in a refit could change a proposal only if two candidates' scores
fell within that difference of each other.
"""
from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError
from .procedure import sample_displacement

__all__ = ["ActiveDesign", "ActiveSampler", "DESIGN_VERSION", "MODEL_OPTIONS", "log_p_gradient", "information_rows",
           "information_matrix", "target_matrix", "variance_reducing_batch"]

#: Version of the proposal rule, in the log's metadata: a log is resumed only by the rule that wrote it.
DESIGN_VERSION = 1
#: The task model that proposes (``BoundaryModel``'s options, pinned so that a change of its defaults
#: does not silently change the design of a resumed run).
MODEL_OPTIONS = dict(faces=12, stars=0, penalty=1e-3, limit_trials=10.0, n_starts=1, max_iter=500,
                     random_state=0)
#: The target of the proposals: this share of the weight on the six axes (the controlled experiments),
#: the rest on the centred design (the off-axis checks, where estimates land) ...
AXIS_SHARE = 0.5
#: ... with this many points per axis through its limits.
AXIS_POINTS = 21
#: Ridge on the information matrix, relative to its mean eigenvalue.
RIDGE = 1e-6
#: Spawn-key suffix of a batch's candidate pool (apart from the attempts' and the designs' streams).
_POOL_STREAM = 2


@dataclass(frozen=True)
class ActiveDesign:
    """Parameters of the active design (see the module docstring).

    Parameters
    ----------
    warm_start : int, attempts from the centred design before the first model
    batch : int, attempts per batch; the model is refit between batches
    explore : float in [0, 1], share of each batch's attempts drawn from the centred design
    pool : int, candidates scored per model-chosen attempt

    Notes
    -----
    The defaults were chosen on the boundary model's mean error against known steep truths
    (the product shapes of ``scripts/learning_curve.py``, Tasks 1 and 3, seeds 100 and 101):
    ``explore`` 0.1 and 0.25 gave the same error at 1,100, 2,200 and 3,300 attempts (within
    3 %), so the larger share, which keeps the samples' density positive everywhere, stays; a
    warm start of 200 with batches of 50 did no better than 300 with 100 at 1,100 attempts
    (within 2 %), at twice the refits. Between two batches the refit and the choice take
    seconds, growing with N (``benchmarks/bench_active.py`` measures them).
    """

    warm_start: int = 300
    batch: int = 100
    explore: float = 0.25
    pool: int = 20

    def __post_init__(self):
        for name in ("warm_start", "batch", "pool"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise InputError(f"must be an integer >= 1, got {v!r}", field=name)
        if not (isinstance(self.explore, (int, float, np.floating)) and 0.0 <= float(self.explore) <= 1.0):
            raise InputError(f"must be a share in [0, 1], got {self.explore!r}", field="explore")

    def metadata(self) -> dict[str, str]:
        """The ``# design_<key>: value`` lines of a log (all must agree for it to be resumed)."""
        model = " ".join(f"{k}={v}" for k, v in MODEL_OPTIONS.items())
        return {"design_version": str(DESIGN_VERSION), **{f"design_{k}": repr(v) if isinstance(v, float) else str(v)
                                                           for k, v in asdict(self).items()},
                "design_model": f"boundary {model}"}

    def block(self, index: int) -> tuple[int, int, int]:
        """(b, start, stop): the block of attempt ``index``; b = −1 for the warm start, [start, stop) its indices."""
        if index < self.warm_start:
            return -1, 0, self.warm_start
        b = (index - self.warm_start) // self.batch
        start = self.warm_start + b * self.batch
        return b, start, start + self.batch

    def exploring(self, j: int) -> bool:
        """Slot j (0 .. batch−1) of a batch keeps the centred draw: ⌊(j+1)ε⌋ > ⌊jε⌋ (evenly spread)."""
        e = float(self.explore)  # + 1e-9: shares such as 0.3 are not exact in binary
        return int(np.floor((j + 1) * e + 1e-9)) > int(np.floor(j * e + 1e-9))


class ActiveSampler:
    """The active design's displacements for one run.

    Parameters
    ----------
    limits : (6, 2) float, m and rad, the task's sampling limits
    seed : int, the run seed
    design : ActiveDesign
    centred : callable index -> (6,) θ, the centred design's draw of an attempt
        (``runner.design_theta`` with ``"centred"``)

    Feed it every attempt in index order (``record``); ``thetas(start, stop)`` then gives the
    block's displacements from the valid attempts before ``start``.
    """

    def __init__(self, limits, seed: int, design: ActiveDesign, centred):
        self.limits = np.asarray(limits, dtype=np.float64)
        self.seed = int(seed)
        self.design = design
        self.centred = centred
        self._index: list[int] = []
        self._theta: list[np.ndarray] = []
        self._y: list[int] = []

    def record(self, attempt) -> None:
        """Take one attempt (``Attempt``) of the run; invalid ones are no samples and are skipped."""
        if attempt.valid:
            self._index.append(int(attempt.index))
            self._theta.append(np.asarray(attempt.theta, dtype=np.float64))
            self._y.append(int(attempt.y))

    def model(self, before: int):
        """The BoundaryModel fitted on the valid attempts with index < ``before``, or None without both outcomes."""
        from ..success.boundary import BoundaryModel

        n = int(np.searchsorted(np.asarray(self._index, dtype=np.int64), before))
        y = np.asarray(self._y[:n], dtype=np.int8)
        if n < 2 or y.min() == y.max():
            return None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return BoundaryModel(limits=self.limits, **MODEL_OPTIONS).fit(np.stack(self._theta[:n]), y)

    def thetas(self, start: int, stop: int) -> list[tuple]:
        """Displacements of attempts [start, stop) of one block (a block's start, any stop inside it).

        Returns
        -------
        list of (6,) tuples of float, m and rad
        """
        b, first, end = self.design.block(start)
        if first != start or stop > end:
            raise ValueError(f"[{start}, {stop}) is not within one block (block {b} is [{first}, {end}))")
        if b < 0:
            return [self.centred(k) for k in range(start, stop)]
        slots = [j for j in range(self.design.batch) if not self.design.exploring(j)]
        picks = self._propose(b, start, len(slots))
        chosen = dict(zip(slots, picks))
        out = []
        for k in range(start, stop):
            theta = chosen.get(k - start)
            out.append(self.centred(k) if theta is None else theta)
        return out

    def _propose(self, b: int, start: int, m: int) -> list[tuple]:
        """m candidates for batch b, in the order chosen; [] when no model can be fitted (centred draws then)."""
        if m == 0:
            return []
        model = self.model(start)
        if model is None:
            return []
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(int(b), _POOL_STREAM)))
        pool = np.array([sample_displacement(self.limits, rng, "centred") for _ in range(m * self.design.pool)])
        n = int(np.searchsorted(np.asarray(self._index, dtype=np.int64), start))
        order = variance_reducing_batch(model, np.stack(self._theta[:n]), pool, m)
        return [tuple(float(v) for v in pool[i]) for i in order]


def log_p_gradient(model, theta):
    """p(θ) of a fitted faces-only ``BoundaryModel`` and the gradient of log p in its parameters.

    log p = log σ(logit p0) + Σ_m log σ(α_m − β_m · u), u = θ in units of the limits (``boundary``),
    so ∂/∂α_m = σ(−Z_m), ∂/∂β_mk = −σ(−Z_m) u_k, ∂/∂logit p0 = 1 − p0, Z_m = α_m − β_m · u.

    Parameters
    ----------
    model : BoundaryModel without stars
    theta : (M, 6) float, m and rad, inside the limits

    Returns
    -------
    p : (M,) float
    grad : (M, 7 F + 1) float, in the order of ``model.params_`` ([α (F), β (F, 6) row-major, logit p0])
    """
    from scipy.special import expit

    from ..tasks import limit_units

    if model.star_q_.size:
        raise ValueError("log_p_gradient covers the faces of a BoundaryModel; this one has stars")
    u = limit_units(np.asarray(theta, dtype=np.float64).reshape(-1, 6), model.limits_)
    sig = expit(-(model.alpha_[None, :] - u @ model.beta_.T))            # σ(−Z), (M, F)
    grad = np.concatenate([sig, (-sig[:, :, None] * u[:, None, :]).reshape(len(u), -1),
                           np.full((len(u), 1), 1.0 - model.p0_)], axis=1)
    return model.predict_proba(theta), grad


def information_rows(p, grad, weight=1.0):
    """Rows v with v vᵀ = an attempt's Fisher information: (∂p/∂x)(∂p/∂x)ᵀ / (p (1 − p)) = p g gᵀ / (1 − p).

    Parameters
    ----------
    p : (M,) float; grad : (M, P) float, ∂ log p / ∂x (``log_p_gradient``); weight : attempts per point

    Returns
    -------
    (M, P) float
    """
    pc = np.clip(p, 1e-9, 1.0 - 1e-9)
    return grad * np.sqrt(weight * pc / (1.0 - pc))[:, None]


def information_matrix(model, theta) -> np.ndarray:
    """The Fisher information of attempts at ``theta`` (N, 6) for the fit of ``model``, (P, P).

    Σ v vᵀ over the attempts, plus what the fit adds to its likelihood: ``limit_trials``
    failures at each single-axis limit and the penalty ``penalty`` · Σ|β|² (its Hessian 2 · penalty).
    """
    lim = model.limits_
    k = model.params_.size
    info = np.zeros((k, k))
    if len(theta):
        V = information_rows(*log_p_gradient(model, theta))
        info += V.T @ V
    if model.limit_trials > 0:
        pts = np.array([np.where(np.arange(6) == j, v, 0.0) for j in range(6) for v in lim[j] if v != 0.0])
        V = information_rows(*log_p_gradient(model, pts), weight=float(model.limit_trials))
        info += V.T @ V
    F = model.alpha_.size
    beta = np.arange(F, 7 * F)
    info[beta, beta] += 2.0 * float(model.penalty)
    return info


def target_matrix(model, pool) -> np.ndarray:
    """A, (P, P): the mean of ∇p ∇pᵀ over the pool (weight 1 − ``AXIS_SHARE``) and the axis grid
    (weight ``AXIS_SHARE``), so that tr(I⁻¹ A) is the mean linearised variance of p̂ over them."""
    lim = model.limits_
    grid = np.zeros((6 * AXIS_POINTS, 6))
    for j in range(6):
        grid[j * AXIS_POINTS:(j + 1) * AXIS_POINTS, j] = np.linspace(lim[j, 0], lim[j, 1], AXIS_POINTS)
    A = 0.0
    for points, weight in ((pool, 1.0 - AXIS_SHARE), (grid, AXIS_SHARE)):
        p, g = log_p_gradient(model, points)
        D = g * p[:, None]                                                  # ∇p = p ∇log p
        A = A + weight * (D.T @ D) / len(points)
    return A


def variance_reducing_batch(model, theta_data, pool, m: int) -> list[int]:
    """The m candidates of ``pool`` that most reduce the model's predictive variance where it is used.

    The target is the variance of p̂, in the linearised (Fisher-information) approximation
    at the fitted parameters, averaged over the pool itself (draws of the centred design:
    where pose estimates land and the off-axis checks are drawn; weight 1 − ``AXIS_SHARE``) and
    over ``AXIS_POINTS`` points per axis through the limits (the controlled experiments;
    weight ``AXIS_SHARE``): tr(I⁻¹ A), I the information of the samples so far (with the
    fit's limit points and penalty), A the mean of ∇p ∇pᵀ over the target points. Candidates
    are taken greedily, each the one that lowers tr(I⁻¹ A) most once the ones before it are
    in I (rank-one updates): a sequential I-optimal design. On a steep edge the information
    of an attempt lies at the edge, so the picks go to the success boundary, and spread
    along it, since a second attempt where one already is tells the model less.

    Parameters
    ----------
    model : fitted BoundaryModel without stars (``MODEL_OPTIONS``)
    theta_data : (N, 6) float, the displacements it was fitted on (m, rad)
    pool : (K, 6) float, candidates (m, rad)
    m : int, how many to choose (<= K)

    Returns
    -------
    list of m indices into ``pool``, in the order chosen
    """
    info = information_matrix(model, theta_data)
    k = info.shape[0]
    info += np.eye(k) * (RIDGE * np.trace(info) / k + 1e-12)              # directions the data leave open
    A = target_matrix(model, pool)
    p_c, g_c = log_p_gradient(model, pool)
    C = np.linalg.inv(info)
    C = 0.5 * (C + C.T)
    B = C @ A @ C
    Vc = information_rows(p_c, g_c)
    den = 1.0 + np.einsum("ij,jk,ik->i", Vc, C, Vc)
    num = np.einsum("ij,jk,ik->i", Vc, B, Vc)                              # tr(I⁻¹A) falls by num / den
    taken = np.zeros(len(pool), dtype=bool)
    chosen = []
    for _ in range(int(m)):
        c = int(np.argmax(np.where(taken, -np.inf, num / den)))
        chosen.append(c)
        taken[c] = True
        v = Vc[c]
        s_ = C @ v
        d = 1.0 + v @ s_
        t = C @ (A @ s_)
        sAs = float(s_ @ A @ s_)
        vs, vt = Vc @ s_, Vc @ t
        den = den - vs ** 2 / d                                            # Sherman-Morrison, C ← (I + v vᵀ)⁻¹
        num = num - 2.0 * vs * vt / d + sAs * vs ** 2 / d ** 2
        C = C - np.outer(s_, s_) / d
        B = B - (np.outer(s_, t) + np.outer(t, s_)) / d + sAs * np.outer(s_, s_) / d ** 2
    return chosen
