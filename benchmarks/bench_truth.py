"""The benchmark against its own truth: avg p of every method and task beside the executed success rate.

Builds (or reuses) a dataset, estimates with every method (resumable), runs every estimate's θ̂
``--trials`` times in its task's cell (``taskpose execute``), evaluates with the executed truth and
writes the report. Prints, per task and method: avg p and the executed rate with their 95 %
intervals, the gap, the per-row mean |p − rate|, and the goal (|avg p − rate| <= 0.05 where >= 20
estimates lie inside the limits; the methods' order by avg p equal to their order by executed rate).

Cost: the execution's attempts per second against Algorithm 1's own sampling in the same run
(the same cells, ``collect_samples`` on the same worker count), as a ratio.

Usage: python benchmarks/bench_truth.py [--work DIR] [--images-per-setting 20] [--dataset-seed 101]
       [--methods all] [--trials 10] [--outside 10] [--workers 2]
The figures of a run go to DIR/bench_truth.json; the report to DIR/bench/report.html.
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ALL_METHODS = "ransac,nnsr,hg,st,gc,si,ppf,fpfh"


def sampling_speed(tasks, workers, attempts=40, seed=12345) -> float:
    """Attempts per second of ``collect_samples`` on the same cells: the baseline of the execution's cost."""
    from taskpose.parallel import make_executor
    from taskpose.sampling.runner import collect_samples

    total, seconds = 0, 0.0
    with tempfile.TemporaryDirectory() as tmp, make_executor(workers) as executor:
        for name, task in sorted(tasks.items()):
            t0 = time.perf_counter()
            log = collect_samples(task, attempts, Path(tmp) / f"{name}.csv", seed=seed, executor=executor,
                                  progress=False)
            seconds += time.perf_counter() - t0
            total += log.next_index
    return total / seconds


def main(argv=None):
    from taskpose.runtime import configure_process

    configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="bench_truth", help="working folder (dataset, estimates, executions)")
    ap.add_argument("--dataset", default=None, help="an existing dataset instead of building one in --work")
    ap.add_argument("--images-per-setting", type=int, default=20)
    ap.add_argument("--dataset-seed", type=int, default=101)
    ap.add_argument("--methods", default=ALL_METHODS)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--outside", type=int, default=10, help="rows beyond the limits executed per task (-1: all)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="seed of the executed attempts")
    args = ap.parse_args(argv)

    from taskpose.dataset import load_dataset
    from taskpose.dataset.build import build_dataset
    from taskpose.estimators import run_estimation
    from taskpose.evaluation.benchmark import evaluate
    from taskpose.evaluation.execute import execute
    from taskpose.evaluation.report import write_report

    work = Path(args.work)
    root = Path(args.dataset) if args.dataset else work / "data"
    if not args.dataset:
        build_dataset(root, images_per_setting=args.images_per_setting, seed=args.dataset_seed,
                      workers=args.workers)
    dataset = load_dataset(root)
    methods = [m for m in args.methods.split(",") if m]
    bench = work / "bench"
    paths = []
    for method in methods:
        path = bench / "results" / f"{method}.csv"
        run_estimation(dataset, method, path, workers=args.workers)
        paths.append((method, path))
    outside = None if args.outside < 0 else args.outside
    ex = execute(dataset, paths, bench / "execution", trials=args.trials, seed=args.seed, outside=outside,
                 workers=args.workers)
    doc = evaluate(dataset, paths, bench, executed=[ex.executed], progress=False)
    write_report(bench, bench / "report.html")
    truth = doc["truth"]
    baseline = sampling_speed(dataset.tasks(), args.workers)

    print(f"{len(dataset.targets())} targets, {len(methods)} methods, K = {args.trials}, outside cap "
          f"{args.outside}; dataset {root}")
    print(f"{'task':6} {'method':7} {'n':>4} {'inside':>6} {'avg p [95% CI]':>22} {'executed [95% CI]':>22} "
          f"{'gap':>6} {'row MAE':>7} goal")
    for a in truth["aggregates"]:
        if a["setting"] != "all":
            continue

        def ci(name):
            lo, hi = a.get(name + "_lo"), a.get(name + "_hi")
            return f"{a[name]:.3f} [{lo:.2f}, {hi:.2f}]" if lo is not None else f"{a[name]:.3f}"

        goal = {True: "met", False: "NOT met", None: "n/a (< 20 inside)"}[a.get("goal_met")]
        mae = a.get("mae_rows")
        print(f"{a['task']:6} {a['method']:7} {a['n']:4d} {a['n_inside']:6d} {ci('avg_p'):>22} "
              f"{ci('executed_rate'):>22} {a['abs_gap']:6.3f} {'' if mae is None else f'{mae:7.3f}'} {goal}")
    for r in truth["ranking"]:
        pairs = ", ".join(f"{a}/{b}" for a, b in r["discordant"]) or "none"
        print(f"{r['task']}: order by avg p {' > '.join(r['by_p'])}; by executed rate "
              f"{' > '.join(r['by_rate'])}: {'equal' if r['equal'] else 'DIFFERENT'}; discordant pairs "
              f"{pairs}; of them with separated executed intervals: {len(r['discordant_separated'])}")
    for task in sorted({c["task"] for c in truth["correlations"]}):
        print(f"{task}: Spearman of executed success with " + ", ".join(
            f"{c['against']} {c['rho']:+.2f} (n {c['n']})" if c["rho"] is not None else f"{c['against']} -"
            for c in truth["correlations"] if c["task"] == task))
    speed = ex.attempts_per_second
    print(f"execution: {ex.attempts_run} attempts in {ex.seconds:.0f} s = {speed:.2f} attempts/s; sampling "
          f"(collect_samples, same cells, {args.workers} workers) {baseline:.2f} attempts/s: ratio {speed / baseline:.2f}")
    out = {"truth": truth, "attempts_run": ex.attempts_run, "seconds": ex.seconds, "attempts_per_second": speed,
           "sampling_attempts_per_second": baseline, "argv": sys.argv[1:]}
    (work / "bench_truth.json").write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
