"""`ringmpc report DIR`: the paper's Tables 2-4 and Figures 1-3 from a sweep folder, and
``report.json``: each cell of Tables 2-3 beside the paper's, within its 1 sigma or not.

Reads ``DIR/runs.csv`` (or, for a sweep that was stopped before writing it, the complete run
folders listed by ``DIR/sweep.json``) and writes ``DIR/report/``. Cells with no runs (a partial
sweep) show "-". Each cell is the mean and sample standard deviation (ddof = 1, MATLAB's
``std``) over the sweep's scenarios. A sweep over a Walker shell (``sweep --scenario`` with a
``[shell]``) also gets each plane's error, input and delta-v, in tables.md and in report.json's
``shell``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ringmpc.agents.kinds import CONTROLLERS, PAPER_CONTROLLERS
from ringmpc.agents.neighbors import wrap_angle
from ringmpc.messages.typed import from_jsonable
from ringmpc.orchestrator.experiments.paper_tables import PAPER, TABLE_METRICS
from ringmpc.orchestrator.experiments.sweep import (
    RUNS_CSV,
    SWEEP_FILE,
    SweepParams,
    collect_rows,
    expand_grid,
)
from ringmpc.orchestrator.sim.results import read_traces

REPORT_DIR = "report"
LABELS = {"centmpc": "CentMPC", "fd-mpc": "FD-MPC", "dmpc-is": "DMPC-IS", "dmpc-coop": "DMPC-coop"}
COLORS = {
    "centmpc": "tab:blue",
    "fd-mpc": "tab:orange",
    "dmpc-is": "tab:green",
    "dmpc-coop": "tab:red",
}


PLUGIN_COLORS = ("tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def shown(controllers) -> list[str]:
    """The paper's three always (a missing one says so), and any other that ran: the other
    built-in, then the plugins' in name order."""
    ran = set(controllers)
    built_in = [c for c in CONTROLLERS if c in PAPER_CONTROLLERS or c in ran]
    return built_in + sorted(ran - set(CONTROLLERS))


def label(c: str) -> str:
    return LABELS.get(c, c)  # a plugin's: its name


def color(c: str, others: list[str]) -> str:
    """A built-in's own colour; a plugin's by its place among ``others`` that ran."""
    if c in COLORS:
        return COLORS[c]
    plugins = sorted(set(others) - set(COLORS))
    return PLUGIN_COLORS[plugins.index(c) % len(PLUGIN_COLORS)]


def _ran(rows: list[dict]) -> set[str]:
    return {r["controller"] for r in rows}


STEPS_PER_ORBIT = 16  # T_orbit / Ts = 5677 s / 355 s
FIG1_SATELLITES = 6
DPI = 90
INT_COLUMNS = ("scenario", "seed", "neighbors")
TEXT_COLUMNS = ("controller", "deorbited", "run_folder")


class ReportError(ValueError):
    """Nothing to report from this folder; ``str()`` is the one-line message."""


# Loading -------------------------------------------------------------------------------


def _typed(row: dict) -> dict:
    out = {}
    for key, value in row.items():
        if key in INT_COLUMNS:
            out[key] = int(value)
        elif key in TEXT_COLUMNS:
            out[key] = value
        else:
            out[key] = float(value)
    return out


def load_rows(sweep_dir: Path) -> list[dict]:
    """runs.csv rows with numbers parsed; rebuilt from the run folders if runs.csv is absent."""
    sweep_dir = Path(sweep_dir)
    path = sweep_dir / RUNS_CSV
    if path.exists():
        with open(path, newline="") as fh:
            return [_typed(row) for row in csv.DictReader(fh)]
    params = load_params(sweep_dir)
    if params is None:
        raise ReportError(f"DIR: {sweep_dir} holds neither {RUNS_CSV} nor {SWEEP_FILE}")
    return collect_rows(sweep_dir, expand_grid(params))


def load_params(sweep_dir: Path) -> SweepParams | None:
    """The sweep's parameters from sweep.json, or None if absent or unreadable."""
    try:
        data = json.loads((Path(sweep_dir) / SWEEP_FILE).read_text())
        return from_jsonable(SweepParams, data, SWEEP_FILE)
    except (OSError, ValueError):  # ConfigError included
        return None


# Tables --------------------------------------------------------------------------------


def cell_stats(
    rows: list[dict], metric: str, key: str = "neighbors"
) -> dict[tuple[int, str], tuple[float, float, int]]:
    """(row[key], controller) -> (mean, sample std or nan, number of scenarios); the key is
    p for Tables 2-3, the plane for a shell's per-plane tables."""
    groups: dict[tuple[int, str], list[float]] = {}
    for row in rows:
        groups.setdefault((row[key], row["controller"]), []).append(row[metric])
    return {key: _mean_std(values) for key, values in groups.items()}


