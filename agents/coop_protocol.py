"""dmpc-coop's lockstep protocol, sans I/O: the rounds of a step's distributed solve.

Per step k the plant's sensing arrives. The agent first takes in its neighbors' messages of
the last exchange of step k-1 (their edges carry over; at most ``plan_wait_s``), then makes
its first local update and publishes it (round 1). Each further round waits for the chosen
neighbors' messages of the round before (a neighbor whose link the model drops, that is
dead, or that said its last update was final is not waited for; a message that does not come
in ``plan_wait_s`` leaves that edge as it was, counted), takes them in and updates again. The
update that ends the step (``coop.iterations`` reached, or every residual around within
``coop.tolerance``) goes out with the command. An update that the tolerance would end the step
with, but whose message a neighbor not known to have stopped loses, is not the last: that
neighbor may wait for our next round, so there is one (counted, ``finals_reopened``; an
upper bound on the waits it saves: the neighbor may have stopped in the same round).

The in-process run and the swarm's agents drive this same object (agents/protocol.py says
how): nothing here knows a transport, a clock or the number of satellites. A plugin's rounds
controller (agents/api.py RoundsControl) runs under the same rounds, with its own message
(:class:`PluginRoundsProtocol`).
"""

from __future__ import annotations

import numpy as np

from ringmpc.agents.api import ControllerSpec
from ringmpc.agents.cooperative import CoopAgent, RoundValues
from ringmpc.agents.plugin import PluginRounds, RoundUpdate
from ringmpc.agents.protocol import AgentProtocol, Outgoing, SendRound, command_for
from ringmpc.agents.qp import ScaledModel
from ringmpc.messages.names import Exchange, MessageKind
from ringmpc.messages.schemas import MAX_AHEAD, CoopRound, PluginRound


