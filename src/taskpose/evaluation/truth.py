"""The executed truth: each estimate's θ̂ run in the task's cell, held against its P(X=1 | θ̂).

``taskpose execute`` runs every targeted estimate's grasp residual θ̂ K times
in the task's simulated robot cell and writes ``executed.csv``
(format ``taskpose-executed 1``)::

    # format: taskpose-executed 1
    # dataset: ...
    # trials: 10
    # seed: 0
    # setup: mujoco
    # ...                       (unknown keys are kept and ignored)
    method,scene_id,im_id,obj_id,slot,task,setting,symmetry,tx,ty,tz,rx,ry,rz,inside,executed,trials,...
    <one row per targeted instance of every method>

``executed`` is ``yes`` (K attempts ran: ``trials`` valid ones, ``successes``,
``invalid``, ``rate`` = successes / trials and its 95 % Clopper-Pearson
interval), ``assumed`` (θ̂ outside the sampling limits and not run: the paper's
"beyond these limits the task always fails", rate 0) or ``missing`` (no
estimate: the robot cannot act, rate 0). ``read_executed`` and
``write_executed`` are the format's one reader and one writer.

The rest are pure functions over rows: ``join_truth`` attaches each score row
(``scoring.score_results``) to its executed row; ``truth_aggregates``,
``truth_correlations``, ``truth_ranking`` and ``calibration_bins`` say how
well the average p predicts what the robot achieves.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from ..errors import InputError
from ..files import atomic_write, sha256_file
from ..formats import check_format, format_header, read_header
from ..inputs import read_json
from ..tasks import AXES
from .scoring import SETTINGS, bootstrap_ci

__all__ = ["EXECUTED_FORMAT", "EXECUTED_COLUMNS", "EXECUTED_STATUSES", "GOAL_GAP", "GOAL_MIN_INSIDE",
           "CORRELATED", "read_executed", "read_executed_meta", "write_executed", "truth_key", "join_truth",
           "join_problems", "truth_aggregates", "truth_correlations", "truth_ranking", "calibration_bins",
           "calibration_by_task", "truth_goal", "check_execution_set"]

EXECUTED_FORMAT = "taskpose-executed 1"
EXECUTED_COLUMNS = ("method", "scene_id", "im_id", "obj_id", "slot", "task", "setting", "symmetry",
                    "object_symmetry", "tx", "ty", "tz", "rx", "ry", "rz", "inside", "executed", "trials", "successes", "invalid",
                    "rate", "ci_low", "ci_high")
#: What ``executed`` may say; a score row with no executed row is joined as "none".
EXECUTED_STATUSES = ("yes", "assumed", "missing")
#: The goal of an average p that predicts the robot: |avg p − executed rate| at most this ...
GOAL_GAP = 0.05
#: ... judged only where at least this many estimates lie inside the sampling limits.
GOAL_MIN_INSIDE = 20
#: Score columns held against the executed rate, with the sign a useful indicator has.
CORRELATED = {"p": 1, "adc_m": -1, "adi_m": -1, "re_deg": -1, "te_m": -1, "mssd_m": -1, "mspd_px": -1}

_INT = ("scene_id", "im_id", "obj_id", "slot", "symmetry", "object_symmetry", "inside", "trials", "successes", "invalid")
_FLOAT = ("tx", "ty", "tz", "rx", "ry", "rz", "rate", "ci_low", "ci_high")
#: Cells that may be empty: no θ̂ without an estimate, no interval or rate without a valid attempt.
_OPTIONAL = ("symmetry", "object_symmetry", "inside", "tx", "ty", "tz", "rx", "ry", "rz", "rate", "ci_low", "ci_high")
_NAN = float("nan")


# ---------------------------------------------------------------------------------------------- the file


def _cell(column, value) -> str:
    if value is None:
        return ""
    if column in _FLOAT:
        v = float(value)
        return repr(v) if math.isfinite(v) else ""  # repr: the float reads back bit for bit
    if column in _INT:
        return str(int(value))
    return str(value)


def write_executed(path, rows, meta) -> None:
    """Write ``executed.csv`` atomically (``taskpose.files.atomic_write``).

    Parameters
    ----------
    path : output file
    rows : iterable of dict with the keys ``EXECUTED_COLUMNS`` (a missing key or None, and a NaN
        float, is written as an empty cell)
    meta : dict of ``# key: value`` header lines, in order (e.g. dataset, dataset_sha256, trials,
        seed, setup, setup_version, taskpose_version); ``format`` is always written first as
        ``EXECUTED_FORMAT``

    Raises
    ------
    ValueError : a metadata key or value holding a line break, or a key holding ':'; a row that
        ``read_executed`` would refuse: ``executed`` not one of ``EXECUTED_STATUSES``, ``inside``
        not 0, 1 or None, not 0 <= successes <= trials, a ``yes`` row whose rate is not
        successes / trials (NaN or None when trials is 0: every attempt invalid), an
        ``assumed`` or ``missing`` row with trials or a rate other than 0
    """
    head = format_header({"format": EXECUTED_FORMAT,
                          **{k: v for k, v in (meta or {}).items() if str(k).strip() != "format"}})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(EXECUTED_COLUMNS)
    for i, r in enumerate(rows):
        problem = _inconsistency(r)  # refused here, not later by every reader
        if problem is not None:
            raise ValueError(f"row {i}: field '{problem[0]}': {problem[1]}")
        w.writerow([_cell(c, r.get(c)) for c in EXECUTED_COLUMNS])
    with atomic_write(path, newline="") as fh:
        fh.write(head + buf.getvalue())


EXECUTION_SUMMARY_FORMAT = "taskpose-execution"
EXECUTION_SUMMARY_VERSION = 1


def write_execution_summary(path, summary: dict) -> Path:
    """``execution.json`` (``execute``'s counts, speed and the record of its ``executed.csv``),
    atomically, with its format and version."""
    doc = {"format": EXECUTION_SUMMARY_FORMAT, "version": EXECUTION_SUMMARY_VERSION,
           **{k: v for k, v in summary.items() if k not in ("format", "version")}}
    path = Path(path)
    with atomic_write(path) as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
    return path


def read_execution_summary(path) -> dict:
    """``execution.json``, its format and version checked (a file without a version is version 1).

    Raises
    ------
    InputError : not JSON, another format, a newer version
    """
    doc = read_json(path, "execution summary")
    if not isinstance(doc, dict):
        raise InputError("not an execution summary (a JSON object)", path=path)
    fmt = doc.get("format")
    if isinstance(fmt, str) and len(fmt.split()) == 1 and "version" in doc:
        fmt = f"{fmt} {doc['version']}"
    check_format(fmt, EXECUTION_SUMMARY_FORMAT, path=path, what="an execution summary", required=True, json=True,
                 versions=(EXECUTION_SUMMARY_VERSION,))
    return doc


def check_execution_set(executed_path) -> None:
    """Refuse an ``executed.csv`` of an ``execute`` folder that is not the one its ``execution.json`` describes.

    ``execute`` writes ``executed.csv``, then ``execution.json`` with the former's SHA-256 and
    size. In a folder holding the log (``executions.csv``), an ``executed.csv`` without an
    ``execution.json``, or one whose bytes are not those recorded, was left by a run killed
    between the two writes (or edited since). A standalone ``executed.csv`` (no log beside it),
    and an ``execution.json`` written before the record existed, are not checked.

    Raises
    ------
    InputError : naming the folder, with what to do (run ``execute`` again: it resumes from its log)
    """
    path = Path(executed_path)
    folder = path.parent
    if path.name != "executed.csv" or not (folder / "executions.csv").is_file():
        return
    again = "run `taskpose execute` into this folder again (it resumes from its log and rewrites both)"
    summary = folder / "execution.json"
    if not summary.is_file():
        raise InputError(f"executed.csv has no execution.json beside it: the execute run was killed between "
                         f"the two; {again}", path=folder)
    doc = read_execution_summary(summary)
    want = doc.get("executed")
    if want is None:
        return  # written before execution.json recorded its executed.csv
    if (not isinstance(want, dict) or want.get("size") != path.stat().st_size
            or want.get("sha256") != sha256_file(path)):
        raise InputError(f"executed.csv is not the one execution.json describes (another run's, or edited); "
                         f"{again}", path=folder)


def read_executed_meta(path) -> dict:
    """The ``# key: value`` header of an ``executed.csv`` as a dict of strings (unknown keys kept)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            meta = read_header(fh)[0]
    except FileNotFoundError:
        raise InputError("executed file not found", path=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})", path=path) from None
    return meta


