"""Faults injected live (`ringmpc inject`, plant/injections.py): each check and its one line,
the schedule they write, drop windows' draws, and a real swarm that takes them over its router,
records them and replays bit for bit as the in-process run of its replay.toml."""

from __future__ import annotations

import json
import math
import os
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ringmpc.messages.links import LinkFaults, LinkSchedule
from ringmpc.messages.names import ControlAction, InjectAction, Role
from ringmpc.messages.schemas import NOW, Injection
from ringmpc.orchestrator.cli import inject as cli
from ringmpc.orchestrator.scenario import Scenario, as_built, load_scenario
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.live import RUN_CARD
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions
from ringmpc.plant.events import Crash, RunEvents
from ringmpc.plant.injections import LiveFaults, RunState
from ringmpc.plant.protocol import PlantProtocol, PutSense
from tests.cli_main import ringmpc_in_process, ringmpc_process
from tests.swarm_equal import assert_traces_equal
from tests.swarm_watch import run_beside
from tests.test_viewer import read_recording

A = InjectAction
RING = frozenset(range(7))  # satellites 0..6 of 8 (7 deorbited at the start), p = 2
SENSED = {i: ((i - 1) % 7, (i + 1) % 7) for i in range(7)}


NO_EVENTS, NO_SCHEDULE = RunEvents(), LinkSchedule()


def live(schedule=NO_SCHEDULE, events=NO_EVENTS, local=True, alone=True) -> LiveFaults:
    return LiveFaults(schedule, events, steps=100, satellites=8, local=local, alone=alone)


def take(faults: LiveFaults, action, sats=(), step=NOW, boundary=10, **values):
    return faults.take(Injection(step, action, tuple(sats), **values),
                       RunState(boundary, RING, SENSED))  # fmt: skip


# Checks: each refusal named in one line ----------------------------------------------------

REFUSALS = [
    (A.CUT, (3, 99), {}, "no satellite 99: the ring has 0..7"),
    (A.CUT, (3, 7), {}, "satellite 7 is not in the ring at step 10"),
    (A.CUT, (0, 3), {}, "no link 0 -> 3: they are not neighbors (0 senses 6, 1)"),
    (A.CUT, (3, 3), {}, "a link joins two satellites"),
    (A.CUT, (3,), {}, "cut takes 2 satellites, got 1"),
    (A.RESTORE, (3, 4), {}, "no cut of 3 -> 4 in force at step 10"),
    (A.PARTITION, tuple(range(7)), {}, "a partition of all 7 satellites of the ring cuts off"),
    (A.PARTITION, (), {}, "a partition names the satellites it cuts off"),
    (A.HEAL, (), {}, "no partition in force at step 10"),
    (A.DROP, (), {"drop": 1.5}, "drop must be in (0, 1], got 1.5"),
    (A.DROP, (), {"drop": 0.9, "burst_steps": 2.0, "burst_loss": 0.5}, "must be <= 0.3333"),
    (A.DROP_STOP, (), {}, "no drop window in force at step 10"),
    (A.RESTART, (4,), {}, "satellite 4's agent is not down for good"),
    (A.CRASH, (4, 5), {}, "crash takes 1 satellite, got 2"),
]


@pytest.mark.parametrize(("action", "sats", "values", "why"), REFUSALS,
                         ids=[f"{r[0]}-{r[3][:24]}" for r in REFUSALS])  # fmt: skip
def test_a_bad_injection_is_refused_with_one_line_and_changes_nothing(action, sats, values, why):
    faults = live()
    reply = take(faults, action, sats, **values)
    assert not reply.accepted and why in reply.text and "\n" not in reply.text
    assert reply.text.startswith("refused: ") and reply.step == 10
    assert faults.schedule == LinkSchedule() and faults.events == RunEvents()
    assert faults.refused[-1][2] in reply.text and not faults.accepted


def test_steps_in_the_past_or_after_the_last_are_refused():
    faults = live()
    assert "step 9 is past: the swarm is at step 10" in take(faults, A.CUT, (3, 4), 9).text
    assert "step 100 is after the run's last step, 99" in take(faults, A.CUT, (3, 4), 100).text
    assert take(faults, A.CUT, (3, 4), 99).accepted  # the last step is still a step


