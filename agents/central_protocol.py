"""CentMPC's ground station as a lockstep protocol, sans I/O: messages and the time in,
commands out.

Per step k it learns from the plant's truth which satellites are in the ring, collects their
sensing for k, solves the joint QP once every one is in, and sends each satellite its command.
Behind the plant (it skipped ahead without us), it decides the newest complete step.
"""

from __future__ import annotations

from collections.abc import Callable

from ringmpc.agents.central import CentralController
from ringmpc.agents.configs import NO_FORCES, OnBoardForces
from ringmpc.agents.feedforward import feed_forward
from ringmpc.agents.params import MpcParams
from ringmpc.agents.protocol import RESEND_EVERY_S, SendCommand, command_for
from ringmpc.messages.names import MessageKind
from ringmpc.messages.schemas import MAX_AHEAD, Sensing, Truth


class CentralProtocol:
    """``timer`` measures the joint solve (seconds, any origin), as AgentProtocol's does."""

    def __init__(
        self, params: MpcParams, neighbors: int, timer: Callable[[], float], planes=(),
        onboard: OnBoardForces = NO_FORCES,
    ):  # fmt: skip
        """``planes``: a Walker shell's satellites by plane (each solved as its own ring);
        ``onboard``: the forces each satellite models and cancels (agents/feedforward.py)."""
        self.controller = CentralController(params, neighbors, planes=planes)
        self.feedforward = feed_forward(onboard, params)
        self.timer = timer
        self.expected: dict[int, tuple[int, ...]] = {}  # step -> ids in the ring (from truth)
        self.sensed: dict[int, dict[int, Sensing]] = {}  # step -> sat -> sensing
        self.last_step = -1
        self.counts = {"steps": 0, "stale": 0, "resent": 0}
        self.rejected: dict[str, int] = {}
        self.last_commands: list[SendCommand] = []  # for a resend
        self.resent_at = -1.0
        self.decisions: dict = {}  # the latest step's, for an in-process observer

    def reject(self, tag: str) -> None:
        self.rejected[tag] = self.rejected.get(tag, 0) + 1

    def on_truth(self, msg: Truth) -> None:
        if self.last_step < msg.step <= self.last_step + MAX_AHEAD:
            self.expected[msg.step] = msg.ids
        elif msg.step > self.last_step:
            self.reject(MessageKind.TRUTH)

    def on_sense(self, msg: Sensing, key_sat: int | None, now_s: float) -> list[SendCommand]:
        if key_sat != msg.sat or msg.step > self.last_step + MAX_AHEAD:
            self.reject(MessageKind.SENSE)
        elif msg.step == self.last_step:
            return self.resend(now_s)  # the plant asks again: our commands may have been lost
        elif msg.step < self.last_step:
            self.counts["stale"] += 1
        else:
            self.sensed.setdefault(msg.step, {})[msg.sat] = msg
        return []

    def poll(self) -> list[SendCommand]:
        """The commands of the newest step whose every ring member's sensing is in."""
        for step in sorted(self.expected, reverse=True):
            ids = self.expected[step]
            got = self.sensed.get(step, {})
            if not set(ids) <= set(got):
                continue
            t0 = self.timer()
            decisions = self.controller.decide_all({sat: got[sat].own for sat in ids})
            solve_s = self.timer() - t0
            if self.feedforward is not None:
                ff = self.feedforward
                decisions = {sat: ff.cancel(sat, step, got[sat].own_eci_m, d)
                             for sat, d in decisions.items()}  # fmt: skip
            self.last_commands = [
                command_for(step, sat, d, solve_s) for sat, d in decisions.items()
            ]
            self.decisions = decisions
            self.last_step = step
            self.counts["steps"] += 1
            self.expected = {s: v for s, v in self.expected.items() if s > step}
            self.sensed = {s: v for s, v in self.sensed.items() if s > step}
            return list(self.last_commands)
        return []

    def resend(self, now_s: float) -> list[SendCommand]:
        """Once per round of repeated sensing (every satellite's comes again)."""
        if now_s - self.resent_at < RESEND_EVERY_S:
            return []
        self.resent_at = now_s
        self.counts["resent"] += 1
        return list(self.last_commands)