def _inconsistency(row):
    """(field, message) of the first rule a typed row breaks, or None: the reader's and the writer's one check."""
    if row.get("executed") not in EXECUTED_STATUSES:
        return "executed", f"expected one of {list(EXECUTED_STATUSES)}, got {row.get('executed')!r}"
    if row.get("inside") not in (None, 0, 1):
        return "inside", f"expected 0 or 1, got {row['inside']!r}"
    n, s, invalid = (int(row.get(k) or 0) for k in ("trials", "successes", "invalid"))
    rate = _NAN if row.get("rate") is None else float(row["rate"])
    if n < 0 or not 0 <= s <= n or invalid < 0:
        return "successes", (f"need 0 <= successes <= trials and invalid >= 0, got successes {s}, trials {n}, "
                             f"invalid {invalid}")
    if row["executed"] == "yes":
        # every attempt invalid (trials 0): nothing was measured, and the empty rate says so
        expected = s / n if n > 0 else _NAN
        if not (math.isnan(expected) and math.isnan(rate)) and not abs(rate - expected) <= 1e-9:
            return "rate", f"rate {rate!r} is not successes / trials = {expected!r}"
    elif n != 0 or s != 0 or rate != 0.0:
        return "rate", f"an {row['executed']!r} row needs trials 0 and rate 0, got trials {n}, rate {rate!r}"
    return None