def _mean_std(values: list[float]) -> tuple[float, float, int]:
    a = np.asarray(values, dtype=float)
    std = float(np.std(a, ddof=1)) if a.size > 1 else float("nan")
    return float(np.mean(a)), std, int(a.size)


def format_number(x: float) -> str:
    """Three decimals like the paper's tables; three significant digits below 0.01."""
    if np.isnan(x):
        return "-"
    return f"{x:.3f}" if x == 0 or abs(x) >= 0.01 else f"{x:.2e}"


def format_cell(stats: tuple[float, float, int] | None, full: int) -> str:
    if stats is None:
        return "-"
    mean, std, n = stats
    text = f"μ = {format_number(mean)}, σ = {format_number(std)}"
    return text if n == full else f"{text} (n = {n})"


def neighbor_rows(rows: list[dict], params: SweepParams | None) -> list[int]:
    if params is not None:
        return sorted(params.neighbors)
    return sorted({row["neighbors"] for row in rows})


def metric_table(
    rows: list[dict], metric: str, ps: list[int], full: int, key: str = "neighbors"
) -> list[str]:
    """One line per value of ``key`` (p, or a shell's plane), one column per controller."""
    stats, columns = cell_stats(rows, metric, key), shown(_ran(rows))
    header = "\\|N\\|" if key == "neighbors" else key
    lines = [f"| {header} | " + " | ".join(label(c) for c in columns) + " |"]
    lines.append("|---|" + "---|" * len(columns))
    for p in ps:
        cells = [format_cell(stats.get((p, c)), full) for c in columns]
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return lines


def time_table(rows: list[dict]) -> list[str]:
    """Table 4, and for dmpc-coop the neighbor exchanges per satellite and step it took (mean
    over its runs; a runs.csv from before the column shows none)."""
    lines = [
        "| Controller | optimization time per run [s] | wall time per run [s] "
        "| exchanges per step | runs |",
        "|---|---|---|---|---|",
    ]
    for c in shown(_ran(rows)):
        mine = [r for r in rows if r["controller"] == c]
        if not mine:
            lines.append(f"| {label(c)} | - | - | - | 0 |")
            continue
        opt = np.mean([r["optimization_time_s"] for r in mine])
        wall = np.mean([r["wall_time_s"] for r in mine])
        counted = [r["exchanges_per_step"] for r in mine if r.get("exchanges_per_step")]
        exchanges = f"{np.mean(counted):.2f}" if counted else "-"
        lines.append(f"| {label(c)} | {opt:.2f} | {wall:.2f} | {exchanges} | {len(mine)} |")
    return lines


def tables_md(rows: list[dict], params: SweepParams | None = None) -> str:
    ps = neighbor_rows(rows, params)
    full = params.scenarios if params else max((_count_scenarios(rows), 1))
    note = f"Each cell: mean μ and sample standard deviation σ over {full} scenarios."
    parts = [
        "# Sweep report", "", note, "",
        "## Table 2: position error at the end of the run [km]", "",
        *metric_table(rows, "position_error_mean_km", ps, full), "",
        "## Table 3: total input, sum of |a|_1 over satellites and steps [m/s^2]", "",
        *metric_table(rows, "total_input", ps, full), "",
        "## Table 4: total optimization time, mean over all runs of a controller", "",
        *time_table(rows), "",
    ]  # fmt: skip
    return "\n".join(parts)


def _count_scenarios(rows: list[dict]) -> int:
    return len({row["scenario"] for row in rows})


# Walker shells: each plane's metrics ---------------------------------------------------

PLANE_METRICS = {
    "position_error_mean_km": "position error at the end of the run [km]",
    "total_input": "total input, sum of |a|_1 [m/s^2]",
    "delta_v_m_s": "delta-v [m/s]",
}


def plane_rows(sweep_dir: Path, rows: list[dict]) -> tuple[str | None, list[dict]]:
    """For a sweep over a Walker shell: its ``i: T/P/F`` and one row per run and plane (the
    run's row with that plane's metrics, from the run's result.json); (None, []) for rings."""
    walker, out = None, []
    for row in rows:
        try:
            shell = json.loads((sweep_dir / row["run_folder"] / "result.json").read_text())["shell"]
        except (OSError, ValueError, KeyError, TypeError):
            continue  # a ring's run, or a result gone since runs.csv was written
        walker = shell["walker"]
        for plane in shell["per_plane_metrics"]:
            error = plane["position_error_km"]
            out.append({
                **row, "plane": plane["plane"], "survivors": plane["survivors"],
                "position_error_mean_km": np.nan if error is None else error["mean"],
                "total_input": plane["total_input"], "delta_v_m_s": plane["delta_v_m_s"],
            })  # fmt: skip
    return walker, out


