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
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from ringmpc.orchestrator.scenario import Scenario, ScenarioError


@dataclass(frozen=True)
class Result:
    """A finished run: its folder, its result.json and its scenario."""

    run_dir: Path
    metrics: dict  # result.json (docs: the README's "What it does")
    scenario: Scenario
    # run(viewer="serve", keep_viewer=True): the web viewer, still up (its .stop() ends it;
    # orchestrator.viewer.observer.ViewerTarget)
    served: object = field(default=None, compare=False, repr=False)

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

    @property
    def recording(self) -> Path | None:
        """The run's Rerun recording (viewer save, spawn or serve), when the viewer made it."""
        viewer = self.metrics.get("viewer") or {}
        path = viewer.get("recording")
        return Path(path) if path and viewer.get("status") == "ok" else None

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
    """The scenario a call flies: its base (with ``preset=NAME`` among the flags: a named
    preset under the file's fields, as ``--preset``), then the flags given as keywords, then
    the dotted fields. ScenarioError names what is wrong; an unknown keyword is a TypeError."""
    from ringmpc.orchestrator.scenario.flags import base_scenario, dest, flagged

    flags = dict(flags)
    preset = flags.pop("preset", None)  # as --preset: under the file's and the flags' own
    if isinstance(scenario, Scenario):
        if preset is not None:
            raise ScenarioError("preset: give it with a scenario file or none, not a Scenario")
        base = scenario
    else:
        base = base_scenario(scenario, preset)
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


def preflight_run(out: Path) -> None:
    """The checks :func:`run` makes before it starts anything (the scenario's are made when it
    is read): ``out`` is a folder it may write. ScenarioError names what is wrong."""
    from ringmpc.orchestrator.scenario.preflight import check_out_dir

    check_out_dir(Path(out))


def run(
    scenario=None, *, out=None, fields: dict | None = None, viewer: str = "none",
    progress: Callable[[int], None] | None = None, keep_viewer: bool = False, **flags,
) -> Result:  # fmt: skip
    """Fly the scenario in this process and write its run folder (``out``; default: a new
    temporary folder); returns the Result. ``viewer``: none, save (a Rerun recording in the
    folder), spawn (a native viewer too) or serve (a web viewer on loopback); a viewer that
    fails is a warning and result.json's ``viewer`` section, never a failed run.
    ``progress(k)`` is called after each step; ``keep_viewer``: with viewer serve, leave the
    web viewer up (``Result.served``: stop it when done with it)."""
    from ringmpc.orchestrator.scenario import build
    from ringmpc.orchestrator.sim.results import write_run
    from ringmpc.orchestrator.sim.runner import run_in_process
    from ringmpc.orchestrator.viewer.observer import open_view, viewer_report

    flown = scenario_of(scenario, fields, flags)
    folder = _out(out)
    preflight_run(folder)
    folder.mkdir(parents=True, exist_ok=True)
    built = build(flown)
    view, target = open_view(viewer, built, folder)
    try:
        output = run_in_process(built, progress=progress, view=view)
    finally:
        if view is not None:
            view.close()
    steps_logged, failure = (0, None) if view is None else (view.steps_logged, view.failure)
    steps = flown.run.steps + 1  # the states logged: every step's and the last
    report = viewer_report(viewer, failure, steps_logged, steps, target.save_path)
    write_run(folder, output, {"viewer": report})
    if keep_viewer and failure is None and target.server is not None:
        return replace(load(folder), served=target)
    target.stop()
    return load(folder)


def swarm_options(
    viewer: str = "none", deadline_s: float = 30.0, agents_per_process: int = 1,
    hosts: int = 1, connect: str | None = None, secure: bool = False, netns: bool = False,
):  # fmt: skip
    """The swarm's settings beyond the scenario (orchestrator.swarm.nodes.SwarmOptions);
    ``netns``: the ``hosts`` as network namespaces (root, Linux)."""
    from ringmpc.orchestrator.swarm.nodes import SwarmOptions

    return SwarmOptions(
        connect=connect, deadline_s=deadline_s, viewer=viewer, secure=secure,
        agents_per_process=agents_per_process, hosts=hosts, netns=netns,
    )  # fmt: skip


def preflight_swarm(
    scenario: Scenario, out: Path, options, connect_timeout_s: float = 5.0
) -> None:  # fmt: skip
    """The checks :func:`swarm` makes before it starts anything: the options fit the scenario
    (and each other), ``out`` may be written, an external router (``options.connect``)
    answers. ScenarioError names what is wrong, as the command line's flags."""
    from ringmpc.orchestrator.scenario.preflight import check_reachable
    from ringmpc.orchestrator.swarm.nodes import swarm_conflict

    if options.secure and options.connect:
        raise ScenarioError(
            "--secure: needs the swarm's own router (an external router has its own users; "
            "see docs/DEPLOY.md), drop --connect"
        )
    if options.connect and scenario.faults.router_restarts:
        raise ScenarioError("--router-restart: needs the swarm's own router, drop --connect")
    conflict = swarm_conflict(scenario, options)
    if conflict:
        raise ScenarioError(conflict)
    preflight_run(out)
    if options.connect:
        check_reachable(options.connect, connect_timeout_s)


