"""The swarm against the in-process run: one scenario flown both ways, traces equal to the bit."""

from __future__ import annotations

import numpy as np

from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.sim.runner import run_in_process

TRACES = ("eci_m", "accel_rtn_m_s2", "setpoint")


def swarm_matches_run(scenario: Scenario, tmp_path, traces=TRACES):
    """Fly ``scenario`` as a swarm (one process per spacecraft, no viewer) and in process;
    assert the ``traces`` equal bit for bit and the swarm complete. Returns (the swarm's
    result, the in-process run's output)."""
    from ringmpc.messages.names import ViewerMode
    from ringmpc.orchestrator.swarm.nodes import SwarmOptions
    from ringmpc.orchestrator.swarm.supervisor import run_swarm
    from ringmpc.plant.trace_file import load_traces

    expected = run_in_process(build(scenario))
    result = run_swarm(scenario, tmp_path, SwarmOptions(viewer=ViewerMode.NONE))
    got, _ = load_traces(tmp_path / "swarm_traces.npz")
    assert result["complete"]
    for name in traces:
        assert np.array_equal(getattr(got, name), getattr(expected.traces, name)), name
    return result, expected