def shell_md(walker: str, rows: list[dict], ps: list[int], full: int) -> str:
    """Per |N| and metric, a table of planes by controller (mean and std over scenarios)."""
    planes = sorted({row["plane"] for row in rows})
    parts = [f"## Per plane: Walker shell {walker}", ""]
    for p in ps:
        mine = [row for row in rows if row["neighbors"] == p]
        for metric, title in PLANE_METRICS.items():
            parts += [f"### \\|N\\| = {p}, {title}", ""]
            parts += [*metric_table(mine, metric, planes, full, key="plane"), ""]
    return "\n".join(parts)


def shell_json(walker: str, rows: list[dict]) -> dict:
    """report.json "shell": per (p, controller, plane) each metric's mean, std and n."""
    stats = {
        (p, metric): cell_stats([r for r in rows if r["neighbors"] == p], metric, "plane")
        for p in sorted({r["neighbors"] for r in rows})
        for metric in PLANE_METRICS
    }
    cells = {}
    for (p, metric), table in stats.items():
        for (plane, controller), (mean, std, n) in table.items():
            cell = cells.setdefault((p, controller, plane), {
                "neighbors": p, "controller": controller, "plane": plane,
            })  # fmt: skip
            cell[metric] = {"mean": mean, "std": None if np.isnan(std) else std, "n": n}
    return {"walker": walker, "cells": [cells[k] for k in sorted(cells)]}


# Figures -------------------------------------------------------------------------------


def showcase_runs(rows: list[dict]) -> dict[str, dict]:
    """Per controller, the run of the first scenario with the smallest p (Figures 1-2)."""
    picks = {}
    for c in shown(_ran(rows)):
        mine = [r for r in rows if r["controller"] == c]
        if mine:
            picks[c] = min(mine, key=lambda r: (r["scenario"], r["neighbors"]))
    return picks


def per_satellite(cols: dict[str, np.ndarray], values: np.ndarray) -> dict[int, np.ndarray]:
    """Split a trace column by satellite id (rows are step-major)."""
    return {int(s): values[cols["sat"] == s] for s in np.unique(cols["sat"])}


def angular_difference_deg(cols: dict[str, np.ndarray]) -> dict[int, np.ndarray]:
    """theta - setpoint wrapped to (-pi, pi], in degrees, per satellite over commanded steps."""
    diff = np.degrees(wrap_angle(cols["theta_rad"] - cols["setpoint_theta_rad"]))
    commanded = ~np.isnan(cols["setpoint_theta_rad"])
    sub = {k: v[commanded] for k, v in cols.items()}
    return per_satellite(sub, diff[commanded])


def input_per_satellite(cols: dict[str, np.ndarray]) -> dict[int, float]:
    """Sum over steps of |a|_1 (m/s^2) per satellite."""
    a = np.abs(cols["a_rho_m_s2"]) + np.abs(cols["a_t_m_s2"]) + np.abs(cols["a_z_m_s2"])
    return {sat: float(np.nansum(v)) for sat, v in per_satellite(cols, a).items()}


def six_satellites(ids: list[int]) -> list[int]:
    picks = np.linspace(0, len(ids) - 1, min(FIG1_SATELLITES, len(ids))).round().astype(int)
    return [ids[k] for k in picks]


def fig1_angular_difference(traces: dict[str, dict], picks: dict[str, dict]) -> Figure:
    fig = Figure(figsize=(8, 8), layout="constrained")
    controllers = shown(picks)
    axes = fig.subplots(len(controllers), 1, sharex=True, sharey=True)
    for ax, c in zip(axes, controllers, strict=True):
        ax.set_title(_run_label(c, picks.get(c)), fontsize=10)
        ax.set_ylabel("θ − θ̄ [deg]")
        ax.grid(alpha=0.3)
        if c not in traces:
            ax.text(0.5, 0.5, "no run", transform=ax.transAxes, ha="center")
            continue
        diff = angular_difference_deg(traces[c])
        for sat in six_satellites(sorted(diff)):
            orbits = np.arange(diff[sat].size) / STEPS_PER_ORBIT
            ax.plot(orbits, diff[sat], lw=1.0, label=f"sat {sat}")
        ax.legend(fontsize=7, ncol=6, loc="upper right")
    axes[-1].set_xlabel("orbits")
    fig.suptitle("Figure 1: angular difference from setpoint per orbit")
    return fig


def _run_label(controller: str, row: dict | None) -> str:
    if row is None:
        return f"{label(controller)}: no run"
    return f"{label(controller)}, |N| = {row['neighbors']}, scenario {row['scenario']}"


