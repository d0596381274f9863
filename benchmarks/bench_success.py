"""Benchmark of the success model's kernels and fit (issue: Foundation, Benchmark section).

Every figure is printed with its ratio against a baseline measured in the same
run: a plain NumPy implementation of the same wrapped LOO objective, and
statsmodels' KernelReg cv_ls for the bandwidth search. Samples are uniform
within Table 1's Task 3 limits, outcomes from the built-in synthetic success
function. The machine is shared: the load average is printed with the figures.

    python benchmarks/bench_success.py [--quick] [--run-1e6]

The N = 1,000,000 fit takes longer than 10 minutes on this machine, so it
runs only with --run-1e6.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.success import SuccessModel, kernel
from taskpose.success.synthetic import sample_synthetic
from taskpose.tasks import load_task

PI = np.pi


def numpy_loo(theta, y, h, rows, copies=1, chunk=256):
    """Plain NumPy LOO log-likelihood: eq. G6D with ±``copies`` 2π copies per rotation."""
    ll = 0.0
    for s in range(0, len(rows), chunk):
        r = rows[s:s + chunk]
        d = theta[None, :, :] - theta[r, None, :]
        w = np.exp(-0.5 * np.sum((d[..., :3] / h[:3]) ** 2, axis=-1))
        for k in range(3, 6):
            w *= sum(np.exp(-0.5 * ((d[..., k] + 2 * PI * j) / h[k]) ** 2) for j in range(-copies, copies + 1))
        w[np.arange(len(r)), r] = 0.0
        p = np.clip((w * y).sum(1) / w.sum(1), 1e-12, 1 - 1e-12)
        ll += np.sum(np.where(y[r] == 1, np.log(p), np.log1p(-p)))
    return ll


def numpy_predict(query, theta, y, h, copies=1, chunk=256):
    out = np.empty(len(query))
    for s in range(0, len(query), chunk):
        d = theta[None, :, :] - query[s:s + chunk, None, :]
        w = np.exp(-0.5 * np.sum((d[..., :3] / h[:3]) ** 2, axis=-1))
        for k in range(3, 6):
            w *= sum(np.exp(-0.5 * ((d[..., k] + 2 * PI * j) / h[k]) ** 2) for j in range(-copies, copies + 1))
        out[s:s + chunk] = (w * y).sum(1) / w.sum(1)
    return out


CPU = {}


def timed(fn, repeat=1):
    """Best wall time of ``repeat`` runs; the CPU time of that run goes to CPU['last']."""
    best = np.inf
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        result = fn()
        wall = time.perf_counter() - t
        if wall < best:
            best, CPU["last"] = wall, time.process_time() - c
    return best, result


def cpu_note(wall):
    """CPU seconds of the last timed run, and the wall time two idle cores would need."""
    c = CPU["last"]
    return f"(cpu {c:.3f} s: {c / 2:.3f} s on 2 idle cores)"


def load():
    return "load average %.1f %.1f %.1f" % os.getloadavg()


def data(n, seed=0, full_circle=False):
    s = sample_synthetic("task3", n, rng=seed)
    theta = s.theta.copy()
    if full_circle:   # rotations all round the circle: the seam and its copies matter
        theta[:, 3:] = np.random.default_rng(seed + 1).uniform(-PI, PI, (n, 3))
    order = np.argsort(1 - s.y, kind="stable")
    return theta[order], s.y[order].astype(float), int(s.y.sum())


def bench_loo(n, full_circle, numpy_rows):
    lim = load_task("task3").limits
    theta, y, npos = data(n, full_circle=full_circle)
    h = (lim[:, 1] - lim[:, 0]) * 0.1
    if full_circle:
        h[3:] = [0.4, 0.6, 1.0]
    kernel.loo_sums(theta[:50], 25, h)          # compile / load the cache
    reps = 5 if n <= 5000 else 1
    t_ours, (sums, modes) = timed(lambda: kernel.loo_sums(theta, npos, h), reps)
    note = cpu_note(t_ours)
    idle_rate = n * (n - 1) / (CPU["last"] / 2) / 1e9
    rows = np.linspace(0, n - 1, min(numpy_rows, n)).astype(int)
    t_np = timed(lambda: numpy_loo(theta, y, h, rows))[0] * n / len(rows)
    pairs = n * (n - 1)
    names = {kernel.PLAIN: "plain", kernel.WRAP: "wrap", kernel.FOURIER: "fourier", kernel.CONST: "const"}
    form = "/".join(names[m] for m in modes[3:])
    if any(m != kernel.PLAIN and m != kernel.CONST for m in modes):
        form += ", kernel form %d" % kernel._wrapped_args(theta[:2], h, modes)[-1]
    print(f"LOO objective N={n:>6} {'full-circle' if full_circle else 'Table 1   '} rotations [{form}]: "
          f"{t_ours:.4f} s/eval, {pairs / t_ours / 1e9:.3f} G pairs/s {note} = {idle_rate:.2f} G pairs/s idle | NumPy (±1 copy"
          f"{', extrapolated from %d rows' % len(rows) if len(rows) < n else ''}) {t_np:.3f} s "
          f"-> {t_np / t_ours:.0f}x")
    return pairs / t_ours


def vector_width():
    import numba
    return 512 if "-prefer-256-bit" in (numba.config.CPU_FEATURES or "") else 256


def bench_vector_width(rates):
    """The same LOO runs in a child process that keeps LLVM's 256-bit default (taskpose.runtime)."""
    env = dict(os.environ, TASKPOSE_VECTOR_WIDTH="256")
    env.pop("NUMBA_CPU_FEATURES", None)
    out = subprocess.run([sys.executable, __file__, "--loo-only"], env=env, capture_output=True, text=True,
                         check=True).stdout
    for line in out.splitlines():
        if line.startswith("RATE "):
            _, n, full, rate = line.split()
            mine = rates.get((int(n), full == "1"))
            if mine:
                print(f"  256-bit vectors (LLVM default), N={n} {'full-circle' if full == '1' else 'Table 1'}: "
                      f"{float(rate) / 1e9:.3f} G pairs/s -> full width {mine / float(rate):.2f}x")