def _parse(rec, path, line):
    row = {}
    for c in EXECUTED_COLUMNS:
        text = rec[c].strip()
        if c in _INT or c in _FLOAT:
            if not text:
                if c not in _OPTIONAL:
                    raise InputError("empty cell", path=path, row=line, field=c)
                row[c] = None if c in _INT else _NAN
                continue
            try:
                row[c] = int(text) if c in _INT else float(text)
            except ValueError:
                raise InputError(f"not {'an integer' if c in _INT else 'a number'}: {text!r}", path=path, row=line,
                                 field=c) from None
        else:
            row[c] = text
    problem = _inconsistency(row)
    if problem is not None:
        raise InputError(problem[1], path=path, row=line, field=problem[0])
    return row


def read_executed(path) -> list[dict]:
    """The rows of an ``executed.csv`` (format ``taskpose-executed 1``), checked.

    Parameters
    ----------
    path : the file

    Returns
    -------
    list of dict with the keys ``EXECUTED_COLUMNS``: ints for scene_id, im_id, obj_id, slot,
    trials, successes, invalid, symmetry and inside (None when empty), floats for tx ... rz
    (m, rad), rate, ci_low, ci_high (NaN when empty), strings for the rest

    Raises
    ------
    InputError : naming the file, the line (1-based, as an editor counts) and the field: no
        format line, another format or another version of it, a header without the columns, a duplicated key, a cell
        that is not a number, an ``executed`` value that is none of ``EXECUTED_STATUSES``,
        counts or a rate that do not agree
    """
    meta = read_executed_meta(path)
    check_format(meta.get("format"), EXECUTED_FORMAT.split()[0], path=path, what="an executed file", row=1,
                 required=True)
    with open(path, newline="", encoding="utf-8") as fh:
        try:
            lines = fh.readlines()
        except UnicodeDecodeError as exc:
            raise InputError(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})", path=path) from None
    n_meta = read_header(lines)[1]
    reader = csv.reader(lines[n_meta:])
    header = next(reader, None)
    if header is None:
        raise InputError("no CSV header after the '#' lines", path=path, row=n_meta + 1)
    header = [h.strip() for h in header]
    absent = [c for c in EXECUTED_COLUMNS if c not in header]
    if absent:
        raise InputError(f"the header lacks {absent}", path=path, row=n_meta + 1)
    rows, seen = [], {}
    for cells in reader:
        line = n_meta + reader.line_num
        if not cells or not any(c.strip() for c in cells):
            continue
        if len(cells) != len(header):
            raise InputError(f"{len(cells)} cells, the header has {len(header)}", path=path, row=line)
        row = _parse(dict(zip(header, cells)), path, line)
        key = truth_key(row)
        if key in seen:
            raise InputError(f"key {key} again (first on line {seen[key]})", path=path, row=line)
        seen[key] = line
        rows.append(row)
    return rows


