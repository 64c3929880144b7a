"""Fault campaigns: random fault schedules drawn by hypothesis and flown on small real swarms
(OS processes over loopback Zenoh): scheduled crashes with and without restarts, link cuts,
partitions, dropped links, router restarts, a process SIGKILLed at a random step and the run
folder's disk filling up at a random step (a real tmpfs; it needs root). Whatever the draw,
every campaign must hold these invariants:

- the run ends within END_BOUND_S;
- it writes a result.json that is strict JSON and validates against the shipped schema
  (tests/result_check.py), in the run folder or where the one-line error says it went;
- every fault is counted once: scheduled crashes and the killed agent in the crash counters,
  restarts answered or missed, router restarts, the unplanned death named in ``deaths``;
- nothing of the run is left running, and its router port is closed;
- no traceback on any stream: the orchestrator's stdout and stderr, every node's log.

The draws are the same on every run (derandomized) so that CI is reproducible;
``RINGMPC_CAMPAIGNS=N`` flies N fresh random ones instead."""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ringmpc.orchestrator.sim.results import WriteError
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions, run_swarm
from tests.result_check import valid_result
from tests.test_full_disk import mount_tmpfs
from tests.test_swarm import kill_all, port_open, processes_with, small

STEPS = 30
SATS, GONE = 8, (2, 5)
SURVIVORS = [s for s in range(SATS) if s not in GONE]
DEADLINE_S = 2.0  # a step's commands: a lost one costs this much
END_BOUND_S = 120.0  # the worst draw: start-up, router restarts, a full disk's ending
FRESH = int(os.environ.get("RINGMPC_CAMPAIGNS", "0"))
CAMPAIGNS = FRESH or 8


@st.composite
def campaigns(draw) -> dict:
    """A fault schedule on the 8-satellite ring (6 survivors) over STEPS steps."""
    kind = draw(st.sampled_from(["dmpc-is", "fd-mpc"]))  # crashes need a local controller
    crashed = draw(st.lists(st.sampled_from(SURVIVORS), max_size=2, unique=True))
    crashes = []
    for sat in crashed:
        at = draw(st.integers(3, STEPS - 6))
        restart = draw(st.none() | st.integers(at + 2, STEPS - 2))
        crashes.append([sat, at] if restart is None else [sat, at, restart])
    cuts = []
    for _ in range(draw(st.integers(0, 2))):
        a, b = draw(st.lists(st.sampled_from(SURVIVORS), min_size=2, max_size=2, unique=True))
        first = draw(st.integers(1, STEPS - 3))
        cuts.append([a, b, first, draw(st.integers(first, STEPS - 1))])
    partitions = []
    if draw(st.booleans()):
        first = draw(st.integers(1, STEPS - 3))
        ids = draw(st.lists(st.sampled_from(SURVIVORS), min_size=1, max_size=2, unique=True))
        partitions.append([first, draw(st.integers(first, STEPS - 1)), *ids])
    free = [s for s in SURVIVORS if s not in crashed]
    victim = draw(st.none() | st.sampled_from(["plant", *(f"agent-{s}" for s in free)]))
    return {
        "kind": kind,
        "crashes": crashes,
        "link_cuts": cuts,
        "partitions": partitions,
        "link_drop": draw(st.sampled_from([0.0, 0.1, 0.3])),
        "router_restarts": draw(st.lists(st.integers(4, STEPS - 4), max_size=1)),
        "kill": None if victim is None else (victim, draw(st.integers(3, STEPS - 3))),
        "disk_full_at": draw(st.none() | st.integers(2, STEPS - 2)),
    }


class Actions(threading.Thread):
    """The campaign's outside faults, each at its step: SIGKILL a child, fill the disk."""

    def __init__(self, swarm, actions: list[tuple[int, str | None, object]]):
        super().__init__(daemon=True)
        self.swarm, self.actions = swarm, sorted(actions, key=lambda a: a[0])
        self.done: list[str] = []
        self.quit = threading.Event()

    def run(self) -> None:
        pending = list(self.actions)
        while pending and not self.quit.is_set():
            step, name, act = pending[0]
            child = self.swarm.children.named(name) if name else [None]
            if self.swarm.last_truth_step >= step and child:
                act(child[0])
                self.done.append(f"{name or 'disk'}@{self.swarm.last_truth_step}")
                pending.pop(0)
            time.sleep(0.005)


def fill(folder: Path) -> None:
    """Fill the file system under ``folder`` to its last byte."""
    block = b"\0" * (1 << 16)
    with open(folder / "filler", "wb", buffering=0) as fh:
        try:
            while True:
                fh.write(block)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC


def sigkill(child) -> None:
    child.proc.send_signal(signal.SIGKILL)


def tracebacks(out: Path, streams: str) -> list[str]:
    found = [f"<orchestrator>: {streams[:400]}"] if "Traceback" in streams else []
    for log in sorted(out.rglob("*.log")) if out.exists() else ():
        try:
            text = log.read_text(errors="replace")
        except OSError:
            continue
        if "Traceback" in text:
            found.append(f"{log.name}: {text[text.index('Traceback') :][:400]}")
    return found


