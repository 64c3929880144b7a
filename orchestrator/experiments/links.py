"""`ringmpc links`: the lossy-link study, final error and delta-v against the link-drop rate.

A grid of scenario j x variant x loss model x drop rate, each a run folder like a sweep's
(``runs/<variant>-<model>-d<percent>-s<j>/``), resumable, in parallel. A variant is a named
controller configuration: a paper controller, or DMPC-IS with one of the remedies of
docs/LINKS.md. The no-drop run of a variant is shared by both loss models; FD-MPC sends no
plans, so its runs at every drop rate would be identical and it is run at 0 % only (the
curve draws it flat, as a control).

``ringmpc report DIR`` on the study's folder writes ``report/links.md``, ``links.json`` (every
cell: mean, sample std, min, max over scenarios, and the ratio to the same variant's no-drop
error, scenario by scenario) and ``links.png``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ringmpc.agents.kinds import DMPC_COOP, DMPC_IS, FD_MPC
from ringmpc.agents.registry import controller_spec, controllers
from ringmpc.messages.links import LOSS_MODELS, gilbert_elliott_rates
from ringmpc.messages.names import Exchange
from ringmpc.messages.typed import ConfigError, from_jsonable
from ringmpc.orchestrator.experiments.executors import executor_for
from ringmpc.orchestrator.experiments.sweep import (
    SweepError,
    check_scenarios,
    check_sweep_file,
    deorbited_for,
    read_result,
    run_dir,
    run_specs,
    write_sweep_file,
)
from ringmpc.orchestrator.scenario import Scenario
from ringmpc.orchestrator.scenario.rules import link_drop_ok, neighbors_ok

STUDY_FILE = "links.json"
_DEFAULTS = Scenario().to_dict()


@dataclass(frozen=True)
class Variant:
    """A named controller configuration of the study: scenario fields by their dotted names
    (orchestrator/scenario/schema.py), set on each of its runs."""

    fields: dict
    uses_links: bool = True

    @property
    def controller(self) -> str:
        return self.fields["controller.kind"]


def _dmpc_is(**fields) -> Variant:
    return Variant({"controller.kind": DMPC_IS} | _dotted(fields))


def _dotted(fields: dict) -> dict:
    """Short names of the study (the section is the field's own) as dotted names."""
    section = {"max_plan_age": "faults"}
    return {f"{section.get(k, 'controller')}.{k}": v for k, v in fields.items()}


EXTRAPOLATE = {"stale_plans": "extrapolate"}
VARIANTS = {
    "fd-mpc": Variant({"controller.kind": FD_MPC}, uses_links=False),
    "dmpc-is": _dmpc_is(),  # the paper: shift and hold, the sensed state after 3 steps
    "dmpc-is+age30": _dmpc_is(max_plan_age=30),
    "dmpc-is+extrapolate": _dmpc_is(**EXTRAPOLATE),
    "dmpc-is+extrapolate+age30": _dmpc_is(**EXTRAPOLATE, max_plan_age=30),
    "dmpc-is+extrapolate10+age30": _dmpc_is(**EXTRAPOLATE, extrapolate_steps=10, max_plan_age=30),
    "dmpc-is+extrapolate15+age30": _dmpc_is(**EXTRAPOLATE, extrapolate_steps=15, max_plan_age=30),
    # the trend over 16 steps or more: the bursty-loss remedy (docs/LINKS.md)
    "dmpc-is+extrapolate10+trend16+age30": _dmpc_is(
        **EXTRAPOLATE, extrapolate_steps=10, trend_steps=16, max_plan_age=30
    ),
    "dmpc-coop": Variant({"controller.kind": DMPC_COOP}),
    "dmpc-coop+drift": Variant({"controller.kind": DMPC_COOP, "controller.coop_drift": 0.6}),
    # scenarios/coop-p2.toml's settings: the drift prediction and early stopping
    "dmpc-coop+drift+tol": Variant(
        {"controller.kind": DMPC_COOP, "controller.coop_drift": 0.6, "controller.tolerance": 5e-5}
    ),
}


def variant(name: str) -> Variant:
    """A named variant of the study, or any installed controller flown with its defaults
    (a plugin's: its links count when it exchanges anything)."""
    if name in VARIANTS:
        return VARIANTS[name]
    spec = controller_spec(name)
    return Variant({"controller.kind": name}, uses_links=spec.exchange != Exchange.SENSING)


# what makes a run of the study that run: the fields the study sets, and those its variants do
# (not the whole scenario: a later version that adds an option with its default still finds
# the old runs)
STUDY_FIELDS = (
    "ring.satellites", "ring.deorbit_ids", "ring.seed", "controller.kind", "controller.neighbors",
    "run.steps", "faults.seed", "faults.link_drop", "faults.link_loss", "faults.link_burst_steps",
)  # fmt: skip
IDENTITY = STUDY_FIELDS + tuple(
    sorted({name for v in VARIANTS.values() for name in v.fields} - set(STUDY_FIELDS))
)
DEFAULT_VARIANTS = (
    FD_MPC,
    DMPC_IS,
    "dmpc-is+age30",
    "dmpc-is+extrapolate+age30",
    "dmpc-is+extrapolate10+trend16+age30",
)
NO_LOSS = "no-loss"  # the model of a variant's no-drop run, shared by both loss models
MODEL_TAGS = {"independent": "iid", "gilbert-elliott": "ge", NO_LOSS: "noloss"}


@dataclass(frozen=True)
class LinkStudyParams:
    scenarios: int = 10
    drops: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    models: tuple[str, ...] = LOSS_MODELS
    burst_steps: float = 5.0
    variants: tuple[str, ...] = DEFAULT_VARIANTS
    neighbors: int = 2
    satellites: int = 40
    deorbit: int = 5
    steps: int = 400
    seed: int = 0

    def to_dict(self) -> dict:
        d = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}
        return {"study": "links", **d}