def bench_fit_3300():
    lim = load_task("task3").limits
    s = sample_synthetic("task3", 3300, rng=1)
    SuccessModel(bandwidth=(lim[:, 1] - lim[:, 0]) * 0.1, limits=lim).fit(s.theta[:100], s.y[:100])   # warm
    t, model = timed(lambda: SuccessModel(limits=lim, neighbors="exact").fit(s.theta, s.y))
    info = model.fit_info_
    print(f"full bandwidth fit N=3300: {t:.2f} s {cpu_note(t)} ({info['n_iter']} iterations, {info['n_eval']} evaluations, "
          f"LOO log-lik {info['objective']:.2f}) [goal < 2 s]")
    return t, model


STATSMODELS_SNIPPET = """
import numpy as np, time, warnings
warnings.simplefilter('ignore')
from statsmodels.nonparametric.kernel_regression import KernelReg
from taskpose.success.synthetic import sample_synthetic
s = sample_synthetic('task3', {n}, rng=1)
t = time.perf_counter()
kr = KernelReg(s.y.astype(float), s.theta, var_type='cccccc', reg_type='lc', bw='cv_ls')
print(time.perf_counter() - t)
"""


def bench_statsmodels(n=400, timeout=600.0):
    from statsmodels.nonparametric.kernel_regression import KernelReg

    lim = load_task("task3").limits
    s = sample_synthetic("task3", n, rng=1)
    t_ours, _ = timed(lambda: SuccessModel(limits=lim, neighbors="exact").fit(s.theta, s.y))
    kr = KernelReg(s.y.astype(float), s.theta, var_type="cccccc", reg_type="lc",
                   bw=(lim[:, 1] - lim[:, 0]) * 0.1)
    t_one = timed(lambda: kr.cv_loo(kr.bw, kr.est[kr.reg_type]))[0]
    try:
        res = subprocess.run([sys.executable, "-c", STATSMODELS_SNIPPET.format(n=n)], capture_output=True,
                             text=True, timeout=timeout)
        t_sm = float(res.stdout.strip().splitlines()[-1])
        how = "full run"
    except (subprocess.TimeoutExpired, ValueError, IndexError):
        t_sm = t_one * 1000           # fmin's default evaluation budget in KernelReg's cv_ls
        how = f"timed out after {timeout:.0f} s; one cv_loo evaluation {t_one:.3f} s x 1000 evaluations"
    print(f"statsmodels KernelReg cv_ls N={n}: {t_sm:.1f} s ({how}) | ours {t_ours:.3f} s -> {t_sm / t_ours:.0f}x")


