"""Sweeps: the paper's design (Sec. 4.5) as a pure grid expansion plus a resumable runner.

Scenario j draws its deorbited set from seed ``seed + j`` and keeps that initial condition
across every neighbor count p and controller, so a change of p or controller is the only
difference between two runs of one scenario. Each run has its own folder,
``runs/<controller>-p<P>-s<j>/``; a run is complete iff its ``result.json`` exists and
names the expected controller, neighbors and seed (``write_run`` writes it last, atomically),
so a killed sweep resumes where it stopped and never reads a half-written run.
"""

from __future__ import annotations

import csv
import json
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from ringmpc.agents.kinds import CONTROLLERS, PAPER_CONTROLLERS
from ringmpc.agents.registry import controllers
from ringmpc.orchestrator.experiments.executors import RUNS_DIR, executor_for, run_dir
from ringmpc.orchestrator.scenario import Scenario, ScenarioError, scenario_from_dict
from ringmpc.orchestrator.scenario.rules import neighbors_ok
from ringmpc.orchestrator.sim.result_schema import RESULT_VERSION

SWEEP_FILE = "sweep.json"
RUNS_CSV = "runs.csv"
RUNS_COLUMNS = (
    "scenario", "seed", "controller", "neighbors", "deorbited",
    "position_error_mean_km", "position_error_max_km", "total_input", "delta_v_m_s",
    "optimization_time_s", "wall_time_s", "qp_median_ms", "exchanges_per_step", "run_folder",
)  # fmt: skip


class SweepError(ValueError):
    """A bad sweep parameter or output folder; ``str()``: one line naming the flag."""


def scenario_of(base: dict) -> Scenario:
    """A sweep's base scenario from its dict form (empty: the defaults)."""
    return scenario_from_dict(base) if base else Scenario()


@dataclass(frozen=True)
class SweepParams:
    """What a sweep covers; defaults are the paper's design (10 x 5 x 3 runs, Table 1)."""

    scenarios: int = 10
    neighbors: tuple[int, ...] = (2, 4, 6, 8, 10)
    controllers: tuple[str, ...] = PAPER_CONTROLLERS
    satellites: int = 40
    deorbit: int = 5
    steps: int = 400
    seed: int = 0
    base: dict = field(default_factory=dict)  # the base scenario (--scenario), as to_dict()

    def to_dict(self) -> dict:
        d = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}
        if not d["base"]:
            del d["base"]  # the defaults: a sweep.json as before the option existed
        return d

    def base_scenario(self) -> Scenario:
        return scenario_of(self.base)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: scenario index j, its seed and deorbited set, controller, p."""

    scenario_index: int
    seed: int
    controller: str
    neighbors: int
    satellites: int
    deorbited: tuple[int, ...]
    steps: int
    base: dict = field(default_factory=dict, compare=False)  # as SweepParams.base

    @property
    def name(self) -> str:
        return f"{self.controller}-p{self.neighbors}-s{self.scenario_index}"

    def matches(self, result: dict) -> bool:
        """Is ``result`` (a result.json) this run's?"""
        expected = (self.controller, self.neighbors, self.seed)
        return (result.get("controller"), result.get("neighbors"), result.get("seed")) == expected

    def scenario(self) -> Scenario:
        ids = list(self.deorbited)
        base = scenario_of(self.base).replace(
            "ring", satellites=self.satellites, deorbit=len(ids), deorbit_ids=ids, seed=self.seed
        )
        base = base.replace("controller", kind=self.controller, neighbors=self.neighbors)
        return base.replace("run", steps=self.steps)


# Grid expansion (pure) -----------------------------------------------------------------


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise SweepError(message)


def validate_params(params: SweepParams) -> None:
    """Raise SweepError naming the flag of the first bad parameter."""
    _require(params.scenarios >= 1, f"--scenarios: must be >= 1, got {params.scenarios}")
    _require(bool(params.neighbors), "--neighbors: give at least one value")
    bad_p = [p for p in params.neighbors if not neighbors_ok(p)]
    _require(not bad_p, f"--neighbors: each must be a positive even number, got {bad_p}")
    _require(len(set(params.neighbors)) == len(params.neighbors), "--neighbors: duplicates")
    _require(bool(params.controllers), "--controllers: give at least one controller")
    known = CONTROLLERS if set(params.controllers) <= set(CONTROLLERS) else tuple(controllers())
    bad_c = [c for c in params.controllers if c not in known]
    _require(not bad_c, f"--controllers: unknown {bad_c}; choose from {', '.join(known)}")
    _require(len(set(params.controllers)) == len(params.controllers), "--controllers: duplicates")
    _require(params.steps >= 1, f"--steps: must be >= 1, got {params.steps}")