def test_crashes_are_refused_where_the_run_cannot_take_them():
    crashed = live(events=RunEvents(crashes=(Crash(4, 5),)))
    assert "crashed already, at step 5" in take(crashed, A.CRASH, (4,)).text
    assert "crashes or deorbits, not both" in take(crashed, A.DEORBIT, (4,)).text
    leaving = live(events=RunEvents(deorbits=((4, 50),)))
    assert "deorbits at step 50" in take(leaving, A.CRASH, (4,)).text
    assert "CentMPC" in take(live(local=False), A.CRASH, (4,)).text
    assert "--agents-per-process 1" in take(live(alone=False), A.CRASH, (4,)).text
    later = live(events=RunEvents(crashes=(Crash(4, 30),)))
    assert "crashes at step 30: a restart comes after" in take(later, A.RESTART, (4,)).text
    assert "deorbit takes effect from step 1" in take(live(), A.DEORBIT, (4,), boundary=0).text


def test_a_deorbit_must_leave_two_satellites():
    faults = live(events=RunEvents(deorbits=tuple((s, 5) for s in range(5))))
    assert "at least 2 satellites" in take(faults, A.DEORBIT, (5,)).text


# Applying: the scenario's own rows, ended or added ----------------------------------------


def test_a_cut_lasts_to_the_last_step_until_restored_and_a_restore_ends_it_before_its_step():
    faults = live(LinkSchedule(cuts=((3, 4, 2, 60), (4, 3, 2, 60))))
    assert "3 -> 4 is cut already at step 10" in take(faults, A.CUT, (3, 4)).text
    assert take(faults, A.RESTORE, (3, 4), 20).text == "accepted: restore 3 -> 4 from step 20"
    assert faults.schedule.cuts == ((3, 4, 2, 19), (4, 3, 2, 60)), "the other way stays cut"
    reply = take(faults, A.CUT, (3, 4), 30)
    assert reply.accepted and reply.step == 30 and faults.schedule.cuts[-1] == (3, 4, 30, 99)
    take(faults, A.RESTORE, (3, 4), 30)  # a cut restored at its first step never was
    assert faults.schedule.cuts == ((3, 4, 2, 19), (4, 3, 2, 60))
    assert faults.links_changed and faults.announced == faults.schedule


def test_partitions_drop_windows_and_the_agents_events_are_written_as_the_scenario_would():
    faults = live()
    for action, sats, step, values in [
        (A.PARTITION, (5, 1), NOW, {}), (A.HEAL, (), 40, {}),
        (A.DROP, (), 12, {"drop": 0.3}), (A.DROP, (), 12, {"drop": 0.2, "burst_steps": 4.0}),
        (A.DROP_STOP, (), 50, {}), (A.CRASH, (2,), 15, {}), (A.RESTART, (2,), 25, {}),
        (A.DEORBIT, (6,), 70, {}),
    ]:  # fmt: skip
        assert take(faults, action, sats, step, **values).accepted
    assert faults.schedule.partitions == ((10, 39, 1, 5),)
    assert faults.schedule.windows == ((12, 49, 0.3, 0.0, 1.0), (12, 49, 0.2, 4.0, 1.0))
    assert faults.events == RunEvents(crashes=(Crash(2, 15, 25),), deorbits=((6, 70),))
    assert faults.as_faults() == {
        "link_cuts": [], "partitions": [[10, 39, 1, 5]],
        "drop_windows": [[12, 49, 0.3], [12, 49, 0.2, 4.0, 1.0]],
        "crashes": [[2, 15, 25]], "deorbits": [[6, 70]],
    }  # fmt: skip
    assert "satellite 6 is not in the ring at step 80" in take(faults, A.CUT, (6, 0), 80).text


