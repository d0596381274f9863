"""The paper's Table 2 beside ours: its six methods as it ran them, as taskpose improves them.

The paper (Hietanen et al., Sec. 5, Table 2) scores six estimators on SHOT
features (RANSAC, NNSR, HG, ST, GC, SI) with no verification and no
refinement. taskpose runs each of them two ways:

- ``<name>-paper`` (e.g. ``hg-paper``): as the paper ran it, the method as its
  source describes it (``verify=False``, no ``--refine``);
- ``<name>``: as taskpose improves it (its shared hypothesis verification, and
  whatever refinement the run asks for).

:func:`comparison_rows` lays the published row, the paper-faithful run and the
improved run side by side, per task and method, in Table 2's seven columns;
:func:`ranking_agreement` compares the order of the six by average p with the
published order (Spearman's ρ per task, and the pairs in the other order).
"""
from __future__ import annotations

import json
import math
from importlib import resources

__all__ = ["PAPER_METHODS", "PAPER_SUFFIX", "COLUMNS", "paper_variant", "paper_table2", "comparison_rows",
           "ranking_agreement"]

#: taskpose's name of each of the paper's six methods -> the paper's (Table 2)
PAPER_METHODS = {"ransac": "RANSAC", "nnsr": "NNSR", "hg": "HG", "st": "ST", "gc": "GC", "si": "SI"}
#: a method name with this suffix is the method as the paper ran it
PAPER_SUFFIX = "-paper"
#: Table 2's columns: average p per setting and over all, share p >= 0.9, average ADC (m), best-25 % ADC (m)
COLUMNS = ("single", "multi", "occ", "all", "share_p90", "avg_adc", "best25_adc")


def paper_variant(name: str):
    """``(estimator name, parameters, refinement)`` of a paper-faithful method name such as
    ``"hg-paper"``: the estimator without its verification and without refinement; None for any
    other name (``"hg-paper"`` of a method that is not one of the paper's six is an error)."""
    if not name.endswith(PAPER_SUFFIX):
        return None
    base = name[: -len(PAPER_SUFFIX)]
    if base not in PAPER_METHODS:
        raise ValueError(f"{name!r}: only the paper's six methods ({', '.join(PAPER_METHODS)}) have a "
                         f"'{PAPER_SUFFIX}' variant")
    return base, {"verify": False}, None


def paper_table2() -> dict:
    """The published Table 2 (``taskpose/data/paper_tables.json``): task -> paper method -> the
    seven values of :data:`COLUMNS` (share as a fraction, ADC in m)."""
    text = (resources.files("taskpose") / "data" / "paper_tables.json").read_text(encoding="utf-8")
    table = json.loads(text)["paper_results_table2"]
    return {task: rows for task, rows in table.items() if task.startswith("task")}


def _value(x) -> float:
    return math.nan if x is None else float(x)  # summaries write NaN as null


def _ours(aggregates) -> dict:
    """(method, task) -> the seven values of :data:`COLUMNS` from the evaluation's aggregates."""
    by = {}
    for a in aggregates:
        by.setdefault((a["method"], a["task"]), {})[a["setting"]] = a
    out = {}
    for key, settings in by.items():
        every = settings.get("all", {})
        out[key] = [settings.get(s, {}).get("avg_p", math.nan) for s in ("single", "multi", "occ", "all")] + [
            every.get("share_p90", math.nan), every.get("avg_adc", math.nan), every.get("best25_adc", math.nan)]
    return out


def comparison_rows(aggregates, paper=None) -> list[dict]:
    """Per task and paper method present in ``aggregates``, up to three rows: ``published``
    (Table 2), ``as the paper ran it`` (``<name>-paper``) and ``improved`` (``<name>``).

    Returns
    -------
    list of dict with ``task``, ``method`` (the paper's name), ``run`` (one of the three), ``name``
    (the results' method name, or "Table 2"), ``values`` (the seven of :data:`COLUMNS`, NaN where absent)
    """
    paper = paper_table2() if paper is None else paper
    ours = _ours(aggregates)
    tasks = sorted({t for _, t in ours})
    rows = []
    for task in tasks:
        for name, label in PAPER_METHODS.items():
            runs = [(r, n) for r, n in (("as the paper ran it", name + PAPER_SUFFIX), ("improved", name))
                    if (n, task) in ours]
            if not runs:
                continue
            published = paper.get(task, {}).get(label)
            if published is not None:
                rows.append({"task": task, "method": label, "run": "published", "name": "Table 2",
                             "values": [_value(v) for v in published]})
            for run, n in runs:
                rows.append({"task": task, "method": label, "run": run, "name": n,
                             "values": [_value(v) for v in ours[(n, task)]]})
    return rows


def _spearman(a, b) -> float:
    """Spearman's ρ (ties take average ranks); NaN when either side is constant."""
    if len(set(a)) < 2 or len(set(b)) < 2:
        return math.nan
    from scipy import stats

    return float(stats.spearmanr(a, b).statistic)


def ranking_agreement(aggregates, run: str = "as the paper ran it", paper=None) -> list[dict]:
    """Per task: the paper's six ordered by average p over all instances, ours (``run``: ``"as the
    paper ran it"`` or ``"improved"``) against Table 2's.

    Only methods present on both sides count (at least two). Returns a list of dict with ``task``,
    ``run``, ``methods`` (paper names), ``ours`` and ``paper`` (avg p), ``by_ours`` and ``by_paper``
    (the names in decreasing avg p), ``spearman_rho`` (ties take average ranks; NaN if either side is
    constant) and ``inversions``: the pairs (a, b) the paper puts a above b and we put b above a,
    ties on either side not counted.
    """
    rows = [r for r in comparison_rows(aggregates, paper) if r["run"] in (run, "published")]
    out = []
    for task in sorted({r["task"] for r in rows}):
        ours = {r["method"]: r["values"][3] for r in rows if r["task"] == task and r["run"] == run}
        pub = {r["method"]: r["values"][3] for r in rows if r["task"] == task and r["run"] == "published"}
        methods = [m for m in PAPER_METHODS.values() if m in ours and m in pub and not math.isnan(ours[m])]
        if len(methods) < 2:
            continue
        a, b = [ours[m] for m in methods], [pub[m] for m in methods]
        inversions = [(x, y) for i, x in enumerate(methods) for y in methods[i + 1:]
                      if (pub[x] - pub[y]) * (ours[x] - ours[y]) < 0]
        inversions = [(x, y) if pub[x] > pub[y] else (y, x) for x, y in inversions]
        out.append({"task": task, "run": run, "methods": methods, "ours": a, "paper": b,
                    "by_ours": sorted(methods, key=lambda m: -ours[m]),
                    "by_paper": sorted(methods, key=lambda m: -pub[m]),
                    "spearman_rho": _spearman(a, b), "inversions": inversions})
    return out