_FLAG_FOR_FIELD = {
    "ring.satellites": "--sats",
    "ring.deorbit": "--deorbit",
    "controller.neighbors": "--neighbors",
    "run.steps": "--steps",
}


def sweep_error(exc: ScenarioError, where: str, based: bool) -> SweepError:
    """A run's ScenarioError as the sweep's: naming the flag that set the field, else
    ``--scenario`` (the base file's) when there is one, else the field."""
    field_name, _, rest = str(exc).partition(":")
    if field_name in _FLAG_FOR_FIELD:
        return SweepError(f"{_FLAG_FOR_FIELD[field_name]}:{rest}")
    return SweepError(f"--scenario: {where}: {exc}" if based else f"{where}: {exc}")


def deorbited_for(params: SweepParams, j: int) -> tuple[int, ...]:
    """Scenario j's deorbited ids: the scenario's own draw from seed + j."""
    base = params.base_scenario() if hasattr(params, "base_scenario") else Scenario()
    try:
        ring = base.replace(
            "ring", satellites=params.satellites, deorbit=params.deorbit, seed=params.seed + j,
            deorbit_ids=[],
        )  # fmt: skip
    except ScenarioError as exc:
        based = bool(getattr(params, "base", None))
        raise sweep_error(exc, f"scenario {j} (seed {params.seed + j})", based) from None
    return tuple(ring.deorbited_ids())


def expand_grid(params: SweepParams) -> list[RunSpec]:
    """Every run of the sweep, scenario-major, then p, then controller (deterministic)."""
    validate_params(params)
    specs = []
    for j in range(params.scenarios):
        deorbited = deorbited_for(params, j)
        for p in params.neighbors:
            for kind in params.controllers:
                specs.append(
                    RunSpec(
                        j,
                        params.seed + j,
                        kind,
                        p,
                        params.satellites,
                        deorbited,
                        params.steps,
                        params.base,
                    )  # fmt: skip
                )
    return specs


# Run folders ---------------------------------------------------------------------------


# what a complete run's result.json must hold for the tables (runs_row, the links study)
RESULT_FIELDS = (
    ("position_error_km", "mean"), ("position_error_km", "max"), ("deorbited",),
    ("total_input",), ("delta_v_m_s",), ("optimization_time_s",), ("wall_time_s",),
    ("qp", "median_ms"),
)  # fmt: skip


def checked_result(folder: Path, spec) -> tuple[dict | None, str | None]:
    """(the result.json in ``folder``, None) when it is a complete run of ``spec``; else
    (None, why not, one line), or (None, None) when there is none (a run not started is not
    a damaged one). The file is read once."""
    path = folder / "result.json"
    if not path.exists():
        return None, None
    try:
        result = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"result.json cannot be read ({exc})"
    except ValueError:
        return None, "result.json is not JSON (cut off?)"
    if not isinstance(result, dict):
        return None, "result.json is not a table"
    version = result.get("result_version")
    if version != RESULT_VERSION:
        return None, f"result.json is layout {version!r:.12}, this ringmpc writes {RESULT_VERSION}"
    if not spec.matches(result):
        return None, "result.json is another run's (its controller, p or seed differ)"
    for keys in RESULT_FIELDS:
        value = result
        for key in keys:
            value = value.get(key) if isinstance(value, dict) else None
        name = ".".join(keys)
        if value is None:
            return None, f"result.json has no {name}"
        wanted = list if keys == ("deorbited",) else (int, float)
        if not isinstance(value, wanted) or isinstance(value, bool):
            return None, f"result.json's {name} is not a {'list' if wanted is list else 'number'}"
    return result, None


def read_result(folder: Path, spec) -> dict | None:
    """The run's result.json if the run is complete (and is ``spec``'s, with every field the
    tables read), else None."""
    return checked_result(folder, spec)[0]


def damaged(out_dir: Path, specs: list) -> list[str]:
    """One line per run folder whose result.json is damaged: such a run is run again."""
    out = []
    for spec in specs:
        problem = checked_result(run_dir(out_dir, spec), spec)[1]
        if problem is not None:
            out.append(f"{RUNS_DIR}/{spec.name}: {problem}; run again")
    return out