# ------------------------------------------------------------------------------------------- the join


def truth_key(row) -> tuple:
    """(method, scene_id, im_id, obj_id, slot): the key shared by score rows and executed rows."""
    return (str(row["method"]), int(row["scene_id"]), int(row["im_id"]), int(row["obj_id"]), int(row["slot"]))


_JOINED = ("executed", "rate", "trials", "successes", "invalid", "ci_low", "ci_high", "inside")


def _index(executed_rows):
    index = {}
    for r in executed_rows:
        index.setdefault(truth_key(r), r)  # the first file given wins; join_problems reports the others
    return index


def join_truth(score_rows, executed_rows) -> list[dict]:
    """Each score row with its executed row's outcome attached (new dicts; inputs untouched).

    Parameters
    ----------
    score_rows : score rows (``scoring.score_results``, keys ``SCORE_COLUMNS``)
    executed_rows : rows of ``read_executed`` (several files concatenated: a key given twice
        keeps its first row)

    Returns
    -------
    list of dict: the score row plus ``executed`` (yes, assumed, missing, or "none" without an
    executed row), ``rate``, ``trials``, ``successes``, ``invalid``, ``ci_low``, ``ci_high`` and
    ``inside`` (rate and interval NaN, counts 0, inside None for "none"); the score row's own
    θ̂ and symmetry stay (``join_problems`` says where the executed ones differ)
    """
    index = _index(executed_rows)
    out = []
    for r in score_rows:
        e = index.get(truth_key(r))
        joined = dict(r)
        if e is None:
            joined.update(executed="none", rate=_NAN, trials=0, successes=0, invalid=0, ci_low=_NAN, ci_high=_NAN,
                          inside=None)
        else:
            joined.update({k: e[k] for k in _JOINED})
        out.append(joined)
    return out


def _other_theta(e, s, tol) -> bool:
    """The executed θ̂ is not the score row's: another symmetry, or other numbers at the same one."""
    a = np.array([e[c] for c in AXES], dtype=np.float64)
    b = np.array([s[c] for c in AXES], dtype=np.float64)
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return False  # no estimate on one side: join_problems counts that on its own
    # score rows without a symmetry column hold the identity's residual
    sym = s.get("symmetry", 0)
    if e["symmetry"] is not None and _is_finite(sym) and int(sym) != e["symmetry"]:
        return "symmetry" in s
    return bool(np.max(np.abs(a - b)) > tol)


def join_problems(score_rows, executed_rows, tol=1e-6) -> list[str]:
    """What does not fit between score rows and executed rows, as sentences (empty: all fits).

    Executed rows whose key matches no score row, keys given twice, rows whose task or
    setting differ, an executed "missing" row for an estimate scored "ok" (or a row executed
    for one scored "missing"), and
    rows executed at another θ̂ (another symmetry, or numbers apart by more than ``tol``, m
    and rad): the executed file was made from other results.
    """
    scores = {truth_key(r): r for r in score_rows}
    notes, seen = [], set()
    unmatched, twice, other, status, theta = [], [], [], [], []
    for e in executed_rows:
        key = truth_key(e)
        if key in seen:
            twice.append(key)
            continue
        seen.add(key)
        s = scores.get(key)
        if s is None:
            unmatched.append(key)
            continue
        if (e["task"], e["setting"]) != (s["task"], s["setting"]):
            other.append(key)
        # only rows scored by p are sure to have (ok) or lack (missing) a θ̂; no_gt, error, ... may go either way
        if s["status"] in ("ok", "missing") and (e["executed"] == "missing") != (s["status"] == "missing"):
            status.append(key)
        if _other_theta(e, s, tol):
            theta.append(key)
    for keys, what in ((unmatched, "match no score row (another dataset or other results?)"),
                       (twice, "are given more than once (the first is used)"),
                       (other, "name another task or setting than the score row"),
                       (status, "disagree with the scores on whether there is an estimate"),
                       (theta, "were executed at another θ̂ than the scores' (other results?)")):
        if keys:
            notes.append(f"executed truth: {len(keys)} executed rows {what}, e.g. "
                         + ", ".join(map(str, keys[:3])))
    return notes


