"""The Python API, for notebooks and scripts: ``ringmpc.run``, ``ringmpc.swarm``,
``ringmpc.sweep`` and ``ringmpc.load``. The same runs as the command line's, with the same
scenario checks; the settings are the command line's flags as keywords
(``ringmpc.run(controller="fd-mpc", neighbors=4, steps=100)``) or scenario fields by their
dotted names (``fields={"faults.link_drop": 0.2}``), on top of a scenario (a Scenario, a TOML
file, or None: the paper's Table 1).
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ringmpc.orchestrator.scenario import Scenario, ScenarioError, load_scenario


@dataclass(frozen=True)
class Result:
    """A finished run: its folder, its result.json and its scenario."""

    run_dir: Path
    metrics: dict  # result.json (docs: the README's "What it does")
    scenario: Scenario

    @property
    def position_error_km(self) -> dict:
        """The paper's index at the end: {"mean": km, "max": km}."""
        return self.metrics["position_error_km"]

    @property
    def total_input(self) -> float:
        """The paper's total input: the sum of |a|_1 over satellites and steps, m/s^2."""
        return self.metrics["total_input"]

    @property
    def delta_v_m_s(self) -> float:
        return self.metrics["delta_v_m_s"]

    def traces(self) -> dict:
        """traces.csv as {column: numpy array} (one row per step and satellite)."""
        from ringmpc.orchestrator.sim.results import read_traces

        return read_traces(self.run_dir / "traces.csv")

    def dataframe(self):
        """traces.csv as a pandas DataFrame (pandas: ``pip install 'ringmpc[pandas]'``)."""
        try:
            import pandas
        except ImportError:
            raise ImportError("Result.dataframe needs pandas: pip install pandas") from None
        return pandas.read_csv(self.run_dir / "traces.csv")


def scenario_of(scenario: Scenario | str | Path | None, fields: dict | None, flags: dict):
    """The scenario a call flies: its base, then the flags given as keywords, then the dotted
    fields. ScenarioError names what is wrong; an unknown keyword is a TypeError."""
    from ringmpc.orchestrator.scenario.flags import dest, flagged

    base = scenario if isinstance(scenario, Scenario) else (
        load_scenario(scenario) if scenario is not None else Scenario()
    )  # fmt: skip
    by_dest = {dest(d): d for d in flagged("swarm")}
    unknown = sorted(set(flags) - set(by_dest))
    if unknown:
        raise TypeError(f"unknown setting {unknown[0]!r} (allowed: {', '.join(sorted(by_dest))})")
    changes = {}
    for name, value in flags.items():
        d = by_dest[name]
        changes[d.dotted] = value
        if d.option.also_sets:
            changes |= {f"{d.section}.{k}": v for k, v in d.option.also_sets(value).items()}
    if not (changes or fields):
        return base
    try:
        return base.with_fields(changes | (fields or {}))
    except ScenarioError as exc:  # name the keyword as well as the field, as the flags do
        text = str(exc)
        for name in flags:
            dotted = by_dest[name].dotted
            if text.startswith(dotted + ":"):
                raise ScenarioError(f"{name} ({dotted}){text[len(dotted) :]}") from None
        raise


def _out(out) -> Path:
    return Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="ringmpc-run-"))


def run(scenario=None, *, out=None, fields: dict | None = None, **flags) -> Result:
    """Fly the scenario in this process and write its run folder (``out``; default: a new
    temporary folder); returns the Result."""
    from ringmpc.orchestrator.scenario import build
    from ringmpc.orchestrator.sim.results import write_run
    from ringmpc.orchestrator.sim.runner import run_in_process

    flown = scenario_of(scenario, fields, flags)
    folder = _out(out)
    write_run(folder, run_in_process(build(flown)))
    return load(folder)


def swarm(
    scenario=None, *, out=None, fields: dict | None = None, viewer: str = "none",
    deadline_s: float = 30.0, agents_per_process: int = 1, hosts: int = 1, **flags,
) -> Result:  # fmt: skip
    """Fly the scenario as a swarm (a process per spacecraft over Zenoh, a router on
    loopback), as `ringmpc swarm` does; returns the Result."""
    from ringmpc.orchestrator.swarm.nodes import SwarmOptions
    from ringmpc.orchestrator.swarm.supervisor import run_swarm

    flown = scenario_of(scenario, fields, flags)
    folder = _out(out)
    options = SwarmOptions(
        viewer=viewer, deadline_s=deadline_s, agents_per_process=agents_per_process, hosts=hosts
    )
    run_swarm(flown, folder, options)
    return load(folder)


@dataclass(frozen=True)
class SweepResult:
    out_dir: Path
    rows: list[dict]  # runs.csv: one row a run (scenario, controller, p, metrics)


def sweep(
    scenario=None, *, out, controllers=None, neighbors=(2, 4, 6, 8, 10), scenarios: int = 10,
    satellites: int | None = None, deorbit: int | None = None, steps: int | None = None,
    seed: int = 0, jobs: int | None = None, scheduler: str | None = None,
) -> SweepResult:  # fmt: skip
    """The paper's sweep (resumable, as `ringmpc sweep`) on ``scenario`` as its base."""
    import csv
    from dataclasses import replace

    from ringmpc.agents.kinds import PAPER_CONTROLLERS
    from ringmpc.orchestrator.experiments.sweep import SweepParams, run_sweep, validate_params

    base = scenario_of(scenario, None, {})
    r = base.ring
    params = SweepParams(
        scenarios=scenarios, neighbors=tuple(neighbors),
        controllers=tuple(controllers or PAPER_CONTROLLERS),
        satellites=r.satellites if satellites is None else satellites,
        deorbit=r.deorbit if deorbit is None else deorbit,
        steps=base.run.steps if steps is None else steps, seed=seed,
    )  # fmt: skip
    if base != Scenario():
        params = replace(params, base=base.to_dict())
    validate_params(params)
    summary = run_sweep(params, Path(out), jobs=jobs, scheduler=scheduler)
    with open(summary.runs_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return SweepResult(Path(out), rows)


def load(run_dir) -> Result:
    """A finished run's folder (of `ringmpc run`, `ringmpc swarm` or this API)."""
    folder = Path(run_dir)
    try:
        metrics = json.loads((folder / "result.json").read_text())
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{folder}: no readable result.json ({exc})") from None
    from ringmpc.orchestrator.scenario import scenario_from_dict

    return Result(folder, metrics, scenario_from_dict(metrics["scenario"]))