def runs_row(spec: RunSpec, result: dict) -> dict:
    pe = result["position_error_km"]
    return {
        "scenario": spec.scenario_index,
        "seed": spec.seed,
        "controller": spec.controller,
        "neighbors": spec.neighbors,
        "deorbited": " ".join(str(i) for i in result["deorbited"]),
        "position_error_mean_km": pe["mean"],
        "position_error_max_km": pe["max"],
        "total_input": result["total_input"],
        "delta_v_m_s": result["delta_v_m_s"],
        "optimization_time_s": result["optimization_time_s"],
        "wall_time_s": result["wall_time_s"],
        "qp_median_ms": result["qp"]["median_ms"],
        # dmpc-coop: its neighbor exchanges per satellite and step, mean; 0 for the others
        "exchanges_per_step": result.get("coop", {}).get("rounds_per_step", {}).get("mean", 0.0),
        "run_folder": f"{RUNS_DIR}/{spec.name}",
    }


def collect_rows(out_dir: Path, specs: list[RunSpec]) -> list[dict]:
    """One row per complete run, in grid order."""
    rows = []
    for spec in specs:
        result = read_result(run_dir(out_dir, spec), spec)
        if result is not None:
            rows.append(runs_row(spec, result))
    return rows


def write_runs_csv(out_dir: Path, rows: list[dict]) -> Path:
    path = Path(out_dir) / RUNS_CSV
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=RUNS_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)
    return path


# The sweep -----------------------------------------------------------------------------


def check_sweep_file(out_dir: Path, params, name: str = SWEEP_FILE) -> None:
    """Refuse to resume into a folder that holds a different sweep (writes nothing)."""
    out_dir = Path(out_dir)
    path = out_dir / name
    if out_dir.exists() and not out_dir.is_dir():
        raise SweepError(f"--out: {out_dir} exists and is not a folder")
    if not path.exists():
        if out_dir.exists() and any(out_dir.iterdir()):
            raise SweepError(f"--out: {out_dir} is not empty and holds no {name}")
        return
    try:
        found = json.loads(path.read_text())
    except (OSError, ValueError):
        raise SweepError(f"--out: {path} is unreadable; choose another folder") from None
    if found != params.to_dict():
        changed = sorted(k for k in params.to_dict() if found.get(k) != params.to_dict()[k])
        raise SweepError(
            f"--out: {out_dir} holds a sweep with different {', '.join(changed) or 'fields'}; "
            "use the same parameters to resume, or another folder"
        )


def check_scenarios(specs: list, based: bool) -> None:
    """Every run's scenario is valid, or SweepError names the flag: before anything runs."""
    for spec in specs:
        try:
            spec.scenario()
        except ScenarioError as exc:
            raise sweep_error(exc, f"run {spec.name}", based) from None


def write_sweep_file(out_dir: Path, params, name: str = SWEEP_FILE) -> None:
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    tmp = Path(out_dir) / (name + ".tmp")
    tmp.write_text(json.dumps(params.to_dict(), indent=2) + "\n")
    os.replace(tmp, Path(out_dir) / name)


@dataclass(frozen=True)
class SweepSummary:
    total: int
    skipped: int
    ran: int
    runs_csv: Path
    damaged: tuple[str, ...] = ()  # one line per damaged run folder, run again


def pending(out_dir: Path, specs: list) -> list:
    return [s for s in specs if read_result(run_dir(out_dir, s), s) is None]


def _progress_bar(total: int, done: int, desc: str = "sweep") -> tqdm:
    interactive = sys.stderr.isatty()
    return tqdm(
        total=total, initial=done, desc=desc, unit="run", file=sys.stderr,
        mininterval=0.5 if interactive else 30.0, dynamic_ncols=interactive,
    )  # fmt: skip


def run_specs(out_dir: Path, specs: list, executor, desc: str) -> int:
    """Run the specs not complete yet in ``out_dir`` on ``executor`` (executors.LocalPool or
    DaskCluster, entered), progress on stderr; how many ran."""
    todo = pending(out_dir, specs)
    if todo:
        with _progress_bar(len(specs), len(specs) - len(todo), desc) as bar:
            executor.run(Path(out_dir), todo, bar)
    return len(todo)


def run_sweep(
    params: SweepParams, out_dir: Path, jobs: int | None = None, scheduler: str | None = None
) -> SweepSummary:
    """Expand, skip complete runs, run the rest in parallel (on ``jobs`` local workers, or on
    the dask cluster whose scheduler is ``scheduler``), rewrite runs.csv."""
    specs = expand_grid(params)
    check_sweep_file(out_dir, params)
    check_scenarios(specs, bool(params.base))
    with executor_for(jobs, scheduler) as executor:  # a cluster is reached before any write
        write_sweep_file(out_dir, params)
        broken = damaged(Path(out_dir), specs)
        ran = run_specs(out_dir, specs, executor, "sweep")
    path = write_runs_csv(out_dir, collect_rows(out_dir, specs))
    return SweepSummary(len(specs), len(specs) - ran, ran, path, tuple(broken))
