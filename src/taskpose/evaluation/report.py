"""One self-contained HTML page from an evaluation folder (``evaluate``'s output).

The page opens with the answer: per task, the methods ranked by average p
beside what the robot achieved executing their estimates (``taskpose
execute``; "not executed" without it), and how far each task model is
validated. Then the paper's table, the aggregates with their 95% intervals,
every figure (PNG, base64-embedded), the dataset and task facts, what was
wrong in each results file, and the versions and parameters used. It loads
nothing from elsewhere and runs no script. Every string that comes from an
input (method names, file names, task names, messages) is HTML-escaped.
"""
from __future__ import annotations

import base64
import json
import math
from html import escape
from pathlib import Path

from ..files import atomic_write
from . import tables
from .outputs import read_defects, read_summary

__all__ = ["render_report", "write_report"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1200px;
color:#222;padding:0 1em}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:1.8em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:0.6em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}th{background:#f2f2f2}
td.l,th.l{text-align:left}figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:0.9em;color:#555}code{font-size:0.9em}.warn{color:#a40}
tr.pub td{background:#f7f7f7;color:#555}
"""

CAPTIONS = {
    "adc_vs_gp": "ADC pose error (green) and success probability (red) of all test images, sorted by ADC, "
                 "one panel per method (paper Fig. adc_vs_gp).",
    "controlled_adc_vs_gp": "ADC and success probability under a controlled displacement along each axis of "
                            "the grasp frame, from the task model and the part model (Fig. controlled_adc_vs_gp).",
    "succ_adc_xyplot": "Success probability against ADC, per task: ADC does not rank poses by success "
                       "(Fig. succ_adc_xyplot).",
    "model_slices": "The task model along each axis through the canonical grasp, with the measured success "
                    "rate of a controlled experiment when one was given (Fig. 1).",
    "calibration": "Reliability diagram: in each tenth of p, the mean success rate the robot achieved "
                   "executing those estimates against their mean p (numbers: estimates per bin); a task model "
                   "that predicts the robot puts the points on the diagonal.",
    "offaxis": "Reliability diagram of the scoring model on held-out off-axis points (taskpose validate): per "
               "tenth of p, the points' mean measured success rate against their mean p (numbers: points per bin; "
               "hollow: fewer than 20, not judged; grey: the goal, within 0.05 of the diagonal).",
    "truth_vs_p": "Per task, each method's average p against its executed success rate, with both 95% "
                  "bootstrap intervals; grey: within 0.05 of the diagonal (the goal).",
}
#: Figures shown in the executed-truth section, not among the others.
_TRUTH_FIGURES = ("calibration", "truth_vs_p")
#: The columns held against the executed rate, as the page names them.
_CORRELATED_LABELS = {"p": "p", "adc_m": "ADC", "adi_m": "ADI", "re_deg": "re", "te_m": "te", "mssd_m": "MSSD",
                      "mspd_px": "MSPD"}
_NOT_EXECUTED = "not executed: run <code>taskpose execute</code>"


def _fmt(x, digits=3):
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    if isinstance(x, (list, tuple)):
        return ", ".join(_fmt(v, digits) for v in x)
    return escape(str(x))


def _kv_table(d):
    rows = "".join(f"<tr><th class='l'>{escape(str(k))}</th><td class='l'>{_fmt(v)}</td></tr>" for k, v in d.items())
    return f"<table>{rows}</table>"


def _paper_table(doc):
    aggs = doc.get("aggregates", [])
    if not aggs:
        return "<p class='warn'>No aggregates: nothing was scored.</p>"
    task_f = doc.get("tasks", {})
    task_names, methods, cells = tables.table_cells(aggs)
    html = []
    for t in task_names:
        f = task_f.get(t, {})
        html.append(f"<h3>{escape(t)}: {escape(str(f.get('part', '')))} "
                    f"({escape(str(f.get('gripper', '')))})</h3>")
        head = "".join(f"<th>{c}</th>" for c in ("single", "multi", "occ", "all", "all", "all", "best-25%"))
        html.append("<table class='paper'><tr><th class='l' rowspan='2'>Method</th>"
                    "<th colspan='4'>Average success probability</th><th>%{p&ge;0.9}</th>"
                    "<th colspan='2'>ADC (m)</th></tr>"
                    f"<tr>{head}</tr>")
        for m in methods:
            html.append(f"<tr><td class='l'>{escape(m)}</td>"
                        + "".join(f"<td>{escape(c)}</td>" for c in cells[(m, t)]) + "</tr>")
        html.append("</table>")
    return "\n".join(html)


def _paper_comparison(doc) -> str:
    """Table 2 beside the paper: for each of the paper's six methods present, the published row,
    the method as the paper ran it (``<name>-paper``) and as taskpose improves it; then the order of
    the six by avg p against the paper's, per task."""
    from .paper_table import ranking_agreement, comparison_rows

    aggs = doc.get("aggregates", [])
    rows = comparison_rows(aggs)
    if not any(r["run"] != "published" for r in rows):
        return ("<p>None of the paper's six methods (ransac, nnsr, hg, st, gc, si) was scored; "
                "<code>--methods paper</code> runs all six as the paper ran them and as improved.</p>")

    def cell(k, v):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return "–"
        if k < 4:
            return f"{v:.2f}"
        if k == 4:
            return f"{100 * v:.0f}%"
        return tables.format_adc(v, scientific=k == 6)

    html = ["<p>Published: the paper's Table 2, on the authors' real parts, scenes and robot. "
            "As the paper ran it: the method as its source describes it (no verification, no refinement; "
            "<code>NAME-paper</code>). Improved: with taskpose's hypothesis verification (and the run's "
            "refinement). Ours are scored with the task model named above, on this dataset.</p>",
            "<table class='paper'><tr><th class='l'>task</th><th class='l'>method</th><th class='l'>run</th>"
            "<th>single</th><th>multi</th><th>occ</th><th>all</th><th>%{p&ge;0.9}</th><th>avg ADC (m)</th>"
            "<th>best-25% ADC (m)</th></tr>"]
    for r in rows:
        cls = " class='pub'" if r["run"] == "published" else ""
        html.append(f"<tr{cls}><td class='l'>{escape(r['task'])}</td><td class='l'>{escape(r['method'])}</td>"
                    f"<td class='l'>{escape(r['run'])}</td>"
                    + "".join(f"<td>{escape(cell(k, v))}</td>" for k, v in enumerate(r["values"])) + "</tr>")
    html.append("</table>")
    lines = []
    for run in ("as the paper ran it", "improved"):
        for a in ranking_agreement(aggs, run):
            rho = a["spearman_rho"]
            inv = ", ".join(f"{x} above {y} in the paper" for x, y in a["inversions"]) or "none"
            lines.append(f"<li>{escape(a['task'])}, {escape(run)}: ours "
                         f"{escape(' > '.join(a['by_ours']))}; the paper's {escape(' > '.join(a['by_paper']))}; "
                         f"Spearman ρ {'–' if math.isnan(rho) else f'{rho:.2f}'} over {len(a['methods'])} "
                         f"methods; pairs in the other order: {escape(inv)}</li>")
    if lines:
        html.append("<p>The six ordered by avg p over all instances, against Table 2:</p><ul>"
                    + "".join(lines) + "</ul>")
    return "\n".join(html)


def _ci(a, key, digits=3):
    v, lo, hi = a.get(key), a.get(key + "_lo"), a.get(key + "_hi")
    if v is None:
        return "–"
    if lo is None or hi is None:
        return _fmt(v, digits)
    return f"{_fmt(v, digits)} [{_fmt(lo, digits)}, {_fmt(hi, digits)}]"


def _aggregate_table(doc):
    aggs = doc.get("aggregates", [])
    head = ("method", "task", "setting", "n", "missing", "avg p [95% CI]", "share p≥0.9 [95% CI]",
            "avg ADC m [95% CI]", "best-25% ADC m [95% CI]", "Spearman ρ(ADC, p)")
    out = ["<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr>"]
    for a in aggs:
        cells = [escape(str(a.get("method"))), escape(str(a.get("task"))), escape(str(a.get("setting"))),
                 _fmt(a.get("n")), _fmt(a.get("n_missing")), _ci(a, "avg_p"), _ci(a, "share_p90"),
                 _ci(a, "avg_adc"), _ci(a, "best25_adc"), _fmt(a.get("spearman_rho"))]
        out.append("<tr>" + "".join(f"<td class='l'>{c}</td>" if i < 3 else f"<td>{c}</td>"
                                    for i, c in enumerate(cells)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _results_table(doc, defects):
    files = doc.get("results", [])
    kinds = sorted({k for f in files for k in f.get("defects", {})})
    match_keys = ("matched", "missing", "duplicates", "extras", "other_objects", "absent_images", "gt_missing")
    head = (["method", "file", "estimates read", "estimator failures", "mean time (s)", "rows rejected"]
            + [f"rejected: {k}" for k in kinds] + list(match_keys))
    out = ["<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr>"]
    for f in files:
        cells = [escape(str(f.get("method"))), escape(str(f.get("name"))), _fmt(f.get("estimates_read")),
                 _fmt(f.get("estimator_failures", {}).get("n")), _fmt(f.get("mean_time_s")),
                 _fmt(f.get("rows_rejected"))] + [_fmt(f.get("defects", {}).get(k, 0)) for k in kinds] + \
                [_fmt(f.get("matching", {}).get(k, 0)) for k in match_keys]
        out.append("<tr>" + "".join(f"<td class='l'>{c}</td>" if i < 2 else f"<td>{c}</td>"
                                    for i, c in enumerate(cells)) + "</tr>")
    out.append("</table>")
    for f in files:
        examples = f.get("matching", {}).get("examples", {})
        if examples:
            out.append(f"<p>Estimates of {escape(str(f.get('method')))} not scored, examples:</p><ul>"
                       + "".join(f"<li>{escape(str(kind))}: {escape(str(text))}</li>"
                                 for kind, texts in examples.items() for text in texts) + "</ul>")
        reasons = f.get("estimator_failures", {}).get("reasons", {})
        if reasons:
            out.append(f"<p>Estimator failures of {escape(str(f.get('method')))} (most common reasons):</p><ul>"
                       + "".join(f"<li>{escape(str(r))}: {_fmt(n)}</li>" for r, n in reasons.items()) + "</ul>")
    if defects:
        out.append(f"<p>First {min(len(defects), 50)} of {len(defects)} rejected rows:</p><table>"
                   "<tr><th class='l'>method</th><th class='l'>file</th><th>row</th><th class='l'>kind</th>"
                   "<th class='l'>reason</th></tr>")
        for d in defects[:50]:
            out.append(f"<tr><td class='l'>{escape(d['method'])}</td><td class='l'>{escape(d['file'])}</td>"
                       f"<td>{escape(d['row'])}</td><td class='l'>{escape(d['kind'])}</td>"
                       f"<td class='l'>{escape(d['message'])}</td></tr>")
        out.append("</table>")
    return "\n".join(out)


def _controlled_table(doc):
    """Each task model against its controlled experiments: the validation of paper Fig. 1."""
    from ..stats import GOAL_INSIDE, GOAL_MAE

    ctl = doc.get("controlled") or {}
    if not ctl:
        return ("<p>No controlled experiments were given or found (a dataset's "
                "<code>tasks/&lt;task&gt;_validation.csv</code>, written by <code>taskpose validate</code>).</p>")
    axes = ("tx", "ty", "tz", "rx", "ry", "rz")
    head = (["task", "file", "trials per point"] + [f"{a} MAE" for a in axes]
            + ["max MAE", "p inside 95% CI", "goal met"])
    out = [f"<p>The measured success rate at grid points along each axis (other axes at 0) beside the task "
           f"model's p there. Goal of a validated model: mean |p − rate| &le; {GOAL_MAE:g} on every axis and p "
           f"inside the rate's 95% Clopper-Pearson interval at {GOAL_INSIDE:.0%} of the points or more. The "
           f"figures <code>model_slices_*</code> draw both.</p>",
           "<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr>"]
    for task, a in sorted(ctl.items()):
        ax = a.get("axes", {})
        trials = sorted({v.get("trials") for v in ax.values()})
        inside = (a.get("all") or {}).get("inside_share")
        goal = a.get("goal_met")
        cells = ([escape(str(task)), escape(str(a.get("file"))), _fmt(trials[0] if len(trials) == 1 else trials)]
                 + [f"{ax[k]['mae']:.2f}" if k in ax else "–" for k in axes]
                 + [f"{a['max_mae']:.2f}" if a.get("max_mae") is not None else "–",
                    "–" if inside is None else f"{inside:.0%}",
                    "–" if goal is None else ("yes" if goal else "<span class='warn'>no</span>")])
        out.append("<tr>" + "".join(f"<td class='l'>{c}</td>" if i < 2 else f"<td>{c}</td>"
                                    for i, c in enumerate(cells)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _offaxis_table(doc):
    """Each task's scoring model against held-out off-axis points (issue 17, measure 2)."""
    from ..stats import BIN_MIN_POINTS, GOAL_BIN_GAP

    off = doc.get("offaxis") or {}
    if not off:
        return ("<p>No held-out off-axis points were given or found (a dataset's "
                "<code>tasks/&lt;task&gt;_offaxis.csv</code>, written by <code>taskpose validate</code>).</p>")
    head = ("task", "file", "points", "attempts", "success rate", "mean |p − rate|", "… if p were the truth",
            "Brier", "constant-rate Brier",
            "skill", "paper's model: Brier", f"largest bin gap (bins ≥ {BIN_MIN_POINTS})",
            f"bins within {GOAL_BIN_GAP:g}")
    out = [f"<p>Displacements drawn where estimates land (the centred design, on a seed stream of its own, and "
           f"the executed estimates when given), each run in the task's cell; p of the model that scored the "
           f"tables. Brier: mean (p − y)² over every attempt, against predicting the pooled success rate "
           f"everywhere. A rate of a few trials scatters around the true p, so even a perfect model's mean "
           f"|p − rate| is not 0: the column beside it is what a model whose p were the truth would expect. "
           f"Goal: |mean p − mean rate| &le; {GOAL_BIN_GAP:g} in every tenth of p holding at least "
           f"{BIN_MIN_POINTS} points, and a Brier score below the paper's model's. The figures "
           f"<code>offaxis_*</code> draw the reliability diagram.</p>",
           "<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr>"]
    for task, m in sorted(off.items()):
        paper = m.get("paper") or {}
        goal = (m.get("goal") or {}).get("met")
        if m.get("scored_by_paper"):
            versus = "(it scored)"
        elif paper.get("brier") is None:
            versus = "–"
        else:  # the goal: below the paper's
            versus = _fmt(paper["brier"], 4)
            if m.get("brier") is not None and not m["brier"] < paper["brier"]:
                versus = f"<span class='warn'>{versus}</span>"
        cells = [escape(str(task)), escape(str(m.get("file"))), _fmt(m.get("points")), _fmt(m.get("attempts")),
                 _fmt(m.get("rate")), _fmt(m.get("mean_abs_error")), _fmt(m.get("mean_abs_error_if_true")),
                 _fmt(m.get("brier"), 4),
                 _fmt(m.get("brier_baseline"), 4), _fmt(m.get("brier_skill")),
                 versus,
                 _fmt(m.get("max_bin_gap")),
                 "–" if goal is None else ("yes" if goal else "<span class='warn'>no</span>")]
        out.append("<tr>" + "".join(f"<td class='l'>{c}</td>" if i < 2 else f"<td>{c}</td>"
                                    for i, c in enumerate(cells)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _figures(folder, doc, include=None, exclude=()):
    """The PNG figures of ``doc``, embedded; only stems starting with one of ``include`` (default all)."""
    out, missing = [], []
    for rel in doc.get("figures", []):
        stem = Path(rel).stem
        if not str(rel).endswith(".png") or stem.startswith(tuple(exclude)):
            continue
        if include is not None and not stem.startswith(tuple(include)):
            continue
        path = (folder / rel).resolve()
        if not path.is_relative_to(folder.resolve()) or not path.is_file():  # only figures of this folder
            missing.append(rel)
            continue
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        key = next((k for k in CAPTIONS if stem.startswith(k)), None)
        caption = escape(stem) + (": " + escape(CAPTIONS[key]) if key else "")
        out.append(f"<figure><img alt='{escape(stem, quote=True)}' src='data:image/png;base64,{data}'>"
                   f"<figcaption>{caption}</figcaption></figure>")
    if missing:
        out.append("<p class='warn'>Figures listed but not found: " + escape(", ".join(map(str, missing))) + "</p>")
    return "\n".join(out) or "<p>No figures.</p>"


def _scored_with(doc) -> str:
    """Which task model scored the tables, per task: the sentence shown beside each table."""
    from ..success.task_models import describe_estimator

    used = doc.get("scored_with")
    if used is None:
        return ("<p class='scored-with'>Scored with: not recorded (an evaluation written before the choice of "
                "task model existed: the dataset's only model, the paper's).</p>")
    choice = (doc.get("parameters") or {}).get("task_model", "default")
    if not used:
        return (f"<p class='scored-with'>Scored with: no task model (<code>--task-model {escape(str(choice))}"
                "</code>).</p>")
    parts = []
    for task, u in sorted(used.items()):
        file = f" (<code>{escape(str(u['file']))}</code>)" if u.get("file") else ""
        parts.append(f"{escape(str(task))}: {escape(describe_estimator(u.get('estimator')))}{file}")
    return (f"<p class='scored-with'>Scored with the <b>{escape(str(choice))}</b> task models "
            f"(<code>--task-model {escape(str(choice))}</code>): " + "; ".join(parts) + ".</p>")


def _validation_line(task, ctl) -> str:
    """How far a task model is validated by its controlled experiment (paper Fig. 1), in one sentence."""
    if not ctl or ctl.get("max_mae") is None:
        return f"The {escape(task)} model: no controlled experiment."
    inside = (ctl.get("all") or {}).get("inside_share")
    goal = ctl.get("goal_met")
    verdict = ("" if goal is None else "; validation goal met" if goal
               else "; <span class='warn'>validation goal not met</span>")
    return (f"The {escape(task)} model against its controlled experiment ({escape(str(ctl.get('file')))}): largest "
            f"per-axis mean |p − rate| {ctl['max_mae']:.2f}"
            + ("" if inside is None else f", p inside the rate's 95% interval at {inside:.0%} of the points")
            + verdict + ".")


def _offaxis_line(task, m) -> str:
    """The scoring model on the task's held-out off-axis points, in one sentence ("" without them)."""
    if not m or m.get("brier") is None:
        return ""
    gap = m.get("max_bin_gap")
    paper = (m.get("paper") or {}).get("brier")
    return (f"<br>On {_fmt(m.get('points'))} held-out off-axis points ({escape(str(m.get('file')))}): "
            f"mean |p − rate| {m['mean_abs_error']:.2f}, Brier {m['brier']:.4f}"
            + ("" if paper is None else f" (the paper's model {paper:.4f})")
            + f" against {m['brier_baseline']:.4f} for a constant rate"
            + ("" if gap is None else f", largest gap in a bin of p {gap:.2f}") + ".")


def _ranking_line(rank) -> str:
    """Whether ranking by avg p ranks the methods as the robot does."""
    if rank is None:
        return f"Ranking against the robot: {_NOT_EXECUTED}."
    if rank.get("n_methods", 0) < 2:
        return "Ranking against the robot: fewer than two methods were executed."
    rho = rank.get("spearman_rho")
    rho_text = "" if rho is None else f" (Spearman ρ {rho:.2f} over {rank['n_methods']} methods)"
    if rank.get("equal"):
        return f"Ranking by avg p is the robot's ranking{rho_text}."
    if "discordant" in rank and not rank["discordant"]:
        return f"Ranking by avg p is the robot's ranking up to ties (methods equal on one side only){rho_text}."
    pairs = rank.get("discordant") or []
    separated = rank.get("discordant_separated") or []
    inverted = (f"; {len(pairs)} pair{'s' if len(pairs) != 1 else ''} in the other order ("
                + escape(", ".join(f"{a}/{b}" for a, b in pairs[:6])) + ("…" if len(pairs) > 6 else "")
                + f"), {len(separated)} of them with separated executed-rate intervals") if pairs else ""
    return ("<span class='warn'>Ranking by avg p is not the robot's</span>: by p "
            + escape(" > ".join(map(str, rank.get("by_p", [])))) + "; by executed rate "
            + escape(" > ".join(map(str, rank.get("by_rate", [])))) + rho_text + inverted + ".")


def _goal_cell(a) -> str:
    goal = a.get("goal_met")
    if goal is None:
        return "–"
    return "yes" if goal else "<span class='warn'>no</span>"


def _answer(doc) -> str:
    """The opening section: per task, methods ranked by avg p beside the executed rate."""
    from .truth import GOAL_GAP, GOAL_MIN_INSIDE

    truth = doc.get("truth") or {}
    executed = bool(truth)
    aggs = [a for a in (truth.get("aggregates") if executed else doc.get("aggregates")) or []
            if a.get("setting") == "all"]
    if not aggs:
        return "<p class='warn'>No aggregates: nothing was scored.</p>"
    ranking = {r.get("task"): r for r in truth.get("ranking", [])}
    ctl = doc.get("controlled") or {}
    task_f = doc.get("tasks", {})
    trials = (truth.get("parameters") or {}).get("trials")
    html = ["<p>Per task, the methods ranked by average success probability p over all test instances "
            "(a missing estimate counts 0), beside the rate at which the robot's task succeeded when it executed "
            "each estimate's θ̂ in the task's cell"
            + (f" ({escape(str(trials))} attempts per estimate; estimates beyond the sampling limits that were "
               "not executed, and missing ones, count as failures)"
               if executed else "")
            + ". gap = |avg p − executed rate|; per-row MAE = mean |p − rate| over the executed estimates; "
              f"goal: gap &le; {GOAL_GAP:g} where at least {GOAL_MIN_INSIDE} estimates lie inside the limits "
              "(–: fewer). Intervals: 95% bootstrap.</p>"]
    for task in sorted({str(a.get("task")) for a in aggs}):
        mine = sorted((a for a in aggs if str(a.get("task")) == task),
                      key=lambda a: -(a.get("avg_p") if a.get("avg_p") is not None else -1.0))
        f = task_f.get(task, {})
        html.append(f"<h3>{escape(task)}: {escape(str(f.get('part', '')))} ({escape(str(f.get('gripper', '')))})"
                    "</h3>")
        html.append("<table class='answer'><tr><th>#</th><th class='l'>method</th><th>n</th>"
                    "<th>avg p [95% CI]</th><th>executed rate [95% CI]</th><th>gap</th><th>per-row MAE</th>"
                    "<th>goal</th></tr>")
        for i, a in enumerate(mine, 1):
            cells = (f"<td>{_ci(a, 'executed_rate')}</td><td>{_fmt(a.get('abs_gap'), 2)}</td>"
                     f"<td>{_fmt(a.get('mae_rows'), 2)}</td><td>{_goal_cell(a)}</td>" if executed
                     else f"<td class='l' colspan='4'>{_NOT_EXECUTED}</td>")
            html.append(f"<tr><td>{i}</td><td class='l'>{escape(str(a.get('method')))}</td><td>{_fmt(a.get('n'))}</td>"
                        f"<td>{_ci(a, 'avg_p')}</td>{cells}</tr>")
        html.append("</table>")
        offaxis = _offaxis_line(task, (doc.get("offaxis") or {}).get(task))
        html.append(f"<p>{_validation_line(task, ctl.get(task))}{offaxis}<br>"
                    f"{_ranking_line(ranking.get(task) if executed else None)}</p>")
    return "\n".join(html)


def _truth_details(folder, doc) -> str:
    """The later executed-truth section: its files, the correlations, the outside-limits check, figures."""
    truth = doc.get("truth")
    if not truth:
        return ""
    params = truth.get("parameters") or {}
    files = ", ".join(escape(str(f.get("name"))) for f in truth.get("files", []))
    given = ", ".join(f"{escape(str(k))} {_fmt(v)}" for k, v in params.items())
    out = ["<h2>Executed truth: what ranks estimates as the robot does</h2>",
           f"<p>Executed files: {files or '–'}; {given}.</p>",
           "<p>Spearman's ρ of the executed success rate against p and against each pose error, over every "
           "executed estimate of all methods (n pairs). A useful indicator has ρ &gt; 0 for p and ρ &lt; 0 for "
           "the errors; a sign against that is marked.</p>"]
    corr = truth.get("correlations", [])
    cols = [c for c in _CORRELATED_LABELS if any(r.get("against") == c for r in corr)]
    out.append("<table><tr><th class='l'>task</th><th>n</th>"
               + "".join(f"<th>ρ(rate, {escape(_CORRELATED_LABELS[c])})</th>" for c in cols) + "</tr>")
    for task in sorted({str(r.get("task")) for r in corr}):
        mine = {r.get("against"): r for r in corr if str(r.get("task")) == task}
        n = max((r.get("n") or 0 for r in mine.values()), default=0)
        cells = []
        for c in cols:
            r = mine.get(c) or {}
            rho, sign = r.get("rho"), r.get("expected_sign", 1)
            text = "–" if rho is None else f"{rho:.2f}"
            cells.append(f"<td class='warn'>{text}</td>" if rho is not None and rho * sign < 0 else f"<td>{text}</td>")
        out.append(f"<tr><td class='l'>{escape(task)}</td><td>{_fmt(n)}</td>{''.join(cells)}</tr>")
    out.append("</table>")
    out.append("<p>The paper: beyond the sampling limits the task always fails. Estimates outside the limits that "
               "were executed all the same, and their successes:</p>")
    head = ("method", "task", "n", "inside", "executed", "assumed", "missing", "outside executed",
            "outside successes", "per-row MAE inside")
    out.append("<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr>")
    for a in (a for a in truth.get("aggregates", []) if a.get("setting") == "all"):
        cells = [escape(str(a.get("method"))), escape(str(a.get("task")))] + [
            _fmt(a.get(k)) for k in ("n", "n_inside", "n_executed", "n_assumed", "n_missing", "n_outside_executed",
                                     "outside_successes")] + [_fmt(a.get("mae_rows_inside"), 2)]
        out.append("<tr>" + "".join(f"<td class='l'>{c}</td>" if i < 2 else f"<td>{c}</td>"
                                    for i, c in enumerate(cells)) + "</tr>")
    out.append("</table>")
    out.append(_figures(folder, doc, include=_TRUTH_FIGURES))
    return "\n".join(out)


def render_report(folder, title=None) -> str:
    """The HTML page (a string) for an evaluation folder holding ``summary.json``.

    The folder must hold the set of files one run wrote (``manifest.check``): a folder that a
    killed run left half old, half new is refused with an ``InputError``; one written before
    manifests existed is rendered with a note saying that its files were not checked.
    """
    from . import manifest

    folder = Path(folder)
    doc = read_summary(folder)
    set_notes = manifest.check(folder, doc)
    defects = read_defects(folder / "defects.csv")
    ds = doc.get("dataset", {})
    title = title or "taskpose evaluation"
    tasks_html = []
    for name, f in doc.get("tasks", {}).items():
        shown = {k: v for k, v in f.items() if k != "limits"}
        tasks_html.append(f"<h3>{escape(name)}</h3>" + _kv_table(shown))
        lim = f.get("limits")
        if lim:
            axes = ("tx (m)", "ty (m)", "tz (m)", "rx (rad)", "ry (rad)", "rz (rad)")
            tasks_html.append("<table><tr><th class='l'>sampling limits</th>" + "".join(
                f"<th>{escape(a)}</th>" for a in axes) + "</tr><tr><td class='l'>[low, high]</td>" + "".join(
                f"<td>[{_fmt(lo, 3)}, {_fmt(hi, 3)}]</td>" for lo, hi in lim) + "</tr></table>")
    per_setting = ds.get("instances_per_task_setting", [])
    setting_rows = "".join(f"<tr><td class='l'>{escape(str(r['task']))}</td><td class='l'>{escape(str(r['setting']))}"
                           f"</td><td>{_fmt(r['instances'])}</td></tr>" for r in per_setting)
    notes = set_notes + doc.get("log", []) + [f"task model {k}: {v}" for k, v in doc.get("model_errors", {}).items()]
    provisional = [name for name, f in doc.get("tasks", {}).items() if f.get("model_provisional")]
    banner = ("<p class='warn'><b>Provisional task models</b> (fitted on a synthetic success function, not on "
              "sampled task executions): " + escape(", ".join(provisional))
              + ". Their success probabilities illustrate the pipeline; they are not task results.</p>"
              ) if provisional else ""
    notes_html = ("<h2>Notes</h2><ul>" + "".join(f"<li class='warn'>{escape(str(n))}</li>" for n in notes)
                  + "</ul>") if notes else ""
    scored_with = _scored_with(doc)
    body = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>{escape(title)}</title><style>{_CSS}</style></head>
<body>
<h1>{escape(title)}</h1>
<p>Pose estimates scored by the probability that the robot's task succeeds, P(X=1 | θ̂) (Hietanen et al.,
"Object Pose Estimation in Robotics Revisited", Sec. 4), beside ADC. Created {escape(str(doc.get('created', '')))}.</p>
{banner}
<h2>What the robot achieves</h2>
{scored_with}
<div id="answer">{_answer(doc)}</div>
<h2>Table: comparison of pose estimation methods</h2>
<p>single: one object in the scene; multi: several objects (clutter); occ: several objects and occlusion;
all: every test instance. A missing or failed estimate counts as p = 0; ADC averages go over the estimated
instances.</p>
{scored_with}
<div id="paper-table">{_paper_table(doc)}</div>
<h2>The paper's Table 2 beside ours</h2>
{scored_with}
<div id="paper-comparison">{_paper_comparison(doc)}</div>
<h2>Aggregates with bootstrap 95% intervals</h2>
{scored_with}
{_aggregate_table(doc)}
<h2>Task models against controlled experiments</h2>
{scored_with}
{_controlled_table(doc)}
<h2>Task models against held-out off-axis points</h2>
{_offaxis_table(doc)}
{_truth_details(folder, doc)}
<h2>Figures</h2>
{_figures(folder, doc, exclude=_TRUTH_FIGURES if doc.get("truth") else ())}
<h2>Results files</h2>
{_results_table(doc, defects)}
<h2>Dataset</h2>
{_kv_table({k: v for k, v in ds.items() if k not in ('instances_per_task_setting', 'diameters_m')})}
<table><tr><th class='l'>task</th><th class='l'>setting</th><th>instances</th></tr>{setting_rows}</table>
<p>Model diameters (m): {escape(json.dumps(ds.get('diameters_m', {})))}</p>
<h2>Tasks</h2>
{''.join(tasks_html)}
<h2>Parameters</h2>
{_kv_table({**doc.get('parameters', {}), **{f"benchmark {k}": v for k, v in doc.get('benchmark', {}).items()}})}
<h2>Versions</h2>
{_kv_table(doc.get('versions', {}))}
{notes_html}
</body></html>
"""
    return body


def write_report(folder, out_html, title=None) -> Path:
    """Write the report of ``folder`` to ``out_html`` atomically; returns its path."""
    html = render_report(folder, title)
    out_html = Path(out_html)
    with atomic_write(out_html, encoding="utf-8") as fh:
        fh.write(html)
    return out_html
