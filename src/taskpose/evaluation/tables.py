"""The paper's Table comparison1 (Table 2) from aggregates: Markdown, LaTeX, terminal.

Methods are rows; each task has seven columns: the average success
probability in the settings single, multi, occ and all, the share of
images with p >= 0.9, the average ADC and the best-25% ADC (metres), as in
Hietanen et al., Table 2.
"""
from __future__ import annotations

import math

__all__ = ["COLUMNS", "table_cells", "markdown_table", "latex_table", "terminal_table", "format_adc"]

COLUMNS = ("single", "multi", "occ", "all", "%{p>=0.9}", "avg ADC", "best-25% ADC")


def _nan(x):
    return x is None or (isinstance(x, float) and math.isnan(x))


def format_adc(x, latex=False, scientific=False) -> str:
    """ADC in metres the way the paper prints it: 0.08, or 3.83·10⁻³ below 0.01 or when ``scientific``."""
    if _nan(x):
        return "–" if not latex else "--"
    if x == 0 or (x >= 0.01 and not scientific):
        return f"{x:.2f}"
    exp = math.floor(math.log10(abs(x)))
    mant = x / 10 ** exp
    return f"{mant:.2f}$\\cdot10^{{{exp}}}$" if latex else f"{mant:.2f}e{exp}"


def table_cells(summary, tasks=None, methods=None, latex=False):
    """Cells of the table: (tasks, methods, {(method, task): [7 strings]})."""
    by = {(a["method"], a["task"], a["setting"]): a for a in summary}
    tasks = tasks or sorted({a["task"] for a in summary})
    methods = methods or list(dict.fromkeys(a["method"] for a in summary))
    pct = "\\%" if latex else "%"
    cells = {}
    for m in methods:
        for t in tasks:
            row = []
            for s in ("single", "multi", "occ", "all"):
                a = by.get((m, t, s))
                row.append("–" if a is None or _nan(a["avg_p"]) else f"{a['avg_p']:.2f}")
            a = by.get((m, t, "all"))
            row.append("–" if a is None or _nan(a["share_p90"]) else f"{100 * a['share_p90']:.0f}{pct}")
            row.append(format_adc(None if a is None else a["avg_adc"], latex))
            row.append(format_adc(None if a is None else a["best25_adc"], latex, scientific=True))
            if latex:
                row = [c.replace("–", "--") for c in row]
            cells[(m, t)] = row
    return tasks, methods, cells


def markdown_table(summary, task_facts=None, tasks=None, methods=None) -> str:
    """One Markdown table per task (methods as rows, the seven columns of Table 2).

    ``task_facts`` maps task name -> {"part": ..., "gripper": ...} for the headings.
    Method names are written as given; escape them for HTML where needed.
    """
    tasks, methods, cells = table_cells(summary, tasks, methods)
    out = []
    for t in tasks:
        facts = (task_facts or {}).get(t, {})
        extra = "; ".join(f"{k}: {facts[k]}" for k in ("part", "gripper") if facts.get(k))
        out.append(f"### {_md_escape(t)}" + (f" ({_md_escape(extra)})" if extra else ""))
        out.append("")
        out.append("| Method | " + " | ".join(COLUMNS) + " |")
        out.append("|---|" + "---:|" * len(COLUMNS))
        for m in methods:
            out.append(f"| {_md_escape(m)} | " + " | ".join(cells[(m, t)]) + " |")
        out.append("")
    return "\n".join(out)


def _md_escape(text) -> str:
    return str(text).replace("|", "\\|")


def _tex_escape(text) -> str:
    rep = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
           "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
    return "".join(rep.get(c, c) for c in str(text))


def latex_table(summary, task_facts=None, tasks=None, methods=None, per_block=2) -> str:
    """The paper's LaTeX layout: tasks side by side, ``per_block`` per block (booktabs)."""
    tasks, methods, cells = table_cells(summary, tasks, methods, latex=True)
    blocks = [tasks[i:i + per_block] for i in range(0, len(tasks), per_block)] or [[]]
    ncol = 7 * max(len(b) for b in blocks)
    lines = ["\\begin{tabular}{l" + " rrrrrrr" * (ncol // 7) + "}"]
    for block in blocks:
        lines.append("\\toprule")
        lines.append(" & " + " & ".join(f"\\multicolumn{{7}}{{c}}{{Task: \\emph{{{_tex_escape(t)}}}}}"
                                        for t in block) + " \\\\")
        facts = [(task_facts or {}).get(t, {}) for t in block]
        if any(f.get("part") for f in facts):
            lines.append(" & " + " & ".join(
                f"\\multicolumn{{7}}{{c}}{{Part: \\emph{{{_tex_escape(f.get('part', ''))}}}; "
                f"Gripper: \\emph{{{_tex_escape(f.get('gripper', ''))}}}}}" for f in facts) + " \\\\")
        rules = "".join(f"\\cmidrule(r){{{2 + 7 * i}-{8 + 7 * i}}}" for i in range(len(block)))
        lines.append(rules)
        lines.append("\\multirow{2}{*}{Method} & " + " & ".join(
            "\\multicolumn{4}{c}{Average success probability} & \\multicolumn{1}{c}{$\\%\\{p\\ge0.9\\}$} & "
            "\\multicolumn{2}{c}{Avg. ADC}" for _ in block) + " \\\\")
        lines.append(" & " + " & ".join("single & multi & occ & all & all & all & best-25\\%" for _ in block)
                     + " \\\\")
        lines.append("\\midrule")
        for m in methods:
            lines.append(_tex_escape(m) + " & " + " & ".join(" & ".join(cells[(m, t)]) for t in block) + " \\\\")
        lines.append("\\bottomrule")
    lines.append("\\end{tabular}")
    return "\n".join(lines) + "\n"


def terminal_table(summary, task_facts=None, tasks=None, methods=None) -> str:
    """A plain aligned text table, one block per task, for the terminal."""
    tasks, methods, cells = table_cells(summary, tasks, methods)
    out = []
    for t in tasks:
        facts = (task_facts or {}).get(t, {})
        title = t + (f"  ({facts['part']})" if facts.get("part") else "")
        head = ["method"] + list(COLUMNS)
        body = [[m] + cells[(m, t)] for m in methods]
        widths = [max(len(r[i]) for r in [head] + body) for i in range(len(head))]
        fmt = lambda r: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in  # noqa: E731
                                  enumerate(zip(r, widths)))
        out += [title, fmt(head), "-" * len(fmt(head))] + [fmt(r) for r in body] + [""]
    return "\n".join(out)