@dataclass(frozen=True)
class LinkRunSpec:
    scenario_index: int
    seed: int
    variant: str
    model: str  # a loss model, or NO_LOSS for the no-drop run
    drop: float
    params: LinkStudyParams
    deorbited: tuple[int, ...]

    @property
    def name(self) -> str:
        tag = MODEL_TAGS.get(self.model, self.model)
        return f"{self.variant}-{tag}-d{round(100 * self.drop):02d}-s{self.scenario_index}"

    def scenario(self) -> Scenario:
        p, ids = self.params, list(self.deorbited)
        fields = {
            "ring.satellites": p.satellites, "ring.deorbit": len(ids), "ring.deorbit_ids": ids,
            "ring.seed": self.seed, "controller.neighbors": p.neighbors, "run.steps": p.steps,
            "faults.seed": self.seed, "faults.link_drop": self.drop,
        }  # fmt: skip
        if self.model == "gilbert-elliott":
            fields |= {"faults.link_loss": self.model, "faults.link_burst_steps": p.burst_steps}
        return Scenario().with_fields(fields | variant(self.variant).fields)

    def matches(self, result: dict) -> bool:
        """Does ``result`` say it is this run (its IDENTITY fields)?"""
        want = json.loads(json.dumps(self.scenario().to_dict()))
        got = result.get("scenario")
        if not isinstance(got, dict):
            return False
        for dotted in IDENTITY:
            section, name = dotted.split(".")
            theirs = got.get(section, {})
            if theirs.get(name, _DEFAULTS[section][name]) != want[section][name]:
                return False
        return True


def validate_params(p: LinkStudyParams) -> None:
    def need(ok: bool, message: str) -> None:
        if not ok:
            raise SweepError(message)

    need(p.scenarios >= 1, f"--scenarios: must be >= 1, got {p.scenarios}")
    need(bool(p.drops), "--drops: give at least one value")
    bad = [d for d in p.drops if not link_drop_ok(d) or d >= 1.0]
    need(not bad, f"--drops: each must lie in [0, 1), got {bad}")
    percents = [round(100 * d) for d in p.drops]
    need(
        len(set(percents)) == len(percents),
        f"--drops: each must differ from the others by at least 0.01 (they name the run "
        f"folders in whole percent), got {list(p.drops)}",
    )
    bad = [m for m in p.models if m not in LOSS_MODELS]
    need(bool(p.models) and not bad, f"--models: choose from {', '.join(LOSS_MODELS)}")
    need(len(set(p.models)) == len(p.models), "--models: duplicates")
    known = [*VARIANTS, *(c for c in controllers() if c not in VARIANTS)]
    bad = [v for v in p.variants if v not in known]
    need(
        bool(p.variants) and not bad,
        f"--variants: unknown {bad}; choose from {', '.join(known)}",
    )
    need(len(set(p.variants)) == len(p.variants), "--variants: duplicates")
    need(
        math.isfinite(p.burst_steps) and p.burst_steps >= 1.0,
        f"--burst: must be >= 1 step, got {p.burst_steps}",
    )
    if "gilbert-elliott" in p.models:
        for d in p.drops:
            try:
                gilbert_elliott_rates(d, p.burst_steps, 1.0)
            except ValueError as exc:
                raise SweepError(f"--drops: {exc}") from None
    need(
        neighbors_ok(p.neighbors), f"--neighbors: must be a positive even number, got {p.neighbors}"
    )
    need(p.steps >= 1, f"--steps: must be >= 1, got {p.steps}")


