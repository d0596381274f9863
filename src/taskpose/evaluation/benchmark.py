"""The evaluation run: results files in, scores, summary, tables and figures out.

``evaluate`` scores every results file of a dataset and writes to ``out``::

    scores.csv      one row per targeted ground-truth instance and method
    summary.csv     aggregates per method, task and setting (with 95% intervals)
    summary.json    the same, with the dataset and task facts, the results files'
                    defects and matching counts, each task model against its
                    controlled experiments (Fig. 1), versions and parameters
    defects.csv     every rejected results row, with its reason
    truth.csv       with ``executed``: avg p against the executed success rate per method,
                    task and setting (``truth.truth_aggregates``)
    table.md, table.tex, table.txt   the paper's Table comparison1
    figures/*.png, *.pdf
    manifest.json   written last: every file above with its SHA-256 and size, and the run's id
                    (``summary.json`` names it too); ``report`` refuses a folder that does not
                    match it (``manifest``: why a manifest rather than a swapped-in folder)

``benchmark`` runs the estimators first (``taskpose.estimators.run_estimation``),
then ``evaluate``, then writes the HTML report.
"""
from __future__ import annotations

import csv
import datetime as _dt
import math
import platform
import sys
from pathlib import Path

import numpy as np

from ..files import atomic_write, sha256_file
from ..parallel import progress_bar
from . import figures as figs
from . import manifest, tables
from ..results import failures_path, read_failures, read_results
from .outputs import SUMMARY_FORMAT, SUMMARY_VERSION, write_defects, write_summary
from .scoring import SCORE_COLUMNS, SETTINGS, EvaluationContext, score_results, summarize, unique_names

__all__ = ["evaluate", "benchmark", "versions", "dataset_facts", "task_facts", "write_csv", "jsonable"]



def versions() -> dict:
    """Versions of taskpose and the libraries behind the numbers."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    import importlib

    for name in ("taskpose", "numpy", "scipy", "matplotlib", "open3d", "trimesh"):
        try:
            mod = sys.modules.get(name) or importlib.import_module(name)
            out[name] = str(getattr(mod, "__version__", "?"))
        except Exception:  # reported as missing, never fatal
            out[name] = "not installed"
    return out


def jsonable(x):
    """Plain JSON types; NaN and infinities become None (valid JSON for any reader)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (str, int, bool)) or x is None:
        return x
    return str(x)


