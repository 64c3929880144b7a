"""Over 10 000 hostile messages on every key kind against a running swarm (real processes,
loopback): every one is rejected and counted by the node that received it, and the run is
the in-process run bit for bit."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zenoh

from ringmpc.messages import keys
from ringmpc.messages.schemas import Truth
from ringmpc.messages.transport import Bus, client_config, next_event
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions
from tests.hostile import MUTATIONS, payload
from tests.swarm_equal import assert_traces_equal
from tests.swarm_watch import run_beside
from tests.test_swarm import small

pytestmark = pytest.mark.swarm  # every test here starts processes

KINDS = ("sense", "plan", "cmd", "truth", "control", "stats")
NO_STEP_WINDOW = {("stats", "stale"), ("stats", "future")}  # end-of-run reports: any step


class Flood(threading.Thread):
    """Waits for step 5, then puts ``total`` hostile messages round-robin over key kinds,
    mutations and satellites, counting what each receiver should reject."""

    def __init__(self, swarm: Swarm, sats: list[int], total: int):
        super().__init__(daemon=True)
        self.swarm, self.sats, self.total = swarm, sats, total
        self.sent = {kind: 0 for kind in KINDS}
        self.to_agent = dict.fromkeys(sats, 0)  # sense + plans + control each agent gets
        self.started_at = self.finished_at = -1  # steps
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # reported by the test
            self.error = exc

    def _run(self) -> None:
        while not self.swarm.endpoint:
            time.sleep(0.01)
        run, rng = self.swarm.run_id, np.random.default_rng(7)
        with zenoh.open(client_config(self.swarm.endpoint)) as session:
            bus = Bus(session)
            bus.subscribe(keys.truth(run), "truth")
            step = -1
            while step < 5:
                event = next_event(bus, 30.0)
                assert event is not None, "the swarm never reached step 5"
                msg = bus.decode(event[2], Truth, "truth")
                step = max(step, msg.step if msg is not None else -1)
            self.started_at = step
            for n in range(self.total):
                kind = KINDS[n % len(KINDS)]
                mutation = MUTATIONS[(n // len(KINDS)) % len(MUTATIONS)]
                if (kind, mutation) in NO_STEP_WINDOW:
                    mutation = "random"
                sat = self.sats[(n // 60) % len(self.sats)]
                other = self.sats[(n // 60 + 1) % len(self.sats)]
                data = payload(kind, mutation, rng, step, sat, other, self.sats)
                key = {
                    "sense": keys.sense(run, sat),
                    "plan": keys.plan(run, other, [sat]),
                    "cmd": keys.command(run, sat),
                    "truth": keys.truth(run),
                    "control": keys.control(run),
                    "stats": keys.stats(run, "agent", sat),
                }[kind]
                session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)
                self.sent[kind] += 1
                if n % 20 == 19:
                    time.sleep(0.002)  # a flood, not a congestion test: no queue fills up
                if kind in ("sense", "plan"):
                    self.to_agent[sat] += 1
                elif kind == "control":
                    for s in self.sats:
                        self.to_agent[s] += 1
            while (event := next_event(bus, 0.0)) is not None:  # where the run is now
                msg = bus.decode(event[2], Truth, "truth")  # (our own hostile ones too)
                if msg is not None and 0 < msg.step - step <= 2:
                    step = msg.step
            self.finished_at = step
            bus.close()


def test_ten_thousand_hostile_messages_are_all_rejected_and_change_nothing(tmp_path):
    # long enough that the flood lands mid-run on a loaded machine (at 200 steps, with a sweep
    # beside it on 2 cores, the run ended before the flood did) and on an idle one (at 400
    # steps an idle 2-core machine ran the swarm to its end within the flood's 1.5 s)
    steps = 1200
    scenario = small("dmpc-is", steps=steps)
    swarm = Swarm(scenario, tmp_path, SwarmOptions(viewer="save"))
    flood = Flood(swarm, scenario.survivor_ids(), total=12_000)
    result = run_beside(swarm, flood, join_s=60)
    assert flood.error is None, flood.error
    assert sum(flood.sent.values()) == 12_000 and min(flood.sent.values()) >= 1000
    assert 5 <= flood.started_at and flood.finished_at < steps, "the flood hit a running swarm"
    assert result["complete"]
    expected = run_in_process(scenario).traces
    assert_traces_equal(tmp_path, expected)

    nodes = result["messaging"]["nodes"]
    for sat in scenario.survivor_ids():
        node = nodes[f"agent-{sat}"]
        rejected = sum(node["rejected"].values())
        # every hostile message that reached the agent was refused and counted; only a reset
        # of its router link (none expected) could have lost some on the way
        exact = rejected == flood.to_agent[sat]
        assert exact or (node["link_events"] > 0 and rejected < flood.to_agent[sat]), (sat, node)
    plant = nodes["plant-0"]
    plant_rejected = (
        sum(plant["rejected"].values()) + plant["foreign_commands"] + plant["late_commands"]
    )
    assert plant_rejected >= flood.sent["cmd"]
    own = result["messaging"]["orchestrator"]["rejected"]
    assert own.get("truth", 0) == flood.sent["truth"] and own.get("stats", 0) == flood.sent["stats"]
    viewer = nodes["viewer-0"]["rejected"]  # it hears truths and plans (no commands: the
    # truth brings what was applied)
    assert "cmd" not in viewer
    assert sum(viewer.values()) >= flood.sent["truth"] + flood.sent["plan"]
    assert result["messaging"]["rejected"] >= 12_000 - flood.sent["truth"] - flood.sent["stats"]
