"""The paper's Table 2 beside ours (taskpose.evaluation.paper_table) and the -paper variants.

Truth: the published table as transcribed (values read off the paper), scipy's Spearman ρ and
average ranks, and orders built by hand.
"""
import json
import math

import numpy as np
import pytest
from scipy import stats

from taskpose.evaluation import paper_table as pt


def _aggs(values_by_method, task="task1"):
    """Aggregates of the evaluation's shape: avg p = the value in every setting."""
    out = []
    for name, v in values_by_method.items():
        for s in ("single", "multi", "occ", "all"):
            out.append({"method": name, "task": task, "setting": s, "avg_p": v, "share_p90": v / 2,
                        "avg_adc": 0.01, "best25_adc": 0.001})
    return out


def test_the_paper_variant_is_the_method_without_verification_and_refinement():
    assert pt.paper_variant("hg-paper") == ("hg", {"verify": False}, None)
    assert pt.paper_variant("hg") is None and pt.paper_variant("c2f") is None
    with pytest.raises(ValueError, match="paper's six"):
        pt.paper_variant("ppf-paper")


def test_the_published_table_is_the_papers():
    t = pt.paper_table2()
    assert set(t) == {"task1", "task2", "task3", "task4"}
    assert all(set(rows) == set(pt.PAPER_METHODS.values()) for rows in t.values())
    # read off Table 2: HG on task 2 (all 0.28, 15 % with p >= 0.9), GC on task 4 (all 0.64)
    assert t["task2"]["HG"][3] == 0.28 and t["task2"]["HG"][4] == 0.15
    assert t["task4"]["GC"][3] == 0.64
    assert all(len(v) == len(pt.COLUMNS) for rows in t.values() for v in rows.values())


def test_rows_put_published_paper_faithful_and_improved_side_by_side():
    aggs = _aggs({"hg-paper": 0.1, "hg": 0.3, "gc": 0.2, "ppf": 0.9})
    rows = pt.comparison_rows(aggs)
    assert [(r["method"], r["run"]) for r in rows] == [
        ("HG", "published"), ("HG", "as the paper ran it"), ("HG", "improved"), ("GC", "published"), ("GC", "improved")]
    assert rows[0]["values"] == pt.paper_table2()["task1"]["HG"]
    assert rows[1]["values"][:4] == [0.1] * 4 and rows[1]["values"][4] == 0.05
    assert all(r["method"] != "ppf" for r in rows)  # not one of the paper's six


def test_ranking_agreement_correlates_average_ranks_and_lists_the_inversions():
    paper = {"task1": {"GC": [0] * 3 + [0.19, 0, 0, 0], "HG": [0] * 3 + [0.26, 0, 0, 0],
                       "SI": [0] * 3 + [0.0, 0, 0, 0], "ST": [0] * 3 + [0.01, 0, 0, 0],
                       "NNSR": [0] * 3 + [0.0, 0, 0, 0], "RANSAC": [0] * 3 + [0.0, 0, 0, 0]}}
    same = _aggs({"hg-paper": 0.5, "gc-paper": 0.4, "st-paper": 0.2, "si-paper": 0.0, "nnsr-paper": 0.0,
                  "ransac-paper": 0.0})
    a = pt.ranking_agreement(same, paper=paper)[0]
    assert a["by_ours"][:3] == ["HG", "GC", "ST"] and a["inversions"] == []
    assert a["spearman_rho"] == pytest.approx(1.0)
    swapped = _aggs({"hg-paper": 0.3, "gc-paper": 0.4, "st-paper": 0.05, "si-paper": 0.1, "nnsr-paper": 0.0,
                     "ransac-paper": 0.02})
    b = pt.ranking_agreement(swapped, paper=paper)[0]
    order = list(pt.PAPER_METHODS.values())
    by = {"GC": 0.4, "HG": 0.3, "SI": 0.1, "ST": 0.05, "NNSR": 0.0, "RANSAC": 0.02}
    pub = {m: paper["task1"][m][3] for m in order}
    # Spearman's ρ with ties: Pearson's correlation of the average ranks
    rho = np.corrcoef(stats.rankdata([by[m] for m in order]), stats.rankdata([pub[m] for m in order]))[0, 1]
    assert b["spearman_rho"] == pytest.approx(rho)
    # the paper: HG > GC and ST > SI, ours the other way; its ties (SI = NNSR = RANSAC) do not count
    assert sorted(b["inversions"]) == [("HG", "GC"), ("ST", "SI")]


def test_rank_correlation_is_the_textbook_formula_without_ties():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.permutation(6).astype(float), rng.permutation(6).astype(float)
        d = stats.rankdata(-a) - stats.rankdata(-b)
        assert pt._spearman(list(a), list(b)) == pytest.approx(1 - 6 * np.sum(d ** 2) / (6 * (36 - 1)))


def test_a_constant_side_has_no_rank_correlation():
    assert math.isnan(pt._spearman([0.1, 0.1, 0.1], [0.3, 0.2, 0.1]))


def test_benchmark_runs_the_paper_variant_without_verification_or_refinement(tmp_path, monkeypatch):
    from taskpose.evaluation import benchmark as bench

    calls = []

    def fake_run(dataset, method, out_csv, workers=None, refine=None, crop_to_mask=False, params=None, **kw):
        calls.append((method, refine, params))
        raise RuntimeError("stop after the calls")

    import taskpose.estimators as est_pkg

    monkeypatch.setitem(vars(est_pkg), "run_estimation", fake_run)
    with pytest.raises(RuntimeError, match="stop"):
        bench.benchmark(object(), ["hg-paper"], tmp_path, refine="icp", report=False)
    with pytest.raises(RuntimeError, match="stop"):
        bench.benchmark(object(), ["hg"], tmp_path, refine="icp", report=False)
    assert calls == [("hg", None, {"verify": False}), ("hg", "icp", None)]


def test_the_cli_expands_paper_and_refuses_a_variant_of_another_method(tmp_path, capsys):
    from taskpose.cli import main

    assert main(["benchmark", "--dataset", str(tmp_path), "--methods", "ppf-paper", "-o", str(tmp_path / "o")]) == 2
    assert "paper's six" in capsys.readouterr().err


def test_the_report_shows_the_comparison(tmp_path):
    from taskpose.evaluation.report import _paper_comparison

    html = _paper_comparison({"aggregates": _aggs({"hg-paper": 0.1, "hg": 0.3, "gc-paper": 0.2})})
    assert "as the paper ran it" in html and "published" in html and "0.26" in html  # HG's Table 2 value
    assert "Spearman" in html
    assert "--methods paper" in _paper_comparison({"aggregates": _aggs({"ppf": 0.5})})
    json.dumps(pt.comparison_rows(_aggs({"hg": 0.3})))  # plain data