def write_csv(path, rows, columns) -> None:
    """Write dict rows atomically; NaN as empty cells."""
    with atomic_write(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow(["" if isinstance(r.get(c), float) and not math.isfinite(r[c]) else
                        (f"{r[c]:.9g}" if isinstance(r.get(c), float) else r.get(c, "")) for c in columns])


def dataset_facts(dataset, targets) -> dict:
    """What the report says about the dataset: root, objects, targets per task and setting."""
    counts = {}
    for t in targets:
        key = (t.task or "-", t.setting or "-")
        counts[key] = counts.get(key, 0) + int(t.inst_count)
    facts = {"root": str(getattr(dataset, "root", "")), "type": type(dataset).__name__,
             "obj_ids": [int(o) for o in getattr(dataset, "obj_ids", [])],
             "images": len({(t.scene_id, t.im_id) for t in targets}), "targets": len(targets),
             "instances": int(sum(t.inst_count for t in targets)),
             "instances_per_task_setting": [{"task": k[0], "setting": k[1], "instances": v}
                                            for k, v in sorted(counts.items())]}
    diam = {}
    for o in facts["obj_ids"]:
        try:
            diam[str(o)] = float(dataset.model_info(o).get("diameter", float("nan")))
        except Exception:
            diam[str(o)] = None
    facts["diameters_m"] = diam
    return facts


def task_facts(ctx: EvaluationContext) -> dict:
    """Per task: part, gripper, criterion, limits, symmetries, its model's file and hash."""
    out, scored = {}, ctx.scored_with()
    for name, task in sorted(ctx.tasks().items()):
        f = {"part": task.part, "obj_id": int(task.obj_id), "gripper": task.gripper, "criterion": task.criterion,
             "limits": np.asarray(task.limits).tolist(), "tau_t_m": task.tau_t, "tau_r_rad": task.tau_r,
             "symmetries": int(len(task.symmetries)), "T_model_grasp_is_identity":
             bool(np.allclose(task.T_model_grasp, np.eye(4))), "description": task.description}
        try:
            path = ctx.model_path(name)
            f["model"], f["model_sha256"] = str(path), sha256_file(path)
        except Exception as exc:
            f["model"], f["model_error"] = None, f"{type(exc).__name__}: {exc}"
        used = scored.get(name)
        if used is not None:
            f["model_choice"], f["model_estimator"] = used["choice"], used["estimator"]
        bw = getattr(ctx._models.get(name), "bandwidth_", None)
        if bw is not None:
            f["bandwidth"] = np.asarray(bw).tolist()
        meta = getattr(ctx._models.get(name), "metadata_", None) or {}
        f["model_provisional"] = bool(meta.get("provisional", False))
        out[name] = f
    return out


def estimator_failures(results_path, top=10) -> dict:
    """The failures sidecar ``<stem>.failures.csv`` that ``run_estimation`` writes beside its CSV.

    Returns {"n": count, "reasons": {reason: count}} (the ``top`` most common), empty counts when absent.
    InputError when it is not UTF-8 or holds a cell over ``inputs.MAX_FIELD_CHARS``.
    """
    p = Path(results_path)
    side = failures_path(p)
    if not p.is_file() or not side.is_file():
        return {"n": 0, "reasons": {}}
    counts = {}
    for rec in read_failures(side):
        reason = (rec.get("reason") or "unknown").strip()[:120]
        counts[reason] = counts.get(reason, 0) + 1
    ranked = sorted(counts.items(), key=lambda kv: -kv[1])
    return {"n": int(sum(counts.values())), "reasons": dict(ranked[:top])}


def _agreements(ctx, controlled, log) -> dict:
    """Per task: its model against its controlled experiment (``controlled.agreement``)."""
    from .controlled import agreement

    out = {}
    for name, path in controlled.items():
        model = ctx.model(name)
        if model is None:
            continue
        try:
            out[name] = {"file": Path(path).name, **agreement(path, model)}
        except Exception as exc:  # a bad file is reported, never fatal
            log.append(f"controlled experiment of {name}: {type(exc).__name__}: {exc}")
    return out


def _offaxis_agreements(ctx, files, log) -> dict:
    """Per task: its scoring model against its held-out off-axis points (``evaluation.offaxis``).

    p is the scoring model's at each point; beside it the paper's model's headline measures on
    the same points when the scoring model is another (issue 17: a Brier score below the paper's).
    """
    from .offaxis import measures_of_rows, read_offaxis
    from ..success import PAPER_ESTIMATOR, load_task_model
    from ..success.task_models import estimator_of

    out = {}
    for name, path in sorted(files.items()):
        model = ctx.model(name)
        if model is None:
            continue
        try:
            rows, meta = read_offaxis(path)
            theta = np.array([[r[a] for a in ("tx", "ty", "tz", "rx", "ry", "rz")] for r in rows]).reshape(-1, 6)
            measures = measures_of_rows(rows, model.predict_proba(theta))
        except Exception as exc:  # a bad file is reported, never fatal
            log.append(f"off-axis points of {name}: {type(exc).__name__}: {exc}")
            continue
        paper = None
        if name not in ctx._given and estimator_of(model) != PAPER_ESTIMATOR:
            try:
                ref = load_task_model(ctx.dataset.task_model(name, which="paper"))
                m = measures_of_rows(rows, ref.predict_proba(theta))
                paper = {k: m[k] for k in ("mean_abs_error", "brier", "brier_baseline", "brier_skill", "max_bin_gap")}
            except Exception as exc:  # the comparison is extra: noted, never fatal
                log.append(f"off-axis points of {name}: the paper's model not compared ({type(exc).__name__}: {exc})")
        out[name] = {"file": Path(path).name, "trials": meta.get("trials"), "seed": meta.get("seed"),
                     "setup": meta.get("setup"), **measures, "paper": paper,
                     "scored_by_paper": estimator_of(model) == PAPER_ESTIMATOR}
    return out


def _draw_figures(out, rows, ctx, controlled, log, offaxis=None):
    """Every figure the data allows; a figure that fails is logged, not fatal."""
    fig_dir = out / "figures"
    written = []
    tasks = sorted({r["task"] for r in rows if r["task"]})

    def attempt(name, fn, *args, **kw):
        try:
            written.extend(str(p.relative_to(out)) for p in fn(*args, **kw))
        except Exception as exc:
            log.append(f"figure {name}: {type(exc).__name__}: {exc}")

    for task in tasks:
        if any(r["task"] == task and r["status"] == "ok" for r in rows):
            attempt(f"adc_vs_gp_{task}", figs.fig_adc_vs_gp, rows, task, fig_dir / f"adc_vs_gp_{task}")
    series = {}
    for task in tasks:
        for method in dict.fromkeys(r["method"] for r in rows):
            sel = [r for r in rows if r["task"] == task and r["method"] == method and r["status"] == "ok"]
            if sel:
                series.setdefault(task, []).append((method, [r["adc_m"] for r in sel], [r["p"] for r in sel]))
    curves = {}
    for task in tasks:
        t = ctx.tasks().get(task)
        model = ctx.model(task) if t is not None else None
        if model is None:
            continue
        try:
            curves[task] = figs.controlled_curves(t, model, ctx.points(t.obj_id))
        except Exception as exc:
            log.append(f"controlled curves {task}: {type(exc).__name__}: {exc}")
            continue
        ctl = (controlled or {}).get(task)
        attempt(f"model_slices_{task}", figs.fig_model_slices, model, t, fig_dir / f"model_slices_{task}",
                controlled=ctl)
        v = np.concatenate([c[2] for c in curves[task].values()])
        p = np.concatenate([c[1] for c in curves[task].values()])
        series.setdefault(task, []).append(("controlled", v, p))
    for task, m in sorted((offaxis or {}).items()):
        attempt(f"offaxis_{task}", _offaxis_figure, m, task, fig_dir / f"offaxis_{task}")
    if series:
        attempt("succ_adc_xyplot", figs.fig_succ_adc_xyplot, series, fig_dir / "succ_adc_xyplot")
    if curves:
        attempt("controlled_adc_vs_gp", figs.fig_controlled_adc_vs_gp, curves, fig_dir / "controlled_adc_vs_gp")
    return written


def _offaxis_figure(measures, task, stem) -> list[Path]:
    """The reliability diagram of a task's off-axis points under the scoring model (PNG and PDF)."""
    from .offaxis import plot_reliability

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    plot_reliability(measures, *paths, title=f"{task}: the scoring model against held-out off-axis points "
                                            f"({measures.get('file')})")
    return paths


def _executed_paths(executed) -> list[Path]:
    """A path, a folder holding ``executed.csv``, or a list of them, as file paths."""
    items = [executed] if isinstance(executed, (str, Path)) else list(executed)
    return [Path(p) / "executed.csv" if Path(p).is_dir() else Path(p) for p in items]


def _read_executed(paths):
    """Every executed file's facts and rows, concatenated; read before scoring so a bad file fails at once."""
    from .truth import check_execution_set, read_executed, read_executed_meta

    files, rows = [], []
    for path in paths:
        mine = read_executed(path)
        check_execution_set(path)
        files.append({"path": str(path), "name": path.name, "sha256": sha256_file(path), "rows": len(mine),
                      "meta": read_executed_meta(path)})
        rows.extend(mine)
    return files, rows


def _dataset_notes(dataset, files) -> list:
    """Executed files whose ``dataset_sha256`` is not this dataset's (checked when ``execute`` can tell)."""
    from .execute import ground_truth_fingerprint

    recorded = [f for f in files if f["meta"].get("dataset_sha256")]
    if not recorded:
        return []
    try:
        mine = str(ground_truth_fingerprint(dataset))
    except Exception as exc:  # a dataset it cannot hash is noted, never fatal
        return [f"executed truth: dataset not checked against the executed files ({type(exc).__name__}: {exc})"]
    return [f"executed truth: {f['name']} was made for another dataset (its dataset_sha256 "
            f"{f['meta']['dataset_sha256'][:12]}, this dataset's {mine[:12]})"
            for f in recorded if f["meta"]["dataset_sha256"] != mine]


def _truth_section(out, rows, files, executed_rows, n_boot, seed, log) -> tuple[dict, list, dict]:
    """Join the executed truth to the scores; write ``truth.csv``; the summary's "truth" section."""
    from . import truth as tr

    log.extend(tr.join_problems(rows, executed_rows))
    joined = tr.join_truth(rows, executed_rows)
    aggs = tr.truth_aggregates(joined, n_boot=n_boot, seed=seed)
    write_csv(out / "truth.csv", aggs, list(aggs[0]) if aggs else ["method", "task", "setting"])
    calibration = tr.calibration_by_task(joined)
    params = {}
    for key in ("trials", "seed", "setup", "setup_version", "dataset"):
        values = [f["meta"].get(key) for f in files]
        if any(v is not None for v in values):
            params[key] = values[0] if len(set(values)) == 1 else values  # files that disagree: each one's value
    section = {"files": files, "csv": "truth.csv", "parameters": params, "aggregates": aggs,
               "correlations": tr.truth_correlations(joined), "ranking": tr.truth_ranking(aggs),
               "calibration": calibration, "goal": tr.truth_goal(aggs)}
    return section, aggs, calibration


def evaluate(dataset, results, out, *, models=None, targets=None, n_boot=1000, seed=0, bop_errors=True,
             figures=True, model_points="cloud", max_points=5000, obj_id=None, controlled=None,
             executed=None, progress=True, summary_extra=None, task_model="default", offaxis=None) -> dict:
    """Score results files and write scores, summary, tables and figures to ``out``.

    Parameters
    ----------
    dataset : a BopDataset (``taskpose.dataset.load_dataset``) or a path to one
    results : list of paths (BOP CSV files or 4x4-matrix folders), or
        ``(name, path)`` pairs to name the methods explicitly
    out : output folder (created)
    models : dict task name -> object with ``predict_proba``, optional (default: the
        dataset's task models)
    targets : list of Target, default the dataset's
    n_boot, seed : bootstrap resamples and seed of every 95% interval
    bop_errors : also MSSD and MSPD
    figures : draw the figures
    model_points, max_points : the model points of ADC (see ``EvaluationContext``)
    obj_id : object of matrix files whose names give none
    controlled : dict task -> path of a controlled per-axis experiment CSV (Fig. 1); a task
        without one uses the dataset's ``tasks/<task>_validation.csv`` when it fits the task
    executed : path of an ``executed.csv`` (``taskpose execute``), a folder holding one, or a
        list of them (rows concatenated), optional: each estimate's θ̂ run in the cell; adds
        ``truth.csv``, the summary's "truth" section and the figures calibration, truth_vs_p.
        Executed rows that fit no score row, or a file made for another dataset, are noted in
        the log; evaluation goes on
    summary_extra : dict, more top-level sections of ``summary.json`` (``benchmark``'s own)
    offaxis : dict task -> path of held-out off-axis points (``taskpose validate``'s ``offaxis.csv``);
        a task without one uses the dataset's ``tasks/<task>_offaxis.csv`` when it fits the task;
        each is scored with the task's scoring model (``summary.json``'s ``offaxis``)
    task_model : which of the dataset's task models scores: "default", "paper" (the paper's
        Nadaraya-Watson) or an estimator's name ("nw", "boundary"); ``summary.json`` (its
        ``scored_with``: per task the estimator and file) and ``manifest.json`` record what scored

    Returns
    -------
    the summary document (also written as ``summary.json``)

    The outputs are one set (``manifest``): ``manifest.json`` first says that this run is
    writing the folder, then lists every file written, once the last one is in place.
    """
    out = Path(out)
    doc, written = _evaluate(dataset, results, out, models=models, targets=targets, n_boot=n_boot,
                             seed=seed, bop_errors=bop_errors, figures=figures, model_points=model_points,
                             max_points=max_points, obj_id=obj_id, controlled=controlled, executed=executed,
                             progress=progress, extra=summary_extra, task_model=task_model, offaxis=offaxis)
    manifest.finish(out, doc["run"], written, extra={"task_model": doc["parameters"]["task_model"],
                                                     "scored_with": doc["scored_with"]})
    return doc


def _evaluate(dataset, results, out, *, models, targets, n_boot, seed, bop_errors, figures, model_points,
              max_points, obj_id, controlled, executed, progress, extra, task_model,
              offaxis) -> tuple[dict, list[str]]:
    """``evaluate``'s work: every output but the final manifest; returns the summary and the files written.

    Everything that can fail on a bad input (the dataset, the results, the executed files) is
    read before ``manifest.begin``, so a refused input leaves the previous set as it was.
    """
    if isinstance(dataset, (str, Path)):
        from ..dataset import load_dataset

        dataset = load_dataset(dataset)
    ctx = EvaluationContext(dataset, models=models, model_points=model_points, max_points=max_points, seed=seed,
                            task_model=task_model)
    targets = list(dataset.targets() if targets is None else targets)
    if task_model != "default":  # a model the dataset does not ship is refused now, not row by row
        for name in sorted(set(ctx.tasks()) - set(models or {})):
            ctx.model_path(name)
    exec_paths = _executed_paths(executed) if executed is not None else []
    exec_files, exec_rows = _read_executed(exec_paths)
    loaded = []
    for item in results:
        name, path = item if isinstance(item, tuple) else (None, item)
        loaded.append(read_results(path, method=name, obj_id=obj_id))
    loaded = unique_names(loaded)
    rows, files, defects, log = [], [], [], []
    n_slots = int(sum(t.inst_count for t in targets))
    bar = progress_bar(n_slots * len(loaded), "evaluate") if progress else None
    try:
        for res in loaded:
            mine, counts = score_results(ctx, res, targets, bop_errors=bop_errors, bar=bar)
            rows.extend(mine)
            p = Path(res.path)
            files.append({"method": res.method, "path": res.path, "name": p.name,
                          "sha256": sha256_file(p) if p.is_file() else None,
                          "estimates_read": len(res.estimates), "rows_rejected": len(res.defects),
                          "estimator_failures": estimator_failures(p),
                          "mean_time_s": float(np.mean(times)) if (times := [e.time_s for e in res.estimates
                                                                              if e.time_s >= 0]) else None,
                          "defects": res.defect_counts(), "matching": counts.to_dict(),
                          "row_status": {s: sum(r["status"] == s for r in mine)
                                         for s in dict.fromkeys(r["status"] for r in mine)}})
            defects.extend({"method": res.method, "file": p.name, "row": d.row, "kind": d.kind,
                            "message": d.message} for d in res.defects)
    finally:
        if bar is not None:
            bar.close()
    run = manifest.begin(out)
    written = ["scores.csv", "defects.csv", "summary.csv", "table.md", "table.tex", "table.txt"]
    write_csv(out / "scores.csv", rows, SCORE_COLUMNS)
    write_defects(out / "defects.csv", defects)
    aggregates = summarize(rows, n_boot=n_boot, seed=seed)
    agg_cols = list(aggregates[0]) if aggregates else ["method", "task", "setting"]
    write_csv(out / "summary.csv", aggregates, agg_cols)
    tfacts = task_facts(ctx)
    heading = {k: {"part": v["part"], "gripper": v["gripper"]} for k, v in tfacts.items()}
    with atomic_write(out / "table.md") as fh:
        fh.write(tables.markdown_table(aggregates, heading))
    with atomic_write(out / "table.tex") as fh:
        fh.write(tables.latex_table(aggregates, heading))
    with atomic_write(out / "table.txt") as fh:
        fh.write(tables.terminal_table(aggregates, heading))
    from .controlled import controlled_experiments

    controlled, notes = controlled_experiments(dataset, ctx.tasks(), controlled)
    log.extend(notes)
    offaxis_files, notes = controlled_experiments(dataset, ctx.tasks(), offaxis, suffix="_offaxis.csv",
                                                  what="off-axis points")
    log.extend(notes)
    offaxis_doc = _offaxis_agreements(ctx, offaxis_files, log)
    log.extend(note for _, note in sorted(ctx.model_notes.items()))
    drawn = _draw_figures(out, rows, ctx, controlled, log, offaxis_doc) if figures else []
    truth = None
    if exec_paths:
        log.extend(_dataset_notes(dataset, exec_files))
        truth, truth_aggs, calibration = _truth_section(out, rows, exec_files, exec_rows, n_boot, seed, log)
        written.append("truth.csv")
        for name, fn, data in (("calibration", figs.fig_calibration, calibration),
                               ("truth_vs_p", figs.fig_truth_vs_p, truth_aggs)) if figures else ():
            try:
                drawn.extend(str(p.relative_to(out)) for p in fn(data, out / "figures" / name))
            except Exception as exc:  # a figure that fails is logged, not fatal
                log.append(f"figure {name}: {type(exc).__name__}: {exc}")
    doc = {"format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, "run": run,
           "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
           "parameters": {"n_boot": n_boot, "seed": seed, "bop_errors": bop_errors, "model_points": model_points,
                          "max_points": max_points, "settings": list(SETTINGS), "p_success": 0.9,
                          "best_fraction": 0.25, "matching_error": "ADC", "task_model": task_model},
           "versions": versions(), "dataset": dataset_facts(dataset, targets), "tasks": tfacts,
           "results": files, "aggregates": aggregates, "controlled": _agreements(ctx, controlled, log),
           "offaxis": offaxis_doc,
           "figures": drawn, "scored_with": ctx.scored_with(),
           "model_errors": dict(ctx.model_errors), "log": log}
    if truth is not None:
        doc["truth"] = truth
    doc = jsonable({**doc, **(extra or {})})
    write_summary(out / "summary.json", doc)  # the last output: the manifest follows
    return doc, [*written, *(p.replace("\\", "/") for p in drawn), "summary.json"]


def benchmark(dataset, methods, out, *, workers=None, refine=None, crop_to_mask=False, report=True,
              params=None, scene_prep="table", executor=None, execute=None, execute_options=None,
              **evaluate_kw) -> dict:
    """Estimate with each method, evaluate, and write the report (``out/report.html``).

    Parameters
    ----------
    dataset : BopDataset or path
    methods : list of estimator names (``taskpose.estimators.available_estimators()``); one of the
        paper's six with the suffix ``-paper`` (``hg-paper``) is that method as the paper ran it: no
        verification, no refinement (``paper_table.paper_variant``), scored beside the improved one
    out : output folder; results go to ``out/results/<method>.csv`` (resumable)
    workers, refine, crop_to_mask, scene_prep : passed to ``run_estimation`` (``refine`` not to a
        ``-paper`` method)
    params : dict method -> dict of estimator parameters, optional
    executor : a ``taskpose.parallel`` Executor (e.g. a Dask cluster) shared by every method's run
    execute : int or None, K: run every estimate's θ̂ K times in its task's cell
        (``taskpose.evaluation.execute``, into ``out/execution``) and evaluate against it
    execute_options : dict, more keywords of ``execute`` (outside, setup, setup_options, seed)
    evaluate_kw : passed to ``evaluate``

    The evaluation's outputs are one set, as ``evaluate``'s (``manifest``); the previous
    ``report.html`` is removed before ``evaluate`` starts and the new one written after the
    manifest, so a kill leaves no report rather than a stale one. ``results/`` and
    ``execution/`` are resumable on their own and outside the set.
    """
    from ..estimators import run_estimation
    from .paper_table import paper_variant

    out = Path(out)
    if isinstance(dataset, (str, Path)):
        from ..dataset import load_dataset

        dataset = load_dataset(dataset)
    paths = []
    for method in methods:
        csv_path = out / "results" / f"{method}.csv"
        kw = {}
        name, method_refine = method, refine
        variant = paper_variant(method)
        if variant is not None:
            name, kw["params"], method_refine = variant
        if params and method in params:
            kw["params"] = {**kw.get("params", {}), **params[method]}
        if scene_prep != "table":  # run_estimation's default
            kw["scene_prep"] = scene_prep
        if executor is not None:
            kw["executor"] = executor
        run_estimation(dataset, name, csv_path, workers=workers, refine=method_refine, crop_to_mask=crop_to_mask,
                       **kw)
        paths.append((method, csv_path))
    if execute:
        from .execute import execute as run_execution

        done = run_execution(dataset, paths, out / "execution", trials=int(execute), executor=executor,
                             workers=workers, **(execute_options or {}))
        evaluate_kw["executed"] = [done.executed, *(evaluate_kw.get("executed") or [])]
    section = {"methods": list(methods), "workers": workers, "refine": refine,
               "crop_to_mask": crop_to_mask, "scene_prep": scene_prep, "execute": execute,
               **({"execute_options": execute_options} if execute else {})}
    (out / "report.html").unlink(missing_ok=True)  # the report of the set about to be replaced
    doc = evaluate(dataset, paths, out, summary_extra={"benchmark": section}, **evaluate_kw)
    if report:
        from .report import write_report

        write_report(out, out / "report.html")
    return doc
