"""``taskpose fit SAMPLES.csv -o MODEL.npz``: fit a success model to grasp samples.

``--estimator nw`` (the default) is the paper's Nadaraya-Watson estimate; ``--estimator boundary``
the boundary model (``taskpose.success.boundary``). Both record the same provenance.
"""
from __future__ import annotations

import sys
import warnings

import numpy as np

from ..errors import InputError
from ..tasks import AXES


def register(subparsers) -> None:
    p = subparsers.add_parser("fit", help="fit the success model P(X=1|theta) to samples",
                              description="Fit a success model to a sample file: the paper's Nadaraya-Watson "
                                          "estimate (Sec. 3.1; bandwidths by leave-one-out log-likelihood) or "
                                          "the boundary model (soft faces around the canonical grasp, maximum "
                                          "likelihood).")
    p.add_argument("samples", help="sample file (CSV with header tx,ty,tz,rx,ry,rz,y, or 7 values per row)")
    p.add_argument("-o", "--out", required=True, help="model file to write (.npz)")
    p.add_argument("--estimator", choices=("nw", "boundary"), default="nw",
                   help="nw: the paper's Nadaraya-Watson (default); boundary: the boundary model")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--task", help="task name or file: its sampling limits bound the model")
    g.add_argument("--limits", help='sampling limits "lo,hi;lo,hi;..." for tx,ty,tz (m), rx,ry,rz (rad); '
                                     'write --limits="-0.01,0.01;..." (with =) since they start with a minus')
    p.add_argument("--bandwidth", help="nw: fixed bandwidth(s), one value or six comma-separated (m, rad); "
                                       "skips the search")
    p.add_argument("--neighbors", choices=("auto", "exact", "local"), default=None,
                   help="nw: exact sums, or the local cut-off for large N (default: auto)")
    p.add_argument("--radius", type=float, default=None,
                   help="nw: local cut-off in scaled distance (default: from a 1e-3 budget on its effect on p, 5.75)")
    p.add_argument("--max-iter", type=int, default=None,
                   help="iterations of the search: nw's bandwidth search (default 100), the boundary model's "
                        "optimiser per start (default 500)")
    p.add_argument("--loo-subsample", type=int, default=None,
                   help="nw: search on the LOO terms of this many random samples (every sample still enters "
                        "the sums); for N in the millions")
    p.add_argument("--seed", type=int, default=None, help="seed of the random checks; recorded as provenance")
    p.set_defaults(func=run)


def parse_limits(text: str) -> np.ndarray:
    """'lo,hi;lo,hi;...' (6 pairs) -> (6, 2) float."""
    parts = [s for s in text.replace(" ", "").split(";") if s]
    if len(parts) != 6:
        raise InputError(f"expected 6 'lo,hi' pairs separated by ';', got {len(parts)}", field="--limits")
    out = []
    for axis, part in zip(AXES, parts):
        try:
            lo, hi = (float(v) for v in part.split(","))
        except ValueError:
            raise InputError(f"expected 'lo,hi', got {part!r}", field=f"--limits.{axis}") from None
        out.append([lo, hi])
    return np.array(out)


def parse_bandwidth(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"not numbers: {text!r}", field="--bandwidth") from None
    if len(values) not in (1, 6):
        raise InputError(f"give 1 or 6 values, got {len(values)}", field="--bandwidth")
    from ..success.model import check_bandwidth

    return check_bandwidth(values[0] if len(values) == 1 else values)


def _fmt_h(h):
    return "  ".join(f"{a}={v * (1e3 if k < 3 else np.degrees(1)):.4g}{'mm' if k < 3 else 'deg'}"
                     for k, (a, v) in enumerate(zip(AXES, h)))


