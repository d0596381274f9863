"""Matching estimates to ground-truth instances, as the BOP toolkit does.

For each target (image, object, ``inst_count``) the estimates of that
object are sorted by score (highest first); duplicates are dropped, only the
best ``inst_count`` are kept and the rest counted as extras. In score order
each kept estimate takes the not yet matched ground-truth instance of its
object with the lowest error (Hodaň et al., BOP: Benchmark for 6D Object Pose
Estimation, ECCV 2018, Sec. 2.4). Instances left without an estimate are
scored as missing (p = 0).

Nothing is dropped silently: estimates of objects that are not targets of
their image, of images absent from the targets, duplicates and extras are
all counted in ``MatchCounts``.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["Assignment", "MatchCounts", "match_estimates"]


@dataclass(frozen=True)
class Assignment:
    """One ground-truth instance of a target and the estimate it received.

    Attributes
    ----------
    target : the dataset's Target (scene_id, im_id, obj_id, inst_count, task, setting)
    slot : int, 0 ... inst_count - 1
    gt_index : int or None, index in the image's ground-truth list (None when the image lacks it)
    gt : the GtInstance or None
    estimate : the matched Estimate or None (missing)
    error : float, the matching error (NaN when missing)
    """

    target: object
    slot: int
    gt_index: int | None
    gt: object
    estimate: object
    error: float = float("nan")


@dataclass
class MatchCounts:
    """What happened to every estimate of one results file."""

    # one counter per fate of an estimate: fields, alike in shape to other dataclasses, no logic
    estimates: int = 0
    matched: int = 0
    duplicates: int = 0
    extras: int = 0
    other_objects: int = 0
    absent_images: int = 0
    missing: int = 0
    gt_missing: int = 0
    examples: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    def note(self, kind, text, limit=5):
        self.examples.setdefault(kind, [])
        if len(self.examples[kind]) < limit:
            self.examples[kind].append(text)


def _same(a, b, atol=1e-9):
    return a.score == b.score and np.allclose(a.T_sensor_model, b.T_sensor_model, atol=atol, rtol=0)


def match_estimates(targets, estimates, gt_of, error):
    """Match estimates to ground-truth instances (BOP's greedy matching).

    Parameters
    ----------
    targets : list of Target
    estimates : list of Estimate (any order)
    gt_of : callable (scene_id, im_id) -> list of GtInstance (``obj_id``, ``T_sensor_model``)
    error : callable (T_est (4, 4), T_gt (4, 4), obj_id) -> float, lower is better

    Returns
    -------
    assignments : list of Assignment, ``inst_count`` per target, in target order
    counts : MatchCounts
    """
    counts = MatchCounts(estimates=len(estimates))
    target_keys = {(t.scene_id, t.im_id, t.obj_id) for t in targets}
    target_images = {(t.scene_id, t.im_id) for t in targets}
    by_key = defaultdict(list)
    for est in estimates:
        key = (est.scene_id, est.im_id, est.obj_id)
        if key in target_keys:
            by_key[key].append(est)
        elif key[:2] in target_images:
            counts.other_objects += 1
            counts.note("other_objects", f"row {est.row}: object {est.obj_id} is not a target of "
                                         f"scene {est.scene_id} image {est.im_id}")
        else:
            counts.absent_images += 1
            counts.note("absent_images", f"row {est.row}: scene {est.scene_id} image {est.im_id} "
                                         "is not among the targets")
    assignments = []
    gt_cache = {}
    for target in targets:
        key = (target.scene_id, target.im_id, target.obj_id)
        ests = sorted(by_key.pop(key, []), key=lambda e: -e.score)  # stable: file order breaks ties
        unique = []
        for est in ests:
            if any(_same(est, u) for u in unique):
                counts.duplicates += 1
                counts.note("duplicates", f"row {est.row}: repeats an earlier estimate")
            else:
                unique.append(est)
        n = max(int(target.inst_count), 0)
        if len(unique) > n:
            counts.extras += len(unique) - n
            counts.note("extras", f"scene {target.scene_id} image {target.im_id} object {target.obj_id}: "
                                  f"{len(unique)} estimates for {n} instance(s)")
        kept = unique[:n]
        if key[:2] not in gt_cache:
            gt_cache[key[:2]] = list(gt_of(target.scene_id, target.im_id))
        instances = [(i, g) for i, g in enumerate(gt_cache[key[:2]]) if int(g.obj_id) == target.obj_id]
        free = dict(instances)
        slots = []
        for est in kept:
            if not free:
                break
            errs = {i: float(error(est.T_sensor_model, g.T_sensor_model, target.obj_id)) for i, g in free.items()}
            best = min(errs, key=lambda i: (not np.isfinite(errs[i]), errs[i], i))
            slots.append((best, free.pop(best), est, errs[best]))
            counts.matched += 1
        if len(kept) > len(slots):
            counts.extras += len(kept) - len(slots)
        for i, g in list(free.items())[: max(n - len(slots), 0)]:
            slots.append((i, g, None, float("nan")))
            counts.missing += 1
        short = n - len(slots)
        if short > 0:
            counts.gt_missing += short
            counts.note("gt_missing", f"scene {target.scene_id} image {target.im_id} object {target.obj_id}: "
                                      f"{n} instance(s) targeted, {len(instances)} in the ground truth")
            slots.extend((None, None, None, float("nan")) for _ in range(short))
        for slot, (i, g, est, err) in enumerate(slots):
            assignments.append(Assignment(target, slot, i, g, est, err))
    return assignments, counts
