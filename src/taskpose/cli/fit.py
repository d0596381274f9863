"""``taskpose fit SAMPLES.csv -o MODEL.npz``: fit a success model to grasp samples.

``--estimator nw`` (the default) is the paper's Nadaraya-Watson estimate; ``--estimator boundary``
the boundary model (``taskpose.success.boundary``). Both record the same provenance
(``taskpose.success.fitting.fit_sample_file`` fits; this command parses, calls and prints).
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
    from ..success.fitting import NW_ONLY_OPTIONS, fit_sample_file
    from ..tasks import check_limits

    if args.estimator != "nw":  # named as flags here; the library names its parameters
        given = ["--" + name.replace("_", "-") for name in NW_ONLY_OPTIONS if getattr(args, name) is not None]
        if given:
            raise InputError(f"{', '.join(given)}: options of the nw estimator, not of {args.estimator}",
                             field=given[0])
    limits = check_limits(parse_limits(args.limits), "--limits") if args.limits else None
    bandwidth = parse_bandwidth(args.bandwidth) if args.bandwidth else None

    def progress(it, h, ll):
        print(f"  iteration {it:3d}  LOO log-likelihood {ll:.4f}", file=sys.stderr, flush=True)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = fit_sample_file(args.samples, estimator=args.estimator, task=args.task, limits=limits,
                                bandwidth=bandwidth, neighbors=args.neighbors, radius=args.radius,
                                max_iter=args.max_iter, loo_subsample=args.loo_subsample, seed=args.seed,
                                log=lambda text: print(text, file=sys.stderr), callback=progress)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    model.save(args.out)
    if args.estimator == "boundary":
        _print_boundary(model)
    else:
        _print_nw(model)
    print(f"wrote {args.out}")
    return 0


def _print_nw(model) -> None:
    from ..success.diagnostics import calibration_table

    diag = model.metadata_["diagnostics"]
    info = model.fit_info_
    n = model.theta_.shape[0]
    print(f"bandwidth: {_fmt_h(model.bandwidth_)}")
    print(f"bandwidth (SI): {' '.join(f'{v:.6g}' for v in model.bandwidth_)}")
    print(f"LOO log-likelihood: {info['objective']:.4f} ({info['objective'] / n:.4f} per sample); "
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


def _print_boundary(model) -> None:
    diag = model.metadata_["diagnostics"]
    info = model.fit_info_
    n = int(info["n_samples"])
    print(f"boundary model: {model.faces} faces, {model.stars} stars, {info['n_params']} parameters; "
          f"p0 {model.p0_:.4f}")
    print(f"log-likelihood: {info['log_likelihood']:.4f} ({info['log_likelihood'] / n:.4f} per sample); "
          f"{info['n_iter']} iterations of the best of {len(info['starts'])} starts, {info['time_s']:.2f} s, "
          f"{'converged' if info['converged'] else 'not converged: ' + info['message']}")
    print(f"in-sample Brier score: {diag['in_sample_brier']:.4f} (base rate alone: {diag['brier_of_base_rate']:.4f})")
    print(f"p at the canonical grasp: {diag['p_at_canonical']:.3f}")
