"""What a run gives, in process or as a swarm: its own module, free of solvers, so that what
writes a swarm's result (orchestrator.sim.results, orchestrator.swarm.result) loads no solver
once the swarm is over (docs/PERFORMANCE.md, "The command's end")."""

from __future__ import annotations

from dataclasses import dataclass

from ringmpc.orchestrator.scenario import Built, Scenario
from ringmpc.plant.record import Traces


@dataclass
class RunOutput:
    run: Built  # what was flown (orchestrator/scenario/build.py)
    deorbited: list[int]
    traces: Traces
    wall_time_s: float
    rhs_evaluations: int
    faults: dict | None = None  # per satellite fault counters (see messages.links)
    run_faults: dict | None = None  # run-wide ones (the swarm: router restarts, re-asks)

    @property
    def scenario(self) -> Scenario:
        return self.run.scenario