def swarm(
    scenario=None, *, out=None, fields: dict | None = None, viewer: str = "none",
    deadline_s: float = 30.0, agents_per_process: int = 1, hosts: int = 1,
    connect: str | None = None, secure: bool = False, connect_timeout_s: float = 5.0,
    run_id: str | None = None, progress: Callable[[int], None] | None = None,
    started_s: float | None = None, netns: bool = False, **flags,
) -> Result:  # fmt: skip
    """Fly the scenario as a swarm (a process per spacecraft over Zenoh; its own router on
    loopback, or ``connect``'s), as `ringmpc swarm` does; returns the Result, whose
    ``metrics["complete"]`` says whether every step ran. ``started_s``: perf_counter when the
    caller started, for the start-up time measured from it. Raises SwarmError when the swarm
    could write nothing, SwarmInterrupted when a signal stopped it before its first step
    (orchestrator.swarm.supervisor)."""
    from ringmpc.orchestrator.swarm.supervisor import Swarm, run_swarm

    flown = scenario_of(scenario, fields, flags)
    folder = _out(out)
    options = swarm_options(viewer, deadline_s, agents_per_process, hosts, connect, secure,
                            netns)  # fmt: skip
    preflight_swarm(flown, folder, options, connect_timeout_s)
    started = Swarm(flown, folder, options, run_id=run_id, commanded_s=started_s)
    run_swarm(flown, folder, options, progress=progress, swarm=started)
    return load(folder)


@dataclass(frozen=True)
class SweepResult:
    out_dir: Path
    rows: list[dict]  # runs.csv: one row a run (scenario, controller, p, metrics)
    total: int = 0  # runs in the sweep
    ran: int = 0  # of them, run by this call (the others were complete already)
    runs_csv: Path | None = None  # the table of every run
    damaged: tuple[str, ...] = ()  # run folders found damaged, one line each (run again)


def sweep_params(
    scenario=None, *, controllers=None, neighbors=(2, 4, 6, 8, 10), scenarios: int = 10,
    satellites: int | None = None, deorbit: int | None = None, steps: int | None = None,
    seed: int = 0,
):  # fmt: skip
    """The sweep's parameters (orchestrator.experiments.sweep.SweepParams), checked: the grid
    over ``scenario`` as its base (its ring, deorbit count and steps unless given)."""
    from dataclasses import replace

    from ringmpc.agents.kinds import PAPER_CONTROLLERS
    from ringmpc.orchestrator.experiments.sweep import SweepParams, validate_params

    base = scenario_of(scenario, None, {})
    params = SweepParams(
        scenarios=scenarios, neighbors=tuple(neighbors),
        controllers=tuple(controllers or PAPER_CONTROLLERS),
        satellites=base.ring.satellites if satellites is None else satellites,
        deorbit=len(base.deorbited_ids()) if deorbit is None else deorbit,
        steps=base.run.steps if steps is None else steps, seed=seed,
    )  # fmt: skip
    if base != Scenario():
        params = replace(params, base=base.to_dict())
    validate_params(params)
    return params


def sweep(
    scenario=None, *, out, controllers=None, neighbors=(2, 4, 6, 8, 10), scenarios: int = 10,
    satellites: int | None = None, deorbit: int | None = None, steps: int | None = None,
    seed: int = 0, jobs: int | None = None, scheduler: str | None = None,
) -> SweepResult:  # fmt: skip
    """The paper's sweep (resumable, as `ringmpc sweep`) on ``scenario`` as its base: the runs
    already complete in ``out`` are kept, the others run on ``jobs`` local workers (or the
    dask cluster whose scheduler is ``scheduler``)."""
    import csv

    from ringmpc.orchestrator.experiments.sweep import run_sweep

    params = sweep_params(
        scenario, controllers=controllers, neighbors=neighbors, scenarios=scenarios,
        satellites=satellites, deorbit=deorbit, steps=steps, seed=seed,
    )  # fmt: skip
    summary = run_sweep(params, Path(out), jobs=jobs, scheduler=scheduler)
    with open(summary.runs_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return SweepResult(Path(out), rows, summary.total, summary.ran, summary.runs_csv,
                       summary.damaged)  # fmt: skip


def load(run_dir) -> Result:
    """A finished run's folder (of `ringmpc run`, `ringmpc swarm` or this API)."""
    folder = Path(run_dir)
    try:
        metrics = json.loads((folder / "result.json").read_text())
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{folder}: no readable result.json ({exc})") from None
    from ringmpc.orchestrator.scenario import scenario_from_dict

    return Result(folder, metrics, scenario_from_dict(metrics["scenario"]))