def bench_predict(model):
    lim = load_task("task3").limits
    rng = np.random.default_rng(5)
    q = rng.uniform(lim[:, 0], lim[:, 1], (100_000, 6))
    model.predict_proba(q[:10])
    t, _ = timed(lambda: model.predict_proba(q), 3)
    theta, y = model.theta_, model.y_.astype(float)
    note = cpu_note(t)
    t_np = timed(lambda: numpy_predict(q[:2000], theta, y, model.bandwidth_))[0] * 50
    print(f"predict_proba 100,000 poses vs N=3300: {t:.3f} s {note} [goal < 0.5 s] | NumPy (extrapolated from 2000) "
          f"{t_np:.2f} s -> {t_np / t:.0f}x")


def bench_large(n):
    """The whole fit at N samples on the cut-off sums (all N LOO terms), and the cut-off's measured effect."""
    lim = load_task("task3").limits
    s = sample_synthetic("task3", n, rng=2)
    t = time.perf_counter()
    c = time.process_time()
    model = SuccessModel(limits=lim, neighbors="local", random_state=0).fit(s.theta, s.y)
    t = time.perf_counter() - t
    c = time.process_time() - c
    info, eff = model.fit_info_, model.cutoff_effect_
    warm = info.get("warm_start") or {}
    rule = (warm.get("one_se") or {}).get("smoothed")
    goal = "2 min" if n <= 100_000 else "30 min"
    print(f"fit N={n} (all LOO terms, cut-off sums): {t:.1f} s (cpu {c:.0f} s: {c / 2:.0f} s on 2 idle cores) "
          f"[goal < {goal}]; {info['n_iter']} iterations, {info['n_eval']} evaluations at full N, warm start from "
          f"{warm.get('n')} samples in {warm.get('time_s', 0):.1f} s (smoothed there: {rule}); "
          f"bandwidth / range {np.round(model.bandwidth_ / (lim[:, 1] - lim[:, 0]), 3).tolist()}")
    print(f"  cut-off radius {eff['radius']:.3f} (budget {eff['budget']} of kernel mass): over {eff['n_checked']} "
          f"samples vs exact sums, max |dp| {eff['max_abs_dp']:.1e} (mean {eff['mean_abs_dp']:.1e}), dropped share "
          f"max {eff['max_dropped_share']:.1e} (mean {eff['mean_dropped_share']:.1e}), mean "
          f"{eff['mean_neighbours']:.0f} neighbours; {load()}")
    return model


def main():
    sys.stdout.reconfigure(line_buffering=True)
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip N >= 100,000 and the statsmodels run")
    ap.add_argument("--run-1e6", action="store_true", help="also run the N=1,000,000 fit (about 15-30 min)")
    ap.add_argument("--no-statsmodels", action="store_true", help="skip the statsmodels cv_ls run")
    ap.add_argument("--loo-only", action="store_true", help=argparse.SUPPRESS)   # the 256-bit child run
    args = ap.parse_args()
    import numba

    if args.loo_only:
        for full in (False, True):
            print(f"RATE 3300 {int(full)} {bench_loo(3300, full, 50)}")
        return
    print(f"taskpose success benchmark; numba threads {numba.get_num_threads()}; "
          f"{vector_width()}-bit vectors; {load()}")
    rates = {}
    for n, rows in ((3300, 3300), (30000, 600)):
        rates[n, False] = bench_loo(n, False, rows)
        rates[n, True] = bench_loo(n, True, min(rows, 600))
    if vector_width() == 512:
        bench_vector_width(rates)
    _, model = bench_fit_3300()
    bench_predict(model)
    if not args.quick:
        if not args.no_statsmodels:
            bench_statsmodels()
        bench_large(100_000)
        if args.run_1e6:
            bench_large(1_000_000)
    print(load())


if __name__ == "__main__":
    main()