def run(args) -> int:
    from ..files import sha256_file
    from ..samples import read_samples
    from ..success import SuccessModel
    from ..success.diagnostics import calibration_table, summary
    from ..tasks import check_limits, load_task

    samples = read_samples(args.samples)
    task = None
    limits = None
    if args.task:
        task = load_task(args.task)
        limits = task.limits
    elif args.limits:
        limits = check_limits(parse_limits(args.limits), "--limits")
    elif samples.meta.get("task"):
        try:
            task = load_task(samples.meta["task"])
            limits = task.limits
            print(f"limits of task {task.name!r}, named in the sample file", file=sys.stderr)
        except InputError:
            task = None
    if args.estimator != "nw":
        given = [flag for flag, v in (("--bandwidth", args.bandwidth), ("--neighbors", args.neighbors),
                                      ("--radius", args.radius), ("--loo-subsample", args.loo_subsample))
                 if v is not None]
        if given:
            raise InputError(f"{', '.join(given)}: options of the nw estimator, not of {args.estimator}",
                             field=given[0])
    bandwidth = parse_bandwidth(args.bandwidth) if args.bandwidth else None
    print(f"{len(samples)} samples ({int(samples.y.sum())} successes) from {args.samples}", file=sys.stderr)
    seed = args.seed if args.seed is not None else samples.meta.get("seed")
    provenance = {
        "sample_file": str(args.samples), "sample_sha256": sha256_file(args.samples),
        "task": task.name if task else samples.meta.get("task"), "task_sha256": task.sha256 if task else None,
        # what evaluate compares with the dataset's task file: a changed grasp or limit is a different task
        "task_sampling_sha256": task.sampling_sha256 if task else samples.meta.get("sampling_sha256"),
        "setup": samples.meta.get("setup"),
        "simulator_version": samples.meta.get("setup_version", samples.meta.get("simulator_version")),
        "seed": seed, "design": samples.meta.get("design", "uniform" if samples.meta.get("setup") else None),
    }

    if args.estimator == "boundary":
        return _fit_boundary(args, samples, limits, provenance)

    def progress(it, h, ll):
        print(f"  iteration {it:3d}  LOO log-likelihood {ll:.4f}", file=sys.stderr, flush=True)

    model = SuccessModel(bandwidth=bandwidth, limits=limits, neighbors=args.neighbors or "auto", radius=args.radius,
                         max_iter=100 if args.max_iter is None else args.max_iter, loo_subsample=args.loo_subsample,
                         random_state=args.seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(samples.theta, samples.y, provenance=provenance, callback=progress)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    diag = summary(model)
    model.metadata_["diagnostics"] = diag
    model.save(args.out)
    info = model.fit_info_
    print(f"bandwidth: {_fmt_h(model.bandwidth_)}")
    print(f"bandwidth (SI): {' '.join(f'{v:.6g}' for v in model.bandwidth_)}")
    print(f"LOO log-likelihood: {info['objective']:.4f} ({info['objective'] / len(samples):.4f} per sample); "
          f"{info['n_iter']} iterations, {info['n_eval']} evaluations, {info['time_s']:.2f} s, "
          f"{info['method']} sums")
    print(f"LOO Brier score: {diag['loo_brier']:.4f} (base rate alone: {diag['brier_of_base_rate']:.4f}); "
          f"calibration error {diag['expected_calibration_error']:.4f}")
    print(f"p at the canonical grasp: {diag['p_at_canonical']:.3f} (effective samples {diag['ess_at_canonical']:.1f})")
    if model.cutoff_effect_:
        c = model.cutoff_effect_
        share = c.get("max_dropped_share")
        share = "" if share is None else f", dropped kernel mass at most {share:.2e} of the total"
        print(f"cut-off at scaled distance {c['radius']:.3g}: max |dp| {c['max_abs_dp']:.2e}{share} over "
              f"{c['n_checked']} checked samples (worst-case bound {c['max_bound']:.2e})")
    print(calibration_table(model).to_text())
    print(f"wrote {args.out}")
    return 0


def _fit_boundary(args, samples, limits, provenance) -> int:
    """``--estimator boundary``: fit, save with the same provenance as nw, print what the fit found."""
    from ..success import BoundaryModel
    from ..success.model import _inside_only
    from ..tasks import check_limits

    theta, y = samples.theta, samples.y
    if limits is not None:  # refused as nw refuses them: samples of another task, most likely
        theta, y, _ = _inside_only(theta, y, check_limits(limits), False, str(args.samples))
    kw = {} if args.max_iter is None else {"max_iter": args.max_iter}
    model = BoundaryModel(limits=limits, random_state=0 if args.seed is None else args.seed, **kw)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(theta, y, provenance=provenance)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    p0 = float(model.predict_proba(np.zeros((1, 6)))[0])
    p = model.predict_proba(theta)
    brier = float(np.mean((p - y) ** 2))
    rate = float(np.mean(y))
    model.metadata_["diagnostics"] = {"p_at_canonical": p0, "in_sample_brier": brier,
                                      "brier_of_base_rate": rate * (1 - rate)}
    model.save(args.out)
    info = model.fit_info_
    print(f"boundary model: {model.faces} faces, {model.stars} stars, {info['n_params']} parameters; "
          f"p0 {model.p0_:.4f}")
    print(f"log-likelihood: {info['log_likelihood']:.4f} ({info['log_likelihood'] / len(y):.4f} per sample); "
          f"{info['n_iter']} iterations of the best of {len(info['starts'])} starts, {info['time_s']:.2f} s, "
          f"{'converged' if info['converged'] else 'not converged: ' + info['message']}")
    print(f"in-sample Brier score: {brier:.4f} (base rate alone: {rate * (1 - rate):.4f})")
    print(f"p at the canonical grasp: {p0:.3f}")
    print(f"wrote {args.out}")
    return 0
