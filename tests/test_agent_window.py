"""An agent's lockstep window: far-future and stale sensing, plans and controls are refused
and counted, from its very first message. The protocol (agents/protocol.py) is fed directly;
the run control, which the node's Lifecycle handles, goes through a real Zenoh session."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh

from ringmpc.agents.configs import AgentConfig
from ringmpc.agents.node import AgentNode
from ringmpc.agents.protocol import AgentProtocol
from ringmpc.messages import codec
from ringmpc.messages.schemas import NeighborPlan, RunControl, Sensing
from ringmpc.messages.transport import (
    MAX_AHEAD,
    Bus,
    client_config,
    free_loopback_port,
    router_config,
)
from ringmpc.orchestrator.scenario import Scenario, build

RUN = "window"


@pytest.fixture
def bus():
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with zenoh.open(router_config(endpoint)), zenoh.open(client_config(endpoint)) as session:
        b = Bus(session)
        yield b
        b.close(0.0)


def config(from_step=0) -> AgentConfig:
    params = build(Scenario()).params
    return AgentConfig(kind="dmpc-is", neighbors=2, params=params, sat=3, from_step=from_step)


def agent(from_step=0) -> AgentProtocol:
    return AgentProtocol(config(from_step), timer=lambda: 0.0)


def sense(protocol: AgentProtocol, step: int) -> None:
    msg = Sensing(step, 3, np.zeros(6), (2,), np.zeros((1, 6)))
    assert protocol.on_sense(msg, 3, now_s=0.0) == []


def plan(protocol: AgentProtocol, step: int) -> None:
    protocol.on_plan(NeighborPlan(step, 2, np.zeros((64, 6))), 2)


def test_a_fresh_agent_refuses_a_far_future_first_sensing():
    protocol = agent()
    sense(protocol, 5_000_000)
    plan(protocol, 5_000_000)
    assert protocol.pending is None and protocol.rejected == {"sense": 1, "plan": 1}
    sense(protocol, 0)
    assert protocol.pending is not None and protocol.pending.step == 0


def test_a_restarted_agent_accepts_its_restart_step_and_nothing_far_from_it():
    protocol = agent(from_step=300)
    for step in (299, 300 + MAX_AHEAD):
        sense(protocol, step)
    assert protocol.pending is None and protocol.rejected["sense"] == 2
    sense(protocol, 300)
    assert protocol.pending.step == 300


def test_a_lagging_agent_skips_ahead_to_the_plants_step():
    protocol = agent()
    sense(protocol, 0)
    sense(protocol, 7)  # the plant went on without us
    assert protocol.pending.step == 7 and protocol.counts["skipped"] == 1
    sense(protocol, 6)
    assert protocol.rejected["sense"] == 1, "and never back"


def test_controls_outside_the_window_are_refused(bus):
    node = AgentNode(bus, RUN, config(from_step=300))
    node.life.declare()
    for step in (5, 300 + MAX_AHEAD + 5):
        node.life.handle("control", codec.encode(RunControl(step, "stop")))
    assert not node.life.stopping and node.bus.rejected["control"] == 2
    node.life.handle("control", codec.encode(RunControl(300, "deorbit", sats=(3,))))
    assert node.life.stopping and node.life.deorbited_at == 300


def test_an_agent_frozen_past_the_window_catches_up_with_the_plant():
    protocol = agent()
    sense(protocol, 0)
    far = 1 + MAX_AHEAD + 57  # the plant ran on while we were stopped
    sense(protocol, far)
    assert protocol.rejected["sense"] == 1, "one far step alone may be a stray message"
    sense(protocol, far + 1)  # the next one in sequence: it is the plant
    assert protocol.pending.step == far + 1 and protocol.counts["caught_up"] == 1


def test_stray_far_steps_out_of_sequence_do_not_move_the_agent():
    protocol = agent()
    sense(protocol, 0)
    for step in (5_000_000, 7_123_456, 5_000_002, 9_999_999):
        sense(protocol, step)
    assert protocol.pending.step == 0 and protocol.rejected["sense"] == 4


def test_a_fresh_agent_does_not_catch_up_on_its_own():
    protocol = agent()
    for step in (5_000_000, 5_000_001):
        sense(protocol, step)
    assert protocol.pending is None and protocol.rejected["sense"] == 2
