"""The paper's table layout, and the figures' files."""
import json
from importlib import resources

import numpy as np
import pytest

from _evaluation_fakes import LIMITS, AnalyticP, make_task
from taskpose.evaluation import figures, tables


def paper_summary():
    """The paper's Table 2 numbers as aggregates."""
    doc = json.loads((resources.files("taskpose") / "data" / "paper_tables.json").read_text())
    out = []
    for task, methods in doc["paper_results_table2"].items():
        if task == "note":
            continue
        for method, v in methods.items():
            for s, p in zip(("single", "multi", "occ"), v[:3]):
                out.append({"method": method, "task": task, "setting": s, "avg_p": p, "share_p90": np.nan,
                            "avg_adc": np.nan, "best25_adc": np.nan})
            out.append({"method": method, "task": task, "setting": "all", "avg_p": v[3], "share_p90": v[4],
                        "avg_adc": v[5], "best25_adc": v[6]})
    return out


def test_paper_table_reproduces_the_printed_cells():
    summ = paper_summary()
    _, methods, cells = tables.table_cells(summ)
    assert methods == ["GC", "HG", "SI", "ST", "NNSR", "RANSAC"]
    # as printed in the paper: GC, Task 1: 0.24 0.18 0.12 0.19 12% 0.08 3.83·10^-3
    assert cells[("GC", "task1")] == ["0.24", "0.18", "0.12", "0.19", "12%", "0.08", "3.83e-3"]
    assert cells[("RANSAC", "task4")] == ["0.00", "0.04", "0.00", "0.01", "1%", "0.51", "1.05e-1"]
    _, _, tex = tables.table_cells(summ, latex=True)
    assert tex[("HG", "task2")][-1] == "5.19$\\cdot10^{-3}$" and tex[("HG", "task2")][4] == "15\\%"


def test_markdown_latex_terminal_layouts():
    summ = paper_summary()
    md = tables.markdown_table(summ, {"task1": {"part": "motor cap 1", "gripper": "Schunk"}})
    assert md.count("| Method |") == 4 and "### task1 (part: motor cap 1; gripper: Schunk)" in md
    assert "| GC | 0.24 | 0.18 | 0.12 | 0.19 | 12% | 0.08 | 3.83e-3 |" in md
    tex = tables.latex_table(summ)
    assert tex.count("\\toprule") == 2 and tex.count("\\multicolumn{7}{c}{Task:") == 4
    body = [l for l in tex.splitlines() if l.startswith("GC &")]
    assert len(body) == 2 and body[0].count("&") == 14
    txt = tables.terminal_table(summ)
    assert txt.count("method") == 4 and "RANSAC" in txt


def test_names_are_escaped_in_markdown_and_latex():
    summ = [{"method": "a|b_c&%", "task": "t_1", "setting": "all", "avg_p": 0.5, "share_p90": 0.1,
             "avg_adc": 0.004, "best25_adc": float("nan")}]
    assert "a\\|b_c&%" in tables.markdown_table(summ)
    tex = tables.latex_table(summ)
    assert "a|b\\_c\\&\\%" in tex and "t\\_1" in tex and " -- " in tex


def test_format_adc():
    assert tables.format_adc(0.08) == "0.08"
    assert tables.format_adc(0.00383) == "3.83e-3"
    assert tables.format_adc(0.105, scientific=True) == "1.05e-1"
    assert tables.format_adc(float("nan")) == "–"


def test_figures_are_written(tmp_path):
    task = make_task()
    model = AnalyticP(LIMITS)
    pts = np.random.default_rng(0).uniform(-0.03, 0.03, (200, 3))
    curves = figures.controlled_curves(task, model, pts, n=21)
    assert set(curves) == set(figures.AXES)
    v, p, adc = curves["tx"]
    assert adc[np.argmin(np.abs(v))] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(adc, np.abs(v), rtol=1e-9)  # a pure translation moves every point by |v|
    ctl = tmp_path / "controlled.csv"
    ctl.write_text("# a controlled experiment\naxis,value,successes,trials\ntx,0.0,9,10\ntx,0.004,3,10\n"
                   "rz,-0.1,0,10\n")
    read = figures.read_controlled(ctl)
    assert np.allclose(read["tx"][1], [0.9, 0.3]) and np.allclose(read["rz"][2], [10])
    written = figures.fig_model_slices(model, task, tmp_path / "slices", controlled=ctl)
    written += figures.fig_controlled_adc_vs_gp({"task1": curves}, tmp_path / "ctl")
    written += figures.fig_succ_adc_xyplot({"task1": [("controlled", adc, p), ("m", [0.001], [0.5])]},
                                           tmp_path / "xy")
    rows = [{"method": "m", "task": "task1", "status": "ok", "adc_m": a, "p": q} for a, q in zip(adc, p)]
    written += figures.fig_adc_vs_gp(rows, "task1", tmp_path / "adc")
    assert sorted(w.suffix for w in written) == [".pdf"] * 4 + [".png"] * 4
    for w in written:
        head = w.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if w.suffix == ".png" else head.startswith(b"%PDF")


def test_read_controlled_rejects_bad_files(tmp_path):
    from taskpose.errors import InputError

    bad = tmp_path / "c.csv"
    bad.write_text("axis,value,rate\nqx,0,1\n")
    with pytest.raises(InputError, match="row 2.*unknown axis"):
        figures.read_controlled(bad)
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="axis and value"):
        figures.read_controlled(bad)