def test_the_plant_takes_an_injection_before_its_first_step_and_every_sensing_carries_it():
    """Before step 0 the links that exist are those the first sensing will name; from its
    step every sensing carries the schedule, and the notice goes out at once."""
    run = as_built(ring8(steps=50))
    plant = PlantProtocol(run.world, math.inf, math.inf, time.perf_counter)
    reply, notices = plant.on_inject(Injection(NOW, A.CUT, (3, 4)))
    assert reply.accepted and reply.step == 0, reply
    (notice,) = notices
    assert notice.message.action == ControlAction.INJECTED
    assert notice.message.injection == Injection(0, A.CUT, (3, 4))
    for sat in plant.ids:
        plant.on_presence(Role.AGENT, sat, appeared=True, alive=True)
    sensings = [p.message for p in plant.poll(0.0) if isinstance(p, PutSense)]
    assert len(sensings) == 7
    assert all(m.link_schedule == LinkSchedule(cuts=((3, 4, 0, 49),)) for m in sensings)
    reply, _ = plant.on_inject(Injection(NOW, A.CUT, (0, 4)))
    assert reply.text == "refused: no link 0 -> 4: they are not neighbors (0 senses 1, 6)"
    assert plant.injections()["refused"][0]["came_at_step"] == 1


# Drop windows (messages/links.py) -----------------------------------------------------------

PAIRS = [(s, r) for s in range(12) for r in range(12) if s != r]


def loss_share(faults: LinkFaults, steps) -> float:
    return float(np.mean([faults.dropped(s, r, k) for s, r in PAIRS for k in steps]))


@pytest.mark.parametrize("burst_steps", [0.0, 4.0])
def test_a_drop_window_drops_its_rate_inside_and_nothing_outside(burst_steps):
    faults = LinkFaults(seed=3, windows=((100, 399, 0.3, burst_steps, 1.0),))
    inside = loss_share(faults, range(100, 400))  # 132 links x 300 steps
    assert abs(inside - 0.3) < 0.02, inside
    assert loss_share(faults, [*range(0, 100), *range(400, 450)]) == 0.0


def test_bursts_come_in_runs_of_their_mean_length():
    faults = LinkFaults(seed=5, windows=((0, 1999, 0.25, 8.0, 1.0),))
    lost = np.array([faults.dropped(1, 2, k) for k in range(2000)], dtype=int)
    edges = np.flatnonzero(np.diff(np.r_[0, lost, 0]))
    runs = edges[1::2] - edges[::2]
    assert 5.0 < runs.mean() < 11.0, runs.mean()  # geometric with mean 8


def test_a_window_ended_early_leaves_every_other_windows_draws_as_they_were():
    """The replay's schedule drops a window that never started (a drop-stop at its first step):
    the windows after it keep their draws, as the live run had them."""
    keep = (10, 99, 0.4, 0.0, 1.0)
    both = LinkFaults(seed=1, windows=((50, 99, 0.5, 3.0, 1.0), keep))
    alone = LinkFaults(seed=1, windows=(keep,))
    steps = range(10, 50)  # the first window is not in force here
    assert [both.dropped(s, r, k) for s, r in PAIRS for k in steps] == [
        alone.dropped(s, r, k) for s, r in PAIRS for k in steps
    ]


def test_a_window_composes_with_the_scenarios_own_drops_and_keeps_them_as_they_were():
    base = LinkFaults(seed=2, drop=0.2)
    composed = LinkFaults(seed=2, drop=0.2, windows=((0, 99, 0.5, 0.0, 1.0),))
    base_lost = [base.dropped(s, r, k) for s, r in PAIRS for k in range(100)]
    both_lost = [composed.dropped(s, r, k) for s, r in PAIRS for k in range(100)]
    assert all(b for a, b in zip(base_lost, both_lost, strict=True) if a)
    assert abs(np.mean(both_lost) - (1 - 0.8 * 0.5)) < 0.02


# The command's own checks --------------------------------------------------------------------


def test_the_command_refuses_what_it_cannot_ask_with_one_line(tmp_path):
    assert cli.wanted(cli.build_args(str(tmp_path), "drop", "0.3")).drop == 0.3
    with pytest.raises(cli.InjectError, match="expected cut SENDER RECEIVER, got 3"):
        cli.wanted(cli.build_args(str(tmp_path), "cut", "3"))
    with pytest.raises(cli.InjectError, match="expected drop P, got x"):
        cli.wanted(cli.build_args(str(tmp_path), "drop", "x"))
    with pytest.raises(cli.InjectError, match="no live.json, no swarm runs there"):
        cli.target(cli.build_args(str(tmp_path), "heal"))
    with pytest.raises(cli.InjectError, match="give its router with --connect"):
        cli.target(cli.build_args("r1-abc", "heal"))
    proc = ringmpc_in_process("inject", str(tmp_path), "heal")
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1, proc.stderr
    assert "no live.json" in proc.stderr and "Traceback" not in proc.stderr