class CoopProtocol(AgentProtocol):
    round_kind = MessageKind.ROUND  # the round messages' kind, and their type
    round_type: type = CoopRound

    def __init__(self, cfg, timer, model: ScaledModel | None = None):
        super().__init__(cfg, timer, model)
        self.rounds: dict[
            tuple[int, int], dict[int, CoopRound | PluginRound]
        ] = {}  # (step, round) -> sender
        self.round = 0  # the round of the pending step whose messages we wait for; 0: none
        self.round_step = -1  # the step those rounds belong to
        self.round_since = 0.0
        self.solve_s = 0.0  # the pending step's controller time, over its rounds
        self.carry: tuple[int, int, tuple[int, ...]] | None = None  # last step, round, ids
        self.finished: set[int] = set()  # neighbors whose update of this step was final
        self.counts_coop = {
            "rounds": 0, "round_messages_missing": 0, "steps_settled": 0, "finals_reopened": 0
        }  # fmt: skip
        self.step_rounds: list[int] = []

    def make_controller(self, model: ScaledModel | None):  # a CoopAgent
        cfg = self.cfg
        return CoopAgent(cfg.sat, cfg.params, cfg.neighbors, cfg.coop, model)

    # Inputs ----------------------------------------------------------------------------
    def on_round(self, msg: CoopRound | PluginRound, key_sender: int | None) -> None:
        """A neighbor's round message, as published on the round key of ``key_sender``."""
        if not isinstance(msg, self.round_type):
            self.reject(self.round_kind)
        elif key_sender != msg.sender or msg.sender == self.cfg.sat:
            self.reject(self.round_kind)
        elif msg.step < self.last_step - 1 or msg.step > self.newest() + MAX_AHEAD:
            self.reject(self.round_kind)
        elif msg.round > self.cfg.coop.iterations:
            self.reject(self.round_kind)
        else:
            self.rounds.setdefault((msg.step, msg.round), {}).setdefault(msg.sender, msg)

    def expects_round(self, j: int, step: int, rnd: int) -> bool:
        """Will neighbor j's message of (step, round) come? Not from a dead or a stopped one,
        nor from a restarted one before the step it answers from."""
        if not self.may_still_iterate(j) or self.answers_from.get(j, 0) > step:
            return False
        return not self.links.dropped(j, self.cfg.sat, step, rnd)

    def may_still_iterate(self, j: int) -> bool:
        """Might neighbor j still iterate this step, and so wait for our rounds? (Yes unless
        it is dead or we have its final update: one that stops in this very round counts.)"""
        return j in self.alive_peers and j not in self.finished

    # Deciding --------------------------------------------------------------------------
    def poll(self, now_s: float) -> list[Outgoing]:
        sense = self.pending
        if sense is None:
            return []
        if self.round and self.round_step != sense.step:  # the plant went on without us
            self.round = 0
        if self.round == 0:
            return self._begin(sense, now_s)
        return self._next_round(sense, now_s)

    def _gather(self, step: int, rnd: int, ids, since: float, now_s: float):
        """The neighbors' messages of (step, round), or None to wait on."""
        got = self.rounds.get((step, rnd), {})
        expected = [j for j in ids if self.expects_round(j, step, rnd)]
        if not all(j in got for j in expected) and now_s - since < self.cfg.plan_wait_s:
            return None
        self.counts_coop["round_messages_missing"] += sum(j not in got for j in expected)
        return {j: self.values_of(got[j]) for j in ids if j in got}

    def _begin(self, sense, now_s: float) -> list[Outgoing]:
        k = sense.step
        if self.last_step < 0:  # the first step: a restarted agent starts afresh mid-run
            self.first_step, self.carry = k, None
        if self.carry is not None and self.carry[0] == k - 1:
            step, rnd, ids = self.carry
            got = self._gather(step, rnd, ids, self.pending_since, now_s)
            if got is None:
                return []
            self.controller.absorb(got)
        self.finished = set()
        t0 = self.timer()
        values = self.controller.begin(sense.own, self.known(sense))
        self.solve_s = self.timer() - t0
        self.round, self.round_since, self.round_step = 1, now_s, k
        return self._publish(k, values)

    def _next_round(self, sense, now_s: float) -> list[Outgoing]:
        k, st = sense.step, self.controller.step
        got = self._gather(k, self.round, st.ids, self.round_since, now_s)
        if got is None:
            return []
        self.finished |= {j for j, v in got.items() if v.final}
        t0 = self.timer()
        self.controller.absorb(got, settled=self.finished)
        values = self.controller.update()
        self.solve_s += self.timer() - t0
        self.round, self.round_since = self.round + 1, now_s
        return self._publish(k, values)

    def _publish(self, k: int, values: RoundValues) -> list[Outgoing]:
        """The update's message to the chosen neighbors the links let through; with the
        command when it was the step's last."""
        st, sat, rnd = self.controller.step, self.cfg.sat, self.round
        self.counts_coop["rounds"] += 1
        to = []
        for j in (j for j in st.ids if j >= 0):  # a virtual neighbor hears nothing
            if self.links.dropped(sat, j, k, rnd):
                self.faults["dropped"] += 1
            else:
                to.append(j)
        if values.final and st.rounds < self.cfg.coop.iterations:
            unheard = [j for j in st.ids if j not in to and self.may_still_iterate(j)]
            if unheard:  # it would wait for our next round, which would never come
                values = self.controller.reopen(values)
                self.counts_coop["finals_reopened"] += 1
        msg = self.round_message(k, rnd, values)
        out: list[Outgoing] = [SendRound(tuple(sorted(set(to))), msg)] if to else []
        if values.final:
            decision = self.with_feedforward(self.controller.decision())
            out.append(command_for(k, sat, decision, self.solve_s))
            self.counts_coop["steps_settled"] += st.finish
            self.step_rounds.append(rnd)
            self.carry, self.round = (k, rnd, st.ids), 0
            for key in [key for key in self.rounds if key[0] < k]:
                del self.rounds[key]
            self.step_done(k, decision, out)
        else:
            self.keep_for_resend(k, out)
        return out

    def round_message(self, k: int, rnd: int, values) -> CoopRound | PluginRound:  # RoundValues
        ids = tuple(j for j in values.copies if j >= 0)  # a virtual neighbor's stay here
        return CoopRound(
            step=k, sender=self.cfg.sat, round=rnd, terminal_rad=values.t, copy_ids=ids,
            copies_rad=np.array([values.copies[j] for j in ids]),
            edge_z_rad=np.array([values.edges[j][0] for j in ids]),
            edge_dual=np.array([values.edges[j][1] for j in ids]), settled=values.settled,
            final=values.final,
        )  # fmt: skip

    def values_of(self, msg):  # CoopRound -> RoundValues (a subclass's: its own)
        copies = dict(zip(msg.copy_ids, msg.copies_rad.tolist(), strict=True))
        pairs = zip(msg.edge_z_rad.tolist(), msg.edge_dual.tolist(), strict=True)
        edges = dict(zip(msg.copy_ids, pairs, strict=True))
        return RoundValues(msg.terminal_rad, copies, edges, msg.settled, msg.final)

    def counters(self) -> dict:
        rounds = {}
        if self.step_rounds:
            r = np.asarray(self.step_rounds)
            rounds = {"rounds_per_step": {"median": float(np.median(r)), "max": int(r.max())}}
        return super().counters() | self.counts_coop | rounds


class PluginRoundsProtocol(CoopProtocol):
    """A plugin's rounds controller under dmpc-coop's rounds: its values go out as
    PluginRound messages; the waits, the drops and the reopened finals are the same."""

    round_kind = MessageKind.PLUGIN_ROUND
    round_type = PluginRound

    def __init__(self, cfg, timer, spec: ControllerSpec):
        self.spec = spec  # make_controller, called by the base, builds from it
        super().__init__(cfg, timer)

    def make_controller(self, model: ScaledModel | None):  # a PluginRounds, CoopAgent's kin
        return PluginRounds(self.spec, self.cfg)

    def _begin(self, sense, now_s: float) -> list[Outgoing]:
        self.controller.step_number = sense.step  # its StepInput's step
        return super()._begin(sense, now_s)

    def round_message(self, k: int, rnd: int, values) -> PluginRound:  # values: RoundUpdate
        return PluginRound(k, self.cfg.sat, rnd, values.values.copy(), values.final)

    def values_of(self, msg) -> RoundUpdate:  # msg: PluginRound
        return RoundUpdate(msg.values, msg.final)


def agent_protocol(cfg, timer, model: ScaledModel | None = None, plugin=None) -> AgentProtocol:
    """The protocol of one agent: several rounds a step (dmpc-coop, or a plugin's rounds
    controller) or one decision (a built-in's, or ``plugin``'s: a ControllerSpec that builds
    its controller)."""
    if cfg.exchange == Exchange.ROUNDS:
        if plugin is not None:
            return PluginRoundsProtocol(cfg, timer, plugin)
        return CoopProtocol(cfg, timer, model)
    return AgentProtocol(cfg, timer, model, plugin)
