"""The swarm against the in-process run: one scenario flown both ways, traces equal to the bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.sim.runner import run_in_process

TRACES = ("eci_m", "accel_rtn_m_s2", "setpoint")


def assert_traces_equal(run_dir: Path, expected, traces=TRACES):
    """Assert that the swarm traces in ``run_dir`` equal ``expected`` (the in-process run's
    traces) bit for bit in each of ``traces``; returns the swarm's (traces, meta), as
    ``load_traces`` does."""
    from ringmpc.plant.trace_file import load_traces

    got, meta = load_traces(Path(run_dir) / "swarm_traces.npz")
    for name in traces:
        assert np.array_equal(getattr(got, name), getattr(expected, name), equal_nan=True), name
    return got, meta


def swarm_matches_run(scenario: Scenario, tmp_path, traces=TRACES):
    """Fly ``scenario`` as a swarm (one process per spacecraft, no viewer) and in process;
    assert the ``traces`` equal bit for bit and the swarm complete. Returns (the swarm's
    result, the in-process run's output)."""
    from ringmpc.messages.names import ViewerMode
    from ringmpc.orchestrator.swarm.nodes import SwarmOptions
    from ringmpc.orchestrator.swarm.supervisor import run_swarm

    expected = run_in_process(build(scenario))
    result = run_swarm(scenario, tmp_path, SwarmOptions(viewer=ViewerMode.NONE))
    assert result["complete"]
    assert_traces_equal(tmp_path, expected.traces, traces)
    return result, expected
