"""taskpose.evaluation: pose estimates scored by robotic task success (paper Sec. 4).

- ``metrics``: P(X=1 | θ̂), ADC, ADI, re, te, MSSD, MSPD (one function each)
- results files are read by ``taskpose.results`` (BOP CSV and 4x4-matrix folders; every bad row counted)
- ``matching``: estimates to ground-truth instances, greedily as BOP does
- ``scoring``: per-instance scores; aggregates per method, task and setting
- ``tables``, ``figures``, ``report``: the paper's table and figures, the HTML page
- ``execute``: each estimate's θ̂ run in its task's cell (the executed truth); ``truth``: its files
- ``offaxis``: the task model against attempts at held-out off-axis points (centred draws and
  executed θ̂); ``controlled``: against the controlled per-axis experiments
- ``benchmark``: ``evaluate`` (files in, folder out) and ``benchmark.benchmark`` (estimate first)

>>> from taskpose.evaluation import evaluate            # doctest: +SKIP
>>> evaluate("dataset/", ["gc.csv", "hg.csv"], "out/")  # doctest: +SKIP
"""
from __future__ import annotations

import importlib

__all__ = ["evaluate", "write_report"]


def __getattr__(name):
    # imported on first use: matplotlib and the dataset reader are not needed by the metrics
    if name == "evaluate":
        return importlib.import_module(f"{__name__}.benchmark").evaluate
    if name == "write_report":
        return importlib.import_module(f"{__name__}.report").write_report
    raise AttributeError(name)