def expand(p: LinkStudyParams) -> list[LinkRunSpec]:
    """Every run, scenario-major, then variant, model, drop (deterministic)."""
    validate_params(p)
    specs = []
    for j in range(p.scenarios):
        deorbited = deorbited_for(p, j)
        for name in p.variants:
            cells = [(NO_LOSS, 0.0)]
            if variant(name).uses_links:
                cells += [(m, d) for m in p.models for d in p.drops if d > 0.0]
            for model, drop in cells:
                specs.append(LinkRunSpec(j, p.seed + j, name, model, drop, p, deorbited))
    return specs


def run_study(
    p: LinkStudyParams, out_dir: Path, jobs: int | None = None, scheduler: str | None = None
) -> tuple[int, int]:
    """(runs in the study, runs made now); resumes a stopped study in the same folder. Runs
    on ``jobs`` local workers, or on the dask cluster whose scheduler is ``scheduler``."""
    specs = expand(p)
    check_sweep_file(out_dir, p, STUDY_FILE)
    check_scenarios(specs, based=False)
    with executor_for(jobs, scheduler) as executor:
        write_sweep_file(out_dir, p, STUDY_FILE)
        return len(specs), run_specs(out_dir, specs, executor, "links")


def load_params(out_dir: Path) -> LinkStudyParams | None:
    path = Path(out_dir) / STUDY_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.pop("study", None) != "links":
        return None
    try:
        return from_jsonable(LinkStudyParams, data, STUDY_FILE)
    except ConfigError:
        return None


# The study's numbers -------------------------------------------------------------------


def collect(out_dir: Path, p: LinkStudyParams) -> list[dict]:
    """One row per complete run."""
    rows = []
    for spec in expand(p):
        r = read_result(run_dir(out_dir, spec), spec)
        if r is None:
            continue
        rows.append({
            "variant": spec.variant, "model": spec.model, "drop": spec.drop,
            "scenario": spec.scenario_index, "seed": spec.seed,
            "position_error_km": r["position_error_km"]["mean"],
            "delta_v_m_s": r["delta_v_m_s"], "total_input": r["total_input"],
            "faults": r["faults"]["total"],
            "history_km": r.get("position_error_history_km"),
        })  # fmt: skip
    return rows


def _stats(values: list[float]) -> dict:
    a = np.asarray(values, dtype=float)
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
        "min": float(a.min()),
        "max": float(a.max()),
    }


def convergence_rate_per_step(history: dict | None, start_step: int) -> float | None:
    """-d ln(error)/dk, least squares over the history from ``start_step`` on (1/step)."""
    if not history:
        return None
    k = np.asarray(history["steps"], dtype=float)
    e = np.asarray(history["mean"], dtype=float)
    keep = (k >= start_step) & (e > 0)
    if keep.sum() < 2:
        return None
    return float(-np.polyfit(k[keep], np.log(e[keep]), 1)[0])