# ------------------------------------------------------------------------------------------- aggregates


def _group(row) -> str:
    return row["task"] or f"obj_{int(row['obj_id'])}"  # as ``scoring.summarize`` groups plain BOP data


def _finite(values) -> np.ndarray:
    a = np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)
    return a[np.isfinite(a)]


def _is_finite(x) -> bool:
    return x is not None and math.isfinite(x)


def _mean(a) -> float:
    return float(np.mean(a)) if len(a) else _NAN


def _truth_aggregate(rows, n_boot, seed_p, seed_rate):
    # avg_p over the rows ``scoring.summarize`` averages (a missing estimate scores 0), so the two agree
    p = _finite([r["p"] for r in rows if r["status"] in ("ok", "missing")])
    acted = [r for r in rows if r["executed"] in EXECUTED_STATUSES]  # every row the robot acts on
    rate = _finite([r["rate"] for r in acted])
    ran = [r for r in rows if r["executed"] == "yes"]
    outside = [r for r in ran if r["inside"] == 0]
    mean = lambda a: a.mean(axis=-1)  # noqa: E731
    out = {"n": len(rows), "n_scored": int(len(p)), "avg_p": _mean(p)}
    out["avg_p_lo"], out["avg_p_hi"] = bootstrap_ci(p, mean, n_boot, seed_p)
    out.update(n_rate=int(len(rate)), executed_rate=_mean(rate))
    out["executed_rate_lo"], out["executed_rate_hi"] = bootstrap_ci(rate, mean, n_boot, seed_rate)
    out["abs_gap"] = abs(out["avg_p"] - out["executed_rate"])
    out.update(n_inside=sum(r["inside"] == 1 for r in rows), n_executed=len(ran),
               n_assumed=sum(r["executed"] == "assumed" for r in rows),
               n_missing=sum(r["executed"] == "missing" for r in rows),
               n_none=sum(r["executed"] == "none" for r in rows),
               n_outside_executed=len(outside), outside_successes=int(sum(r["successes"] for r in outside)))
    err = lambda sel: _finite([abs(r["p"] - r["rate"]) for r in sel])  # noqa: E731
    out["mae_rows"] = _mean(err(ran))
    out["mae_rows_inside"] = _mean(err([r for r in ran if r["inside"] == 1]))
    return out


