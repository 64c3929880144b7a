"""One spacecraft's lockstep protocol, sans I/O: messages and the time in, messages out.

Per step k the plant's sensing arrives; (DMPC-IS) the agent waits for the plans its chosen
neighbors made at k-1, up to ``plan_wait_s``, then does without; it decides, and publishes its
plan once, naming the chosen neighbors the link model lets it reach, and its command to the
plant.

The protocol knows its own id and its controller's parameters, never the number of
satellites. It never touches a transport or a clock: the caller decodes what arrived, passes
the time (monotonic seconds) and puts what comes back. The Zenoh node (agents.node) and the
in-process run (orchestrator.sim.runner) drive this same object, so they cannot drift apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ringmpc.agents.api import ControllerSpec
from ringmpc.agents.configs import AgentConfig
from ringmpc.agents.controllers import LocalController
from ringmpc.agents.feedforward import feed_forward
from ringmpc.agents.model import THETA
from ringmpc.agents.neighbors import select_neighbors, with_edges
from ringmpc.agents.plans import PlanMemory
from ringmpc.agents.plugin import PluginController
from ringmpc.agents.qp import ScaledModel
from ringmpc.messages.links import LinkHistory, count_plan_fallbacks, fault_counters
from ringmpc.messages.names import Exchange, MessageKind
from ringmpc.messages.schemas import (
    MAX_AHEAD,
    Command,
    CoopRound,
    NeighborPlan,
    PluginRound,
    Sensing,
)
from ringmpc.messages.stats import quantiles

RESEND_EVERY_S = 0.5  # at most one resend per this many seconds


# What an agent's protocol asks its transport to put, one event class per kind (h11's style):
# the transport dispatches on the class, never on a string.
@dataclass(frozen=True)
class SendCommand:
    """The command for satellite ``to``, to the plant."""

    to: int
    message: Command


@dataclass(frozen=True)
class SendPlan:
    """A DMPC-IS plan: one publication for the neighbors in ``to`` (sorted ids, never empty)."""

    to: tuple[int, ...]
    message: NeighborPlan


@dataclass(frozen=True)
class SendRound:
    """A dmpc-coop exchange: one publication for the neighbors in ``to`` (sorted, never empty)."""

    to: tuple[int, ...]
    message: CoopRound | PluginRound  # dmpc-coop's, or a plugin's rounds


Outgoing = SendCommand | SendPlan | SendRound


def command_for(step: int, sat: int, decision, solve_s: float) -> SendCommand:
    """The command to the plant that carries a Decision (local or CentMPC's)."""
    command = Command(
        step=step,
        sat=sat,
        accel_rtn_m_s2=decision.accel_rtn_m_s2,
        setpoint_theta_rad=decision.setpoint_theta_rad,
        solve_s=solve_s,
        qp_path=decision.qp.path,
        plans_missing=decision.plans_missing,
        rounds=decision.rounds,
        residual_rad=decision.residual_rad,
    )
    return SendCommand(sat, command)


class AgentProtocol:
    """The lockstep protocol around a LocalController.

    ``timer`` measures the solve (seconds, any origin): the solve time is a measurement the
    command carries, not an input of any decision.
    """

    def __init__(
        self, cfg: AgentConfig, timer: Callable[[], float], model: ScaledModel | None = None,
        plugin: ControllerSpec | None = None,
    ):  # fmt: skip
        """``plugin``: the spec of a controller a plugin brings (agents/api.py), None for
        the built-ins, whose controller this protocol builds."""
        self.cfg, self.timer = cfg, timer
        self.plugin = None if plugin is None else PluginController(plugin, cfg)
        # the built-in's controller (LocalController; dmpc-coop's CoopAgent), or the plugin's
        self.controller: Any = self.plugin if plugin is not None else self.make_controller(model)
        # the most steps a plan can be late by: the fault model's delay, and the geometry's
        self.late_max = cfg.faults.delay_steps + cfg.faults.geometric_delay_max_steps
        self.memory = PlanMemory(cfg.plans, cfg.faults.delay_steps, self.late_max)
        self.links = LinkHistory(cfg.sat, cfg.faults)  # what the plant announced of our links
        self.faults = fault_counters()
        self.rejected: dict[str, int] = {}
        self.pending: Sensing | None = None
        self.pending_since = 0.0
        self.last_step = -1
        self.far_ahead: int | None = None  # the latest sensing refused as too far ahead
        self.first_step = 0  # the step of this process's first decision (a restart: later)
        self.joined: dict[int, int] = {}  # peer -> our last step when its token appeared
        self.answers_from: dict[int, int] = {}  # peer -> the first step its process answers
        self.alive_peers: set[int] = set()  # a dead neighbor's plan is not waited for
        self.counts = {"steps": 0, "plan_timeouts": 0, "plans_missing": 0}
        self.sent: dict[int, list[Outgoing]] = {}  # step -> what was sent (resends)
        self.resent_at = -1.0
        self.decision = None  # the latest Decision, for an in-process observer (the viewer)
        self.waits_s: list[float] = []  # per decided step: sensing in -> decision (monotonic s)
        self.feedforward = feed_forward(cfg.onboard, cfg.params)  # None: it models no force

    def make_controller(self, model: ScaledModel | None):
        cfg = self.cfg
        return LocalController(cfg.params, cfg.kind, cfg.neighbors, model)

    # Inputs ----------------------------------------------------------------------------
    def on_peer(self, peer: int, appeared: bool, alive: bool, answers_from: int = 0) -> None:
        """A peer agent's token report: ``appeared`` for a token that came up, ``alive``
        whether the peer has any live token now; ``answers_from``: the step the token's
        process answers from, when it says (a restarted agent, up from its crash step)."""
        if appeared:
            self.joined[peer] = self.last_step  # its first plan comes after this step
            self.answers_from[peer] = answers_from
        (self.alive_peers.add if alive else self.alive_peers.discard)(peer)

    def on_sense(self, msg: Sensing, key_sat: int | None, now_s: float) -> list[Outgoing]:
        """The plant's sensing, as put on satellite ``key_sat``'s key."""
        if msg.sat != self.cfg.sat or key_sat != self.cfg.sat:
            self.reject(MessageKind.SENSE)
        elif self.pending is not None and msg.step == self.pending.step:
            self.counts["repeats"] = self.counts.get("repeats", 0) + 1
        elif self.last_step >= 0 and msg.step == self.last_step:
            return self.resend(now_s)  # the plant asks again: our answer may have been lost
        elif self.catching_up(msg.step):  # we were frozen and the plant ran far ahead
            self.counts["caught_up"] = self.counts.get("caught_up", 0) + 1
            self.pending, self.pending_since = msg, now_s
            self.links.record(msg.step, msg.neighbor_ids, msg.links, msg.link_schedule)
        elif not self.newest() < msg.step <= self.newest() + MAX_AHEAD:
            self.reject(MessageKind.SENSE)  # long past, or further ahead than any plant can run
            if msg.step > self.newest():
                self.far_ahead = msg.step
        elif self.pending is not None:  # a later step: the plant went on without us
            # so do we; the wait goes on counting from the step we first waited for, or a
            # wait longer than the plant's deadline would start again at every step
            self.counts["skipped"] = self.counts.get("skipped", 0) + 1
            self.pending = msg
            self.links.record(msg.step, msg.neighbor_ids, msg.links, msg.link_schedule)
        else:  # the next step
            self.pending, self.pending_since = msg, now_s
            self.links.record(msg.step, msg.neighbor_ids, msg.links, msg.link_schedule)
        return []

    def on_plan(self, msg: NeighborPlan, key_sender: int | None) -> None:
        """A neighbor's plan, as published on the plan key of sender ``key_sender``."""
        horizon = self.cfg.params.horizon
        if key_sender != msg.sender or msg.sender == self.cfg.sat:
            self.reject(MessageKind.PLAN)
        elif msg.states.shape[0] != horizon:
            self.reject(MessageKind.PLAN)
        elif msg.step < self.last_step - self.cfg.plans.max_plan_age - self.late_max:
            self.reject(MessageKind.PLAN)
        elif msg.step > self.newest() + MAX_AHEAD:
            self.reject(MessageKind.PLAN)
        else:
            self.memory.receive(msg.sender, msg.step, msg.states)

    def catching_up(self, step: int) -> bool:
        """A sensing beyond the window right after one of the step before: the plant itself
        moving on while we were frozen (stopped, swapped out, past the lease), not a stray
        message (those do not come in sequence). Only an agent that has decided before: a
        fresh one is told its first step by the plant's claim or its restart step."""
        started = self.last_step >= 0 or self.pending is not None
        beyond = step > self.newest() + MAX_AHEAD
        return started and beyond and self.far_ahead is not None and step == self.far_ahead + 1

    def newest(self) -> int:
        """The latest step we decided or are deciding (before any: the one before the first
        we may be asked about, so a message from far ahead is refused from the start)."""
        latest = self.last_step if self.pending is None else self.pending.step
        return max(latest, self.cfg.from_step - 1)

    def reject(self, tag: str) -> None:
        self.rejected[tag] = self.rejected.get(tag, 0) + 1

    # Deciding --------------------------------------------------------------------------
    def plans_for(self, sense: Sensing, sensed: dict) -> tuple[dict, set, bool]:
        """The usable plans, the stale ones among them, and whether every plan the link
        model says is due has arrived (a dropped one is not waited for); ``sensed``: the
        neighbors we plan with (:meth:`known`)."""
        k = sense.step
        if self.cfg.exchange == Exchange.SENSING:
            return {}, set(), True
        thetas = {i: float(x[THETA]) for i, x in sensed.items()}
        chosen = select_neighbors(float(sense.own[THETA]), thetas, self.cfg.neighbors)
        complete = True
        for j in chosen.ids:
            due = self.due_step(j, k)
            if due >= self.first_step and self.expects(j, due):
                complete = complete and due in self.memory.plans.get(j, {})
        extra = self.links.extra_delay if self.cfg.faults.geometric else None
        plans, stale = self.memory.usable(k, sensed, extra)
        return plans | self.edge_plans(k, sense, sensed), stale, complete

    def known(self, sense: Sensing) -> dict:
        """The neighbors we plan with: all we sense, or under geometric links those both
        ends plan with (the plant's handshake, messages.links.planned_with), with a virtual
        one at the edge of sight where a side has none (agents/neighbors.with_edges)."""
        faults = self.cfg.faults
        if not faults.geometric:
            return sense.sensed()
        return with_edges(sense.own, sense.sensed(), faults.geometric_sight_rad)

    def edge_plans(self, k: int, sense: Sensing, sensed: dict) -> dict:
        """A virtual neighbor's plan: ours of the step before, moved by its offset."""
        if self.decision is None or self.last_step != k - 1:
            return {}
        out = {}
        for j in (j for j in sensed if j < 0):
            plan = self.decision.plan.copy()
            plan[:, THETA] += sensed[j][THETA] - sense.own[THETA]
            out[j] = plan
        return out

    def due_step(self, j: int, k: int) -> int:
        """The step whose plan from j is due at step k: made at k - 1 - delay, or earlier
        where the geometry delays j's plans by more steps."""
        due = k - 1 - self.cfg.faults.delay_steps
        for s in range(due, due - self.cfg.faults.geometric_delay_max_steps - 1, -1):
            if s + self.links.extra_delay(j, s) <= due:
                return s
        return due - self.cfg.faults.geometric_delay_max_steps

    def expects(self, j: int, due: int) -> bool:
        """Will neighbor j's plan made at step ``due`` come? Not if the link model drops it,
        not if j is dead, and not if j was not sending yet (it joined after due - 1)."""
        me, links = self.cfg.sat, self.links
        if j not in self.alive_peers or links.dropped(j, me, due):
            return False
        # j's last plan before ``due`` that the links let through: did it come? Plans from
        # before j's token last appeared are from an earlier life (a crashed agent's).
        rejoined = self.joined.get(j, -1) >= self.first_step
        floor = self.joined[j] + 1 if rejoined else self.first_step
        s = due - 1
        while s >= floor and links.dropped(j, me, s):
            s -= 1
        if s < floor:  # no evidence since j (re)started: from the start, everyone sends
            return not rejoined
        return s in self.memory.plans.get(j, {})

    def poll(self, now_s: float) -> list[Outgoing]:
        """Decide the pending step if its plans are in or the wait is over: what to send."""
        sense = self.pending
        if sense is None:
            return []
        if self.last_step < 0:  # the first step: a restarted agent starts afresh mid-run
            self.first_step = sense.step
            self.memory.drop_made_before(sense.step)
        known = self.known(sense)
        plans, stale, complete = self.plans_for(sense, known)
        if not complete and now_s - self.pending_since < self.cfg.plan_wait_s:
            return []
        self.counts["plan_timeouts"] += not complete
        if math.isfinite(now_s):  # a clock, not the in-process run's "everything is here"
            self.waits_s.append(now_s - self.pending_since)
        t0 = self.timer()
        if self.plugin is not None:
            ages = self.memory.ages
            decision = self.plugin.decide(sense.step, sense.own, known, plans, ages)
        else:
            decision = self.controller.decide(sense.own, known, plans)
        solve_s = self.timer() - t0
        sat, k = self.cfg.sat, sense.step
        decision = self.with_feedforward(decision)
        out = []
        if self.cfg.exchange == Exchange.PLANS:
            count_plan_fallbacks(self.faults, k, self.cfg.faults, decision, stale)
            out += self.plan_messages(k, decision)
        out.append(command_for(k, sat, decision, solve_s))
        self.step_done(k, decision, out)
        return out

    def with_feedforward(self, decision):
        """The decision for the pending step, its thrust less the forces modelled on board
        (agents/feedforward.py): as it is when none are."""
        if self.feedforward is None or self.pending is None:
            return decision
        sense = self.pending
        return self.feedforward.cancel(self.cfg.sat, sense.step, sense.own_eci_m, decision)

    def step_done(self, k: int, decision, out: list[Outgoing]) -> None:
        """Step k is decided and ``out`` (its command among it) goes out: the bookkeeping."""
        self.keep_for_resend(k, out)
        self.counts["steps"] += 1
        self.counts["plans_missing"] += decision.plans_missing
        self.last_step, self.pending = k, None
        self.memory.forget_before(k + 1)
        self.links.forget_before(k - 3 - self.late_max - self.cfg.plans.max_plan_age)
        self.decision = decision

    def plan_messages(self, k: int, decision) -> list[Outgoing]:
        """One publication for the chosen neighbors whose link the model does not drop (none
        when it drops them all). The link model decides per directed link, as before one put
        went to each: the same seed drops the same plans."""
        sat = self.cfg.sat
        to = []
        for j in (j for j in decision.neighbors.ids if j >= 0):  # not the virtual ones
            if self.links.dropped(sat, j, k):
                self.faults["dropped"] += 1
                continue
            self.faults["delayed"] += self.cfg.faults.delay_steps > 0
            to.append(j)
        if not to:
            return []
        plan = NeighborPlan(step=k, sender=sat, states=decision.plan)
        return [SendPlan(tuple(sorted(set(to))), plan)]

    def keep_for_resend(self, k: int, out: list[Outgoing]) -> None:
        """Keep what a neighbor may still wait for (plans made at k - 1 - delay or later)
        and the last command."""
        self.sent.setdefault(k, []).extend(out)
        for old in [s for s in self.sent if s < k - 1 - self.late_max]:
            del self.sent[old]

    def resend(self, now_s: float) -> list[Outgoing]:
        """The plant asked again for a step we answered (the router restarted, say): the
        recent plans and the command again; receivers keep one message per step and sender."""
        if now_s - self.resent_at < RESEND_EVERY_S:  # a replayed sensing is not amplified
            return []
        self.resent_at = now_s
        self.counts["resent"] = self.counts.get("resent", 0) + 1
        return [message for step in sorted(self.sent) for message in self.sent[step]]

    def counters(self) -> dict:
        """The counts, and (with a clock) how long a step waited for its plans, in ms."""
        waits = {}
        if self.waits_s:
            ms = np.asarray(self.waits_s) * 1e3
            waits = {"plan_wait_ms": quantiles(ms)}
        return self.counts | self.faults | waits