# A real swarm -------------------------------------------------------------------------------


def ring8(steps: int) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=8, deorbit_ids=[7], deorbit=1)
        .replace("run", steps=steps)
    )


ACCEPTED = re.compile(r"^accepted: .* (now|from step (\d+))$")


class Operator(threading.Thread):
    """Injects into ``swarm`` once its run card is there: ``plan(self)`` does the asking."""

    def __init__(self, swarm: Swarm, plan, timeout_s: float = 60.0):
        super().__init__(daemon=True)
        self.swarm, self.plan, self.timeout_s = swarm, plan, timeout_s
        self.replies: list[tuple[str, int, str]] = []  # (what was asked, exit status, line)
        self.error: BaseException | None = None

    def card(self) -> Path:
        return self.swarm.out_dir / RUN_CARD

    def run(self) -> None:
        until = time.monotonic() + self.timeout_s
        while not self.card().exists() and time.monotonic() < until:
            time.sleep(0.02)
        try:
            self.plan(self)
        except BaseException as exc:  # shown by the test, not lost in the thread
            self.error = exc

    def ask(self, *args: str, credentials: Path | None = None, timeout_s: float = 5.0) -> str:
        """One injection through the command's own functions, on our own Zenoh session."""
        parsed = cli.build_args(str(self.swarm.out_dir), *args)
        if credentials is not None:
            parsed.credentials = credentials
        parsed.timeout_s = timeout_s
        try:
            run_id, connect, creds = cli.target(parsed)
            reply = cli.ask(run_id, connect, cli.credentials(creds), cli.wanted(parsed), timeout_s)
            line, code = reply.text, 0 if reply.accepted else 1
        except cli.InjectError as exc:
            line, code = f"error: {exc}", 1
        self.replies.append((" ".join(args), code, line))
        return line


def step_of(line: str) -> int:
    return int(re.search(r"from step (\d+)", line).group(1))