def truth_aggregates(joined, n_boot=1000, seed=0) -> list[dict]:
    """Average p against the executed success rate per (method, task, setting).

    Parameters
    ----------
    joined : rows of ``join_truth``
    n_boot : bootstrap resamples per interval
    seed : int; the groups are visited, and avg_p's bootstrap seeded, as ``scoring.summarize``
        does, so avg_p and its interval equal the summary's for the same rows

    Returns
    -------
    list of dict, one per method, task (``obj_<id>`` without a task) and setting (single,
    multi, occ, all): ``n``; ``avg_p`` with ``avg_p_lo``, ``avg_p_hi`` (over the ``n_scored``
    rows summarize averages: missing = 0); ``executed_rate`` with its interval (mean per-row
    rate over the ``n_rate`` rows executed, assumed or missing: every row the robot acts on,
    the last two at 0); ``abs_gap`` = |avg_p − executed_rate|; counts ``n_inside``,
    ``n_executed``, ``n_assumed``, ``n_missing``, ``n_none`` (no executed row);
    ``n_outside_executed`` and their ``outside_successes`` (the paper: beyond the limits the
    task always fails, so this should be 0); ``mae_rows`` = mean |p − rate| over the executed
    rows, ``mae_rows_inside`` over those inside the limits; ``goal_met`` (setting all only,
    else None): abs_gap <= ``GOAL_GAP``, None with fewer than ``GOAL_MIN_INSIDE`` rows inside.
    Both intervals are percentile bootstrap 95 % intervals over rows (``scoring.bootstrap_ci``).
    """
    methods = list(dict.fromkeys(r["method"] for r in joined))
    group = {id(r): _group(r) for r in joined}
    tasks = sorted(set(group.values()))
    out, k = [], 0
    for method in methods:
        for task in tasks:
            sel = [r for r in joined if r["method"] == method and group[id(r)] == task]
            if not sel:
                continue
            for setting in SETTINGS + ("all",):
                part = sel if setting == "all" else [r for r in sel if r["setting"] == setting]
                seed_p = int(np.random.SeedSequence([seed, k]).generate_state(1)[0])
                seed_rate = int(np.random.SeedSequence([seed, k, 1]).generate_state(1)[0])
                agg = {"method": method, "task": task, "setting": setting}
                agg.update(_truth_aggregate(part, n_boot, seed_p, seed_rate))
                agg["goal_met"] = None
                if setting == "all" and agg["n_inside"] >= GOAL_MIN_INSIDE and math.isfinite(agg["abs_gap"]):
                    agg["goal_met"] = bool(agg["abs_gap"] <= GOAL_GAP)
                out.append(agg)
                k += 1
    return out