def fig2_total_input(traces: dict[str, dict], picks: dict[str, dict], satellites: int) -> Figure:
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.subplots()
    for c in shown(traces):
        if c in traces:
            totals = input_per_satellite(traces[c])
            ids = sorted(totals)
            ax.plot(
                ids,
                [totals[i] for i in ids],
                "o-",
                ms=3,
                color=color(c, list(traces)),
                label=label(c),
            )
    gone = _deorbited(picks)
    ax.plot(gone, np.zeros(len(gone)), "o", ms=8, mfc="none", mec="black", clip_on=False,
            label="deorbited")  # fmt: skip
    ax.set_xlim(-0.5, satellites - 0.5)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("satellite id")
    ax.set_ylabel("total input Σ|a|₁ [m/s²]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Figure 2: total input per satellite (scenario 0, smallest |N|)")
    return fig


def _deorbited(picks: dict[str, dict]) -> list[int]:
    """The deorbited ids of the showcase scenario (the same for every controller)."""
    row = next(iter(picks.values()), None)
    return [] if row is None else [int(i) for i in row["deorbited"].split()]


def fig3_error_and_input(rows: list[dict], ps: list[int]) -> Figure:
    fig = Figure(figsize=(7, 7), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    error = cell_stats(rows, "position_error_mean_km")
    total = cell_stats(rows, "total_input")
    ran = sorted({c for _, c in error})
    for c in shown(ran):
        have = [p for p in ps if (p, c) in error]
        if have:
            style = {"color": color(c, ran), "marker": "o", "label": label(c)}
            top.plot(have, [error[(p, c)][0] for p in have], **style)
            bottom.plot(have, [total[(p, c)][0] for p in have], **style)
    top.set_yscale("log")
    top.set_ylabel("mean position error [km]")
    bottom.set_ylabel("mean total input [m/s²]")
    bottom.set_xlabel("|N| (neighbors)")
    bottom.set_xticks(ps)
    for ax in (top, bottom):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle("Figure 3: position error (top, log) and total input (bottom) vs |N|")
    return fig


# Against the paper ---------------------------------------------------------------------


def paper_comparison(rows: list[dict]) -> dict:
    """report.json: per cell of Tables 2-3 ours and the paper's mu and sigma, and whether ours
    lies within the paper's 1 sigma; the count over the cells the sweep has."""
    cells = []
    by_table = {table: cell_stats(rows, metric) for table, metric in TABLE_METRICS.items()}
    for (table, p, controller), (mu, sigma) in PAPER.items():
        stats = by_table[table].get((p, controller))
        ours = None if stats is None else {"mu": stats[0], "sigma": stats[1], "n": stats[2]}
        within = None if stats is None else bool(abs(stats[0] - mu) <= sigma)
        cells.append({
            "table": table, "neighbors": p, "controller": controller,
            "ours": ours, "paper": {"mu": mu, "sigma": sigma}, "within_1_sigma": within,
            "normalized_error": None if stats is None else abs(stats[0] - mu) / sigma,
        })  # fmt: skip
    compared = [c for c in cells if c["ours"] is not None]
    return {
        "cells": cells,
        "compared": len(compared),
        "within_1_sigma": sum(c["within_1_sigma"] for c in compared),
        "normalized_error_sum": float(sum(c["normalized_error"] for c in compared)),
    }


# The report ----------------------------------------------------------------------------


def write_report(sweep_dir: Path) -> list[Path]:
    """Write tables.md and the three figures into sweep_dir/report/; returns their paths."""
    sweep_dir = Path(sweep_dir)
    rows = load_rows(sweep_dir)
    if not rows:
        raise ReportError(f"DIR: {sweep_dir} has no complete runs yet")
    params = load_params(sweep_dir)
    out = sweep_dir / REPORT_DIR
    out.mkdir(exist_ok=True)
    written = [out / "tables.md", out / "report.json"]
    comparison, tables = paper_comparison(rows), tables_md(rows, params)
    shell = params is None or params.base_scenario().shell.planes > 1  # else no run has planes
    walker, planes = plane_rows(sweep_dir, rows) if shell else (None, [])
    if planes:
        full = params.scenarios if params else _count_scenarios(rows)
        tables += "\n" + shell_md(walker, planes, neighbor_rows(rows, params), full)
        comparison["shell"] = shell_json(walker, planes)
    written[0].write_text(tables)
    written[1].write_text(json.dumps(comparison, indent=1) + "\n")
    picks = showcase_runs(rows)
    traces = {c: read_traces(sweep_dir / r["run_folder"] / "traces.csv") for c, r in picks.items()}
    satellites = params.satellites if params else 1 + max(max(t["sat"]) for t in traces.values())
    figures = {
        "fig1_angular_difference.png": fig1_angular_difference(traces, picks),
        "fig2_total_input.png": fig2_total_input(traces, picks, satellites),
        "fig3_error_and_input_vs_neighbors.png": fig3_error_and_input(
            rows, neighbor_rows(rows, params)
        ),
    }
    for name, fig in figures.items():
        fig.savefig(out / name, dpi=DPI)
        written.append(out / name)
    return written
