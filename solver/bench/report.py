"""The bench's outputs: Markdown tables, the raw JSON, and PNG plots (matplotlib, headless).

A suite's report (see :func:`cstr.solver.bench.exact_suite.run`) holds
``columns`` and ``rows`` whose cells are text, numbers, published thesis
figures ``(mean, spread)``, time summaries (dicts with ``median``, ``p25``,
``p75``, ``n``) or None ("–").
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cstr.solver.bench.peers import missing

__all__ = ["format_cell", "markdown_table", "write_markdown", "write_json", "write_plots"]


def _number(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 100:
        return f"{v:.0f}"
    if a >= 1:
        return f"{v:.2f}"
    if a >= 1e-3:
        return f"{v:.3f}"
    return f"{v:.1e}"


def format_cell(value: Any) -> str:
    """The Markdown text of one cell."""
    if value is None:
        return "–"
    if isinstance(value, Mapping) and "median" in value:
        if value.get("median") is None:
            return "–"
        return f"{_number(value['median'])} ({_number(value['p25'])}–{_number(value['p75'])})"
    if isinstance(value, tuple) and len(value) == 2:
        return f"{value[0]:g} ± {value[1]:g}"  # a published figure, as the thesis prints it
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return _number(value)
    return str(value)


def markdown_table(columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown table of ``rows`` (dicts keyed by ``columns``)."""
    lines = ["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(format_cell(row.get(c)) for c in columns) + " |")
    return "\n".join(lines)


def _machine_lines(machine: Mapping[str, Any]) -> list[str]:
    versions = ", ".join(f"{k} {v}" for k, v in machine["versions"].items() if v)
    return [
        f"- CPU: {machine['cpu']}; nproc {machine['nproc']} (os.cpu_count {machine['cpu_count']}); "
        f"load average at the start {machine['load_average']}",
        f"- Python {machine['python']} on {machine['platform']}",
        f"- Versions: {versions}",
    ]


def write_markdown(
    path: str | Path, reports: Sequence[Mapping[str, Any]], meta: Mapping[str, Any]
) -> Path:
    """Write ``report.md``: the run's settings and machine, then one section per suite.

    Args:
        path: the file to write.
        reports: the suites' reports, in run order.
        meta: ``seed``, ``samples`` (suite -> count), ``seconds`` (suite -> wall time),
            ``machine`` (:func:`cstr.solver.bench.machine.machine_info`), ``plots`` (names),
            ``skipped`` (lines), and optionally ``notes`` (lines about the run, e.g. how a
            report was joined from separate runs).
    """
    from cstr.solver.bench.thesis import THESIS_MACHINE, THESIS_SAMPLES

    out = ["# cstr bench", ""]
    out.append(
        "Figures are from a shared 2-core machine (other processes ran beside the bench), so "
        "absolute times are noisy; solvers of one table took turns on the same inputs in the "
        "same run, so their ratios are the comparison. The thesis' columns are its published "
        f"figures ({THESIS_SAMPLES} iterations each, {THESIS_MACHINE})."
    )
    out.append("")
    out += _machine_lines(meta["machine"])
    out.append(
        f"- Seed {meta['seed']}; samples per suite: "
        + ", ".join(f"{k} {v}" for k, v in meta["samples"].items())
    )
    if meta.get("solve_max_time") is not None:
        out.append(
            f"- Each NLopt run of a joint-space solve was limited to {meta['solve_max_time']:g} s "
            "(the tasks' own max-time otherwise)"
        )
    if meta.get("jobs", 1) > 1:
        out.append(
            f"- Suites ran in {meta['jobs']} processes side by side (the environment and "
            "convergence suites split by scenario)"
        )
    limit = meta.get("max_seconds")
    if isinstance(limit, dict) and limit:
        out.append(
            "- Sampling of a scenario stopped after "
            + ", ".join(f"{seconds:g} s ({suite})" for suite, seconds in limit.items())
            + " (the row's n gives the samples run)"
        )
    elif limit is not None and not isinstance(limit, dict):
        out.append(
            f"- Sampling of a scenario stopped after {limit:g} s "
            "(the row's n gives the samples run)"
        )
    out.append(
        "- Wall time per suite: " + ", ".join(f"{k} {v:.0f} s" for k, v in meta["seconds"].items())
    )
    for line in meta.get("notes", []):
        out.append(f"- {line}")
    for line in meta.get("skipped", []):
        out.append(f"- skipped: {line}")
    out.append("")
    for report in reports:
        out.append(f"## {report['table']}: {report['title']} (`{report['suite']}`)")
        out.append("")
        if report["rows"]:
            out.append(markdown_table(report["columns"], report["rows"]))
        else:
            out.append("(no rows)")
        out.append("")
        for line in report.get("skipped", []):
            out.append(f"- skipped: {line}")
        for line in report.get("notes", []):
            out.append(f"- {line}")
        for name in report.get("plots", []):
            out.append(f"- ![{name}]({name})")
        out.append("")
    p = Path(path)
    p.write_text("\n".join(out))
    return p


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    return value


def write_json(
    path: str | Path, reports: Sequence[Mapping[str, Any]], meta: Mapping[str, Any]
) -> Path:
    """Write ``report.json``: ``meta`` and every suite's report with its raw figures."""
    p = Path(path)
    p.write_text(json.dumps(_jsonable({"meta": meta, "suites": list(reports)}), indent=1))
    return p


def _series(report: Mapping[str, Any]) -> dict[str, dict[str, list[float]]]:
    """Scenario -> solver -> per-sample times (ms) of a suite's raw figures."""
    out: dict[str, dict[str, list[float]]] = {}
    for scenario, entry in report.get("raw", {}).items():
        solvers = entry.get("solvers", entry) if isinstance(entry, Mapping) else {}
        for solver, data in solvers.items():
            if isinstance(data, Mapping) and data.get("times_ms"):
                out.setdefault(scenario, {})[solver] = list(data["times_ms"])
    return out


def write_plots(folder: str | Path, reports: Sequence[Mapping[str, Any]]) -> tuple[list, list]:
    """PNG plots of the suites that have them (matplotlib, Agg backend).

    - ``<suite>_runtimes.png`` for ``exact``, ``environment``, ``frameworks``:
      per scenario, the runtime of every sample (like thesis Fig. 4.22), one
      series per solver, log scale; collision-active samples of the environment
      suite marked;
    - ``convergence.png``: Table 4.7's convergence bars, ours beside the thesis'.

    Returns:
        ``(files written, skip lines)``; each report gets ``plots`` (its files).
    """
    why = missing("matplotlib")
    if why:
        return [], [f"{why} (no plots)"]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    written = []
    for report in reports:
        report.setdefault("plots", [])
        name = report["suite"]
        if name in ("exact", "environment", "frameworks"):
            series = _series(report)
            if not series:
                continue
            n = len(series)
            cols = min(3, n)
            rows = math.ceil(n / cols)
            fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.2 * rows), squeeze=False)
            for ax, (scenario, solvers) in zip(axes.flat, series.items(), strict=False):
                for solver, times in solvers.items():
                    ax.plot(range(len(times)), times, ".", ms=3, label=solver, alpha=0.7)
                raw = report["raw"][scenario]
                if name == "environment" and raw.get("collision"):
                    data = raw["solvers"]["SLSQP"]
                    hit = [
                        (i, t)
                        for i, (t, s) in enumerate(
                            zip(data["times_ms"], data["collision_slack_m"], strict=True)
                        )
                        if s is not None and s <= 1e-3
                    ]
                    if hit:
                        xs, ys = zip(*hit, strict=True)
                        ax.plot(
                            xs, ys, "o", mfc="none", mec="k", ms=6, label="SLSQP, collision active"
                        )
                title = f"{scenario} constraint(s)" if name == "frameworks" else scenario
                ax.set_title(title, fontsize=9)
                ax.set_yscale("log")
                ax.set_xlabel("sample")
                ax.set_ylabel("runtime (ms)")
                ax.legend(fontsize=6)
            for ax in list(axes.flat)[n:]:
                ax.set_visible(False)
            fig.suptitle(f"{report['table']}: runtime per sample")
            fig.tight_layout()
            file = f"{name}_runtimes.png"
            fig.savefig(folder / file, dpi=90)
            plt.close(fig)
            report["plots"].append(file)
            written.append(file)
        elif name == "convergence" and report["rows"]:
            rows = report["rows"]
            labels = [f"{r['scenario']}\n{r['framework']}" for r in rows]
            ours = [r["convergence (%)"] for r in rows]
            thesis = [r["thesis convergence (%)"] or 0.0 for r in rows]
            fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(rows)), 4))
            x = range(len(rows))
            ax.bar([i - 0.2 for i in x], ours, 0.4, label="ours")
            ax.bar([i + 0.2 for i in x], thesis, 0.4, label="thesis")
            ax.set_xticks(list(x), labels, fontsize=7, rotation=30, ha="right")
            ax.set_ylabel("convergence (%)")
            ax.set_ylim(0, 105)
            ax.legend()
            ax.set_title("Table 4.7: convergence from random start configurations")
            fig.tight_layout()
            file = "convergence.png"
            fig.savefig(folder / file, dpi=90)
            plt.close(fig)
            report["plots"].append(file)
            written.append(file)
    return written, []