def _spearman(a, b):
    """Spearman's rho and its p-value over the finite pairs; NaN for < 3 pairs or a constant side."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return _NAN, _NAN, int(len(a))
    res = stats.spearmanr(a, b)
    return float(res.statistic), float(res.pvalue), int(len(a))


def truth_correlations(joined) -> list[dict]:
    """Per task, Spearman's rho of the executed rate against p and against each pose error.

    Over every executed row (``executed == "yes"``) of all methods pooled: does the
    indicator order the estimates as the robot does? Rows assumed or missing are left out:
    their rate was not measured.

    Parameters
    ----------
    joined : rows of ``join_truth``

    Returns
    -------
    list of dict: ``task``, ``against`` (a key of ``CORRELATED``: p, adc_m, adi_m, re_deg, te_m,
    mssd_m, mspd_px), ``n`` (finite pairs), ``rho``, ``pvalue`` (NaN for fewer than 3 pairs or a
    constant side), ``expected_sign`` (+1 for p, −1 for the errors)
    """
    out = []
    ran = [r for r in joined if r["executed"] == "yes"]
    for task in sorted({_group(r) for r in ran}):
        mine = [r for r in ran if _group(r) == task]
        rate = [r["rate"] for r in mine]
        for column, sign in CORRELATED.items():
            values = [np.nan if r.get(column) is None else r[column] for r in mine]
            rho, pvalue, n = _spearman(values, rate)
            out.append({"task": task, "against": column, "n": n, "rho": rho, "pvalue": pvalue,
                        "expected_sign": sign})
    return out


def truth_ranking(aggregates) -> list[dict]:
    """Per task (setting all): the methods ranked by avg p and by the executed rate.

    Parameters
    ----------
    aggregates : rows of ``truth_aggregates``

    Returns
    -------
    list of dict: ``task``; ``by_p`` and ``by_rate``, method names best first (ties by name);
    ``equal``: the two rankings agree (ranks with ties averaged, so a tie on one side and
    not on the other is a disagreement); ``spearman_rho`` / ``spearman_p`` between avg p and
    executed rate over the methods (NaN for fewer than 3 or a constant side); ``n_methods``;
    ``discordant``: the pairs [a, b] that avg p orders a > b and the robot b > a (strictly on
    both sides: a tie orders nothing), and ``discordant_separated``, those of them whose
    executed rates' 95 % intervals do not overlap (an inversion the robot's trials resolve).
    Methods without a finite avg p and executed rate are listed in ``unranked``.
    """
    out = []
    rows = [a for a in aggregates if a["setting"] == "all"]
    for task in sorted({a["task"] for a in rows}):
        mine = [a for a in rows if a["task"] == task]
        ok = [a for a in mine if _is_finite(a["avg_p"]) and _is_finite(a["executed_rate"])]
        p = np.array([a["avg_p"] for a in ok], dtype=np.float64)
        rate = np.array([a["executed_rate"] for a in ok], dtype=np.float64)
        names = [a["method"] for a in ok]
        by = lambda v: [names[i] for i in sorted(range(len(names)), key=lambda i: (-v[i], names[i]))]  # noqa: E731
        rho, pvalue, _ = _spearman(p, rate)
        discordant = [[names[i], names[j]] for i in range(len(ok)) for j in range(len(ok))
                      if p[i] > p[j] and rate[i] < rate[j]]
        index = {a["method"]: a for a in ok}
        separated = [[a, b] for a, b in discordant
                     if _is_finite(index[a].get("executed_rate_hi")) and _is_finite(index[b].get("executed_rate_lo"))
                     and index[a]["executed_rate_hi"] < index[b]["executed_rate_lo"]]
        out.append({"task": task, "by_p": by(p), "by_rate": by(rate),
                    "equal": bool(np.array_equal(stats.rankdata(-p), stats.rankdata(-rate))),
                    "discordant": discordant, "discordant_separated": separated,
                    "spearman_rho": rho, "spearman_p": pvalue, "n_methods": len(ok),
                    "unranked": [a["method"] for a in mine if a["method"] not in names]})
    return out


def calibration_bins(joined, bins=10) -> list[dict]:
    """Reliability diagram data: the executed rate against p, in ``bins`` equal bins of p.

    Over the executed rows (``executed == "yes"``) with a finite p and rate; bin i holds
    floor(p · bins) = i (p = 1 in the last bin).

    Parameters
    ----------
    joined : rows of ``join_truth`` (filter them first for one task or method)
    bins : int, number of equal bins over [0, 1]

    Returns
    -------
    list of ``bins`` dict: ``lo``, ``hi`` (the bin's edges), ``count``, ``mean_p``, ``mean_rate``
    (NaN for an empty bin), ``trials`` (valid attempts in the bin)
    """
    if int(bins) < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    bins = int(bins)
    ran = [r for r in joined if r["executed"] == "yes" and np.isfinite(r["p"]) and np.isfinite(r["rate"])]
    p = np.array([r["p"] for r in ran], dtype=np.float64)
    rate = np.array([r["rate"] for r in ran], dtype=np.float64)
    trials = np.array([r["trials"] for r in ran], dtype=np.int64)
    idx = np.clip(np.floor(np.clip(p, 0.0, 1.0) * bins).astype(int), 0, bins - 1)
    out = []
    for i in range(bins):
        hit = idx == i
        out.append({"lo": i / bins, "hi": (i + 1) / bins, "count": int(hit.sum()), "mean_p": _mean(p[hit]),
                    "mean_rate": _mean(rate[hit]), "trials": int(trials[hit].sum())})
    return out


def calibration_by_task(joined, bins=10) -> dict:
    """``calibration_bins`` per task (``obj_<id>`` without a task) and, under "all", pooled."""
    out = {task: calibration_bins([r for r in joined if _group(r) == task], bins)
           for task in sorted({_group(r) for r in joined})}
    out["all"] = calibration_bins(joined, bins)
    return out


def truth_goal(aggregates) -> dict:
    """The goal verdict per (method, task) of setting all, and over all of them.

    Returns
    -------
    {"gap": GOAL_GAP, "min_inside": GOAL_MIN_INSIDE, "verdicts": [{"method", "task", "met",
    "abs_gap", "n_inside"}], "met"}: ``met`` is True when every (method, task) that could be
    judged (``goal_met`` not None) met the goal, None when none could be judged.
    """
    verdicts = [{"method": a["method"], "task": a["task"], "met": a["goal_met"], "abs_gap": a["abs_gap"],
                 "n_inside": a["n_inside"]} for a in aggregates if a["setting"] == "all"]
    judged = [v["met"] for v in verdicts if v["met"] is not None]
    return {"gap": GOAL_GAP, "min_inside": GOAL_MIN_INSIDE, "verdicts": verdicts,
            "met": all(judged) if judged else None}