@pytest.mark.swarm
def test_a_swarm_takes_faults_live_records_them_and_its_replay_flies_it_bit_for_bit(tmp_path):
    """A cut (by the real command, now) and a drop rate, then at later steps a restore, a
    partition healed, a crash and restart, a deorbit and the drop stopped; six refused. The
    swarm runs on, result.json holds each with its step, Rerun has each on its timeline,
    and `ringmpc run --scenario replay.toml` flies the same steps bit for bit."""
    scenario = ring8(steps=1000)
    swarm = Swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="save"))

    def plan(op: Operator) -> None:
        until = time.monotonic() + 60
        while op.swarm.last_truth_step < 2 and time.monotonic() < until:
            time.sleep(0.02)  # stepping: step 0 is past (a refusal below needs one)
        proc = ringmpc_process("inject", str(op.swarm.out_dir), "cut", "3", "4", timeout=60)
        op.replies.append(("cut 3 4", proc.returncode, proc.stdout.strip()))
        assert proc.returncode == 0 and proc.stdout.startswith("ringmpc inject: accepted: cut 3"), (
            proc
        )
        b = step_of(op.ask("drop", "0.3", "--burst", "4"))
        for args in (
            ["cut", "3", "99"],
            ["cut", "0", "3"],
            ["restore", "3", "4", "--at", "0"],
            ["restart", "5"],
            ["heal"],
            ["cut", "2", "3", "--at", "5000"],
        ):
            op.ask(*args)  # fmt: skip
        base = b + 100
        for args, at in ((["restore", "3", "4"], base), (["partition", "1", "2"], base + 20),
                         (["crash", "5"], base + 20), (["heal"], base + 60),
                         (["restart", "5"], base + 80), (["deorbit", "6"], base + 100),
                         (["drop-stop"], base + 120)):  # fmt: skip
            op.ask(*args, "--at", str(at))

    operator = Operator(swarm, plan)
    result = run_beside(swarm, operator, join_s=60)
    assert operator.error is None, operator.error
    assert result["complete"] is True and result["messaging"]["status"] == "complete"
    codes = [code for _, code, _ in operator.replies]
    assert codes == [0, 0] + [1] * 6 + [0] * 7, operator.replies
    refused = [line for _, code, line in operator.replies if code]
    for why, line in zip(["no satellite 99", "no link 0 -> 3: they are not neighbors",
                          "step 0 is past", "satellite 5's agent is not down",
                          "no partition in force", "step 5000 is after the run's last step"],
                         refused, strict=True):  # fmt: skip
        assert why in line, line

    injected = result["injections"]
    assert [a["action"] for a in injected["accepted"]] == [
        A.CUT,
        A.DROP,
        A.RESTORE,
        A.PARTITION,
        A.CRASH,
        A.HEAL,
        A.RESTART,
        A.DEORBIT,
        A.DROP_STOP,
    ]
    assert [r["why"] for r in injected["refused"]] == [line.removeprefix("refused: ")
                                                      for line in refused]  # fmt: skip
    steps = [a["step"] for a in injected["accepted"]]
    assert all(a["came_at_step"] <= a["step"] for a in injected["accepted"])
    assert result["faults"]["total"]["crashes"] == 1 and result["faults"]["total"]["restarts"] == 1
    assert [6, steps[7]] in result["deorbited_mid_run"]
    assert not (swarm.out_dir / RUN_CARD).exists(), "the run card goes with the run"

    replay = load_scenario(Path(injected["replay"]))
    assert replay.faults.crashes == [[5, steps[4], steps[6]]]
    expected = run_in_process(replay).traces
    assert_traces_equal(swarm.out_dir, expected)
    assert result["faults"]["total"]["dropped"] > 0

    events = read_recording(swarm.out_dir / "recording.rrd")["/events/injected"]
    text = next(n for n in events["columns"] if n.endswith("text"))
    logged = dict(zip(events["steps"], [t[0] for t in events["columns"][text]], strict=False))
    assert sorted(events["steps"]) == sorted(steps)
    assert logged[steps[0]] == injected["accepted"][0]["text"]


@pytest.mark.swarm
def test_a_secured_swarm_takes_injections_from_its_operator_only(tmp_path):
    """The run's operator (its live.json's credentials) is answered; a wrong password is not
    admitted, and an agent's own user is denied by the router's access control."""
    swarm = Swarm(ring8(steps=1000), tmp_path / "swarm", SwarmOptions(viewer="none", secure=True))

    def plan(op: Operator) -> None:
        card = json.loads(op.card().read_text())
        assert card["operator_env"] and os.stat(card["operator_env"]).st_mode & 0o077 == 0
        op.ask("cut", "3", "4")
        wrong = tmp_path / "wrong.env"
        wrong.write_text("RINGMPC_ZENOH_USER=operator\nRINGMPC_ZENOH_PASSWORD=guess\n")
        op.ask("cut", "3", "4", credentials=wrong, timeout_s=2.0)
        agent = tmp_path / "agent.env"
        agent.write_text("".join(f"{k}={v}\n" for k, v in
                                 op.swarm.credentials.env_for("agent-3").items()))  # fmt: skip
        op.ask("cut", "3", "4", credentials=agent, timeout_s=2.0)

    operator = Operator(swarm, plan)
    result = run_beside(swarm, operator, join_s=60)
    assert operator.error is None, operator.error
    (_, c3, ok), (_, c1, wrong), (_, c2, agent) = operator.replies
    assert c1 == 1 and "did not admit us as 'operator'" in wrong
    assert c2 == 1 and "not its operator's" in agent
    assert c3 == 0 and ok.startswith("accepted: cut 3 -> 4"), ok
    assert result["complete"] is True
    assert [a["action"] for a in result["injections"]["accepted"]] == [A.CUT]
    assert not os.path.exists(swarm.secured.dir), "the operator's credentials go with the run"