def cells(rows: list[dict], p: LinkStudyParams) -> list[dict]:
    """Per variant, model and drop: the error, delta-v and ratio to the no-drop error (of the
    same variant and scenario) over the scenarios; the no-drop runs stand in both models."""
    base = {(r["variant"], r["scenario"]): r for r in rows if r["drop"] == 0.0}
    out = []
    for name in p.variants:
        for model in p.models:
            for drop in sorted(p.drops):
                if drop == 0.0 or not variant(name).uses_links:
                    mine = [r for r in rows if r["variant"] == name and r["drop"] == 0.0]
                else:
                    mine = [
                        r for r in rows
                        if r["variant"] == name and r["model"] == model and r["drop"] == drop
                    ]  # fmt: skip
                if not mine:
                    continue
                ratios = [
                    r["position_error_km"] / base[(name, r["scenario"])]["position_error_km"]
                    for r in mine
                    if (name, r["scenario"]) in base
                ]
                rates = [convergence_rate_per_step(r["history_km"], p.steps // 2) for r in mine]
                out.append({
                    "variant": name, "model": model, "drop": drop,
                    "position_error_km": _stats([r["position_error_km"] for r in mine]),
                    "delta_v_m_s": _stats([r["delta_v_m_s"] for r in mine]),
                    "ratio_to_no_drop": _stats(ratios) if ratios else None,
                    "convergence_rate_per_step": (
                        _stats([x for x in rates if x is not None])
                        if any(x is not None for x in rates) else None
                    ),
                })  # fmt: skip
    return out


def _fmt(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"


def tables_md(table: list[dict], p: LinkStudyParams, scenarios: int) -> str:
    drops = sorted(p.drops)
    head = "| variant | " + " | ".join(f"{100 * d:g} %" for d in drops) + " |"
    rule = "|---|" + "---|" * len(drops)
    out = [
        "# Lossy links: final error and delta-v against the drop rate",
        "",
        f"{scenarios} scenario(s), {p.satellites} satellites, {p.deorbit} deorbited, "
        f"p = {p.neighbors}, {p.steps} steps; bursts (gilbert-elliott) of {p.burst_steps:g} "
        "steps on average. Each cell: mean +- sample std over the scenarios; in brackets the "
        "mean over scenarios of the error's ratio to the same variant's no-drop error.",
    ]
    for model in p.models:
        for metric, title in (
            ("position_error_km", "final mean position error (km)"),
            ("delta_v_m_s", "delta-v, all satellites (m/s)"),
        ):
            out += ["", f"## {model}: {title}", "", head, rule]
            for name in p.variants:
                row = []
                for d in drops:
                    c = next(
                        (c for c in table
                         if c["variant"] == name and c["model"] == model and c["drop"] == d),
                        None,
                    )  # fmt: skip
                    if c is None:
                        row.append("-")
                        continue
                    s = c[metric]
                    text = f"{_fmt(s['mean'])} +- {_fmt(s['std'])}"
                    if metric == "position_error_km" and c["ratio_to_no_drop"] and d > 0:
                        text += f" ({c['ratio_to_no_drop']['mean']:.2g}x)"
                    row.append(text)
                out.append(f"| {name} | " + " | ".join(row) + " |")
    return "\n".join(out) + "\n"


def figure(table: list[dict], p: LinkStudyParams):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5 * len(p.models), 7))
    axes = fig.subplots(2, len(p.models), sharex=True, squeeze=False)
    for col, model in enumerate(p.models):
        top, bottom = axes[0][col], axes[1][col]
        for name in p.variants:
            mine = sorted(
                (c for c in table if c["variant"] == name and c["model"] == model),
                key=lambda c: c["drop"],
            )
            if not mine:
                continue
            x = [100 * c["drop"] for c in mine]
            err = [c["position_error_km"] for c in mine]
            (line,) = top.semilogy(x, [e["mean"] for e in err], "o-", label=name, ms=3)
            top.fill_between(
                x, [e["min"] for e in err], [e["max"] for e in err],
                color=line.get_color(), alpha=0.12, lw=0,
            )  # fmt: skip
            bottom.plot(x, [c["delta_v_m_s"]["mean"] for c in mine], "o-", label=name, ms=3)
        top.set_title(f"{model} loss" + (f", bursts of {p.burst_steps:g} steps"
                                          if model == "gilbert-elliott" else ""))  # fmt: skip
        top.set_ylabel("final position error, mean (km)")
        bottom.set_ylabel("delta-v, all satellites (m/s)")
        bottom.set_xlabel("link drop probability (%)")
        top.grid(True, which="both", alpha=0.3)
        bottom.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(
        f"{p.satellites} satellites, {p.deorbit} deorbited, p = {p.neighbors}, {p.steps} steps: "
        "mean over scenarios, band min..max"
    )
    fig.tight_layout()
    return fig


def write_links_report(out_dir: Path, p: LinkStudyParams) -> list[Path]:
    rows = collect(out_dir, p)
    if not rows:
        raise SweepError(f"DIR: {out_dir} holds no complete run of the link study yet")
    table = cells(rows, p)
    scenarios = len({r["scenario"] for r in rows})
    report = Path(out_dir) / "report"
    report.mkdir(parents=True, exist_ok=True)
    md = report / "links.md"
    md.write_text(tables_md(table, p, scenarios))
    js = report / "links.json"
    js.write_text(json.dumps({"params": p.to_dict(), "cells": table, "runs": rows}, indent=1))
    png = report / "links.png"
    figure(table, p).savefig(png, dpi=90)
    return [md, js, png]