@pytest.mark.swarm
@settings(
    max_examples=CAMPAIGNS,
    derandomize=not FRESH,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(campaign=campaigns())
def test_a_random_fault_campaign_keeps_every_invariant(campaign, tmp_path_factory, capfd):
    base = tmp_path_factory.mktemp("campaign")
    if campaign["disk_full_at"] is not None:
        if os.geteuid() != 0:
            pytest.skip("a disk that fills up needs a tmpfs: root")
        mount_tmpfs(base / "disk", 64 << 20)
        out = base / "disk" / "swarm"
    else:
        out = base / "swarm"
    fields = {
        "faults." + k: campaign[k]
        for k in ("crashes", "link_cuts", "partitions", "link_drop", "router_restarts")
    }
    scenario = small(campaign["kind"], steps=STEPS, sats=SATS, ids=GONE).with_fields(fields)
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none", deadline_s=DEADLINE_S))
    actions = []
    if campaign["kill"] is not None:
        victim, at = campaign["kill"]
        actions.append((at, victim, sigkill))
    if campaign["disk_full_at"] is not None:
        actions.append((campaign["disk_full_at"], None, lambda _: fill(base / "disk")))
    watcher = Actions(swarm, actions)
    failure, result, kept = None, None, None
    capfd.readouterr()
    t0 = time.monotonic()
    watcher.start()
    try:
        try:
            result = run_swarm(scenario, out, swarm.options, swarm=swarm)
        except (WriteError, OSError) as exc:  # only a full disk may end it so
            failure = str(exc)
        took_s = time.monotonic() - t0
        left = processes_with(swarm.run_id)
        port = int(swarm.endpoint.rsplit(":", 1)[1]) if swarm.endpoint else None
        streams = "".join(capfd.readouterr())
        found = tracebacks(out, streams)
        if (out / "result.json").exists():  # read before the tmpfs goes
            kept = valid_result(out)
        elif failure is not None:
            kept = _rescued(failure)
    finally:
        watcher.quit.set()
        watcher.join(5)
        kill_all(processes_with(swarm.run_id))
        if campaign["disk_full_at"] is not None:
            subprocess.run(["umount", "-l", str(base / "disk")], check=False)
    _log(campaign | {"acted": watcher.done, "took_s": round(took_s, 1),
                     "ended": failure or (result or {}).get("status")})  # fmt: skip
    assert took_s < END_BOUND_S, f"{took_s:.0f} s"
    assert left == [], f"left running: {left}"
    assert port is None or not port_open(port), "the router's port is still open"
    assert found == []
    if failure is not None:
        assert campaign["disk_full_at"] is not None, failure
        assert "\n" not in failure and "No space left on device" in failure, failure
    assert kept is not None, f"no result.json anywhere: {failure}"
    if result is not None:
        assert kept == result
    counted_once(campaign, kept, watcher.done)


def _log(row: dict) -> None:
    """RINGMPC_CAMPAIGN_LOG=FILE: a JSON line per campaign (what it drew, how it ended)."""
    path = os.environ.get("RINGMPC_CAMPAIGN_LOG")
    if path:
        with open(path, "a") as fh:
            fh.write(json.dumps(row) + "\n")


def _rescued(failure: str) -> dict:
    """A full run folder: the result went to the temporary folder, the error says where."""
    where = re.search(r"the result went to (\S+result\.json)", failure)
    assert where, f"no result.json and no word of where it went: {failure}"
    path = Path(where.group(1))
    try:
        return valid_result(path)
    finally:
        shutil.rmtree(path.parent, ignore_errors=True)


def counted_once(campaign: dict, result: dict, acted: list[str]) -> None:
    """Each fault in its counter once (a fault at the run's last step or two may or may not
    have been reached: those are allowed either way)."""
    end = result["steps"]
    totals, faults = result["faults"]["total"], result["faults"]
    killed = [a for a in acted if a.startswith("agent-")]
    deaths = result.get("deaths", [])
    plant_killed = any(a.startswith("plant") for a in acted)

    def between(count: int, events: list[int], name: str) -> None:
        surely = sum(s < end - 1 for s in events)
        maybe = sum(s <= end + 1 for s in events)
        assert surely <= count <= maybe, f"{name}: {count} for {events} in {end} steps"

    crashes = [c[1] for c in campaign["crashes"]]  # the orchestrator's counts: always known
    unplanned = sum(len(d["satellites"]) for d in deaths)
    between(totals["crashes"] - unplanned, crashes, "crashes")
    between(faults["router_restarts"], campaign["router_restarts"], "router restarts")
    if result.get("traces_from"):  # the plant's traces lost: what it alone counted is null
        assert totals["restarts"] is None and totals["deadline_misses"] is None
        assert faults["restarts_missed"] is None
    else:
        restarts = [c[2] for c in campaign["crashes"] if len(c) == 3]
        between(totals["restarts"] + faults["restarts_missed"], restarts, "restarts")
    ours = [d for d in deaths if d["exit"] == "killed by SIGKILL"]
    others = [d for d in deaths if d not in ours]
    if campaign["disk_full_at"] is None:  # else a node that could not write may end so
        assert others == [], others
    for death in others:
        assert death["exit"].startswith("exited with status"), death
    if killed:
        (death,) = ours
        assert death["role"] == "agent" and death["process"] == killed[0].split("@")[0]
        assert death["satellites"] == [int(death["process"].removeprefix("agent-"))]
        assert result["status"].startswith(f"failed: {death['process']} killed by SIGKILL")
    elif plant_killed:
        (death,) = ours
        assert death["role"] == "plant" and death["satellites"] == []
        assert result["status"] == "plant killed by SIGKILL", result["status"]
    else:
        assert ours == [], ours
