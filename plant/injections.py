"""Faults injected into a running swarm (`ringmpc inject`), sans I/O: each is checked against
the run as it stands, then written into the plant's link schedule and events, from a step
boundary on, as if the scenario had scheduled it.

The plant owns the clock, so it alone says from which step an injection holds: the given
step, or "now", the first step whose sensing has not gone out. Nothing before that step
changes, which is why a run of the scenario with the accepted injections written in
(:meth:`LiveFaults.as_faults`, the run folder's replay file) flies the same steps bit for bit.

Every row keeps the scenario's form: a cut or a partition from step b lasts to the run's last
step until restored (its last step set to b' - 1, or the row dropped when it never started);
a drop rate is a drop window (messages/links.py LinkFaults.windows).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ringmpc.messages.links import LinkSchedule, gilbert_elliott_rates
from ringmpc.messages.names import InjectAction
from ringmpc.messages.schemas import NOW, Injection, InjectReply
from ringmpc.plant.events import Crash, RunEvents

TWO = (InjectAction.CUT, InjectAction.RESTORE)  # the actions on a directed link
ONE = (InjectAction.CRASH, InjectAction.RESTART, InjectAction.DEORBIT)  # on one satellite


@dataclass(frozen=True)
class RunState:
    """What an injection is checked against: the plant's next step boundary, the ring's
    satellites now, and whom each senses (the links that exist)."""

    boundary: int
    ring: frozenset[int]
    sensed: dict[int, tuple[int, ...]] = field(default_factory=dict)


class Refused(ValueError):
    """An injection the run cannot take; ``str()`` says why in one line."""


class LiveFaults:
    def __init__(
        self, schedule: LinkSchedule, events: RunEvents, steps: int, satellites: int,
        local: bool, alone: bool = True,
    ):  # fmt: skip
        """``local``: the satellites fly their own agents (not CentMPC's station); ``alone``:
        each agent in a process of its own (so a crash kills it alone)."""
        self.schedule, self.events = schedule, events
        self.steps, self.satellites, self.local, self.alone = steps, satellites, local, alone
        self.links_changed = False  # a link fault was injected: the sensing carries the schedule
        self.accepted: list[tuple[int, Injection]] = []  # (the boundary when it came, it)
        self.refused: list[tuple[int, Injection, str]] = []

    @property
    def announced(self) -> LinkSchedule | None:
        """What a sensing carries: the schedule, once a link fault was injected."""
        return self.schedule if self.links_changed else None

    def take(self, wanted: Injection, state: RunState) -> InjectReply:
        """Check and apply ``wanted``: the reply to its sender."""
        try:
            injection = self.check(wanted, state)
        except Refused as why:
            self.refused.append((state.boundary, wanted, str(why)))
            return InjectReply(state.boundary, False, f"refused: {why}")
        self.apply(injection)
        self.accepted.append((state.boundary, injection))
        return InjectReply(injection.step, True, f"accepted: {injection.describe()}")

    # Checks ----------------------------------------------------------------------------
    def check(self, inj: Injection, state: RunState) -> Injection:
        """``inj`` with the step it holds from, or Refused."""
        step = state.boundary if inj.step == NOW else inj.step
        last = self.steps - 1
        if step < state.boundary:
            raise Refused(f"step {step} is past: the swarm is at step {state.boundary}")
        if step > last:
            raise Refused(f"step {step} is after the run's last step, {last}")
        inj = replace(inj, step=step)
        for sat in inj.sats:
            if not 0 <= sat < self.satellites:
                raise Refused(f"no satellite {sat}: the ring has 0..{self.satellites - 1}")
        count = {**dict.fromkeys(TWO, 2), **dict.fromkeys(ONE, 1)}.get(inj.action)
        if count is not None and len(inj.sats) != count:
            raise Refused(f"{inj.action} takes {count} satellite{'s' * (count > 1)}, got "
                          f"{len(inj.sats)}")  # fmt: skip
        ring = self.ring_at(step, state.ring)
        getattr(self, f"_check_{inj.action.replace('-', '_')}")(inj, ring, state)
        return inj

    def ring_at(self, step: int, now: frozenset[int]) -> set[int]:
        """The ring at ``step``: now, less the deorbits scheduled up to it."""
        return set(now) - {sat for sat, k in self.events.deorbits if k <= step}

    def _in_ring(self, inj: Injection, ring: set[int]) -> None:
        gone = [sat for sat in inj.sats if sat not in ring]
        if gone:
            raise Refused(f"satellite {gone[0]} is not in the ring at step {inj.step}")

    def _check_cut(self, inj, ring, state) -> None:
        self._in_ring(inj, ring)
        s, r = inj.sats
        if s == r:
            raise Refused(f"a link joins two satellites, got {s} -> {r}")
        if r not in state.sensed.get(s, ()) and s not in state.sensed.get(r, ()):
            near = state.sensed.get(s, ())
            senses = f"{s} senses {', '.join(map(str, near))}" if near else f"{s} senses nobody"
            raise Refused(f"no link {s} -> {r}: they are not neighbors ({senses})")
        if self._cuts_in_force(s, r, inj.step):
            raise Refused(f"{s} -> {r} is cut already at step {inj.step}")

    def _check_restore(self, inj, ring, state) -> None:
        s, r = inj.sats
        if not self._cuts_in_force(s, r, inj.step):
            raise Refused(f"no cut of {s} -> {r} in force at step {inj.step}")

    def _check_partition(self, inj, ring, state) -> None:
        if not inj.sats:
            raise Refused("a partition names the satellites it cuts off, got none")
        self._in_ring(inj, ring)
        if len(set(inj.sats)) >= len(ring):
            raise Refused(f"a partition of all {len(ring)} satellites of the ring cuts off nobody")

    def _check_heal(self, inj, ring, state) -> None:
        if not _in_force(self.schedule.partitions, inj.step):
            raise Refused(f"no partition in force at step {inj.step}")

    def _check_drop(self, inj, ring, state) -> None:
        if not 0.0 < inj.drop <= 1.0:
            raise Refused(f"drop must be in (0, 1], got {inj.drop:g}")
        if inj.burst_steps:
            if inj.burst_steps < 1.0 or not 0.0 < inj.burst_loss <= 1.0:
                raise Refused(f"bursts need burst steps >= 1 and a loss in (0, 1], got "
                              f"{inj.burst_steps:g} and {inj.burst_loss:g}")  # fmt: skip
            try:
                gilbert_elliott_rates(inj.drop, inj.burst_steps, inj.burst_loss)
            except ValueError as exc:
                raise Refused(f"drop {exc}") from None

    def _check_drop_stop(self, inj, ring, state) -> None:
        if not _in_force(self.schedule.windows, inj.step):
            raise Refused(f"no drop window in force at step {inj.step} (faults.link_drop, "
                          "the scenario's own, holds for the whole run)")  # fmt: skip

    def _check_crash(self, inj, ring, state) -> None:
        if not self.local:
            raise Refused("crashes need a local controller, not CentMPC's station")
        if not self.alone:
            raise Refused("a live crash needs one agent per process (--agents-per-process 1): "
                          "its SIGKILL would kill the agents hosted with it")  # fmt: skip
        self._in_ring(inj, ring)
        sat = inj.sats[0]
        crash = self.events.crash_of(sat)
        if crash is not None:
            raise Refused(f"satellite {sat} crashed already, at step {crash.step} (one crash "
                          "per satellite)")  # fmt: skip
        leaves = [k for s, k in self.events.deorbits if s == sat]
        if leaves:
            raise Refused(f"satellite {sat} deorbits at step {leaves[0]} (a satellite crashes "
                          "or deorbits, not both)")  # fmt: skip

    def _check_restart(self, inj, ring, state) -> None:
        sat = inj.sats[0]
        crash = self.events.crash_of(sat)
        if crash is None or crash.restart is not None:
            raise Refused(f"satellite {sat}'s agent is not down for good (crash it first)")
        if crash.step >= inj.step:
            raise Refused(f"satellite {sat}'s agent crashes at step {crash.step}: a restart "
                          "comes after")  # fmt: skip

    def _check_deorbit(self, inj, ring, state) -> None:
        self._in_ring(inj, ring)
        sat = inj.sats[0]
        if inj.step < 1:
            raise Refused("a deorbit takes effect from step 1 on")
        if self.events.crash_of(sat) is not None:
            raise Refused(f"satellite {sat}'s agent crashed (a satellite crashes or deorbits, "
                          "not both)")  # fmt: skip
        if any(s == sat for s, _ in self.events.deorbits):
            raise Refused(f"satellite {sat} deorbits already")
        if len(ring) - 1 < 2:
            raise Refused("a deorbit must leave at least 2 satellites")

    def _cuts_in_force(self, s: int, r: int, step: int) -> list:
        return [c for c in self.schedule.cuts if c[:2] == (s, r) and c[2] <= step <= c[3]]

    # Applying --------------------------------------------------------------------------
    def apply(self, inj: Injection) -> None:
        """Write a checked injection into the schedule and the events."""
        a, b, last, sched, ev = inj.action, inj.step, self.steps - 1, self.schedule, self.events
        if a == InjectAction.CUT:
            s, r = inj.sats
            sched = replace(sched, cuts=(*sched.cuts, (s, r, b, last)))
        elif a == InjectAction.RESTORE:
            sched = replace(sched, cuts=_ended(sched.cuts, b, 2, lambda c: c[:2] == inj.sats))
        elif a == InjectAction.PARTITION:
            sched = replace(sched, partitions=(*sched.partitions, (b, last, *sorted(inj.sats))))
        elif a == InjectAction.HEAL:
            sched = replace(sched, partitions=_ended(sched.partitions, b))
        elif a == InjectAction.DROP:
            row = (b, last, inj.drop, inj.burst_steps, inj.burst_loss if inj.burst_steps else 1.0)
            sched = replace(sched, windows=(*sched.windows, row))
        elif a == InjectAction.DROP_STOP:
            sched = replace(sched, windows=_ended(sched.windows, b))
        elif a == InjectAction.CRASH:
            ev = replace(ev, crashes=(*ev.crashes, Crash(inj.sats[0], b)))
        elif a == InjectAction.RESTART:
            crashes = tuple(replace(c, restart=b) if c.sat == inj.sats[0] else c
                            for c in ev.crashes)  # fmt: skip
            ev = replace(ev, crashes=crashes)
        else:
            ev = replace(ev, deorbits=(*ev.deorbits, (inj.sats[0], b)))
        self.links_changed |= sched != self.schedule
        self.schedule, self.events = sched, ev

    def as_faults(self) -> dict:
        """The scenario's faults fields the run flew with: its own and the injected ones."""
        s, ev = self.schedule, self.events
        return {
            "link_cuts": [list(c) for c in s.cuts],
            "partitions": [list(p) for p in s.partitions],
            "drop_windows": [_window_row(w) for w in s.windows],
            "crashes": [
                [c.sat, c.step] + ([c.restart] if c.restart is not None else []) for c in ev.crashes
            ],  # fmt: skip
            "deorbits": [list(d) for d in ev.deorbits],
        }


def _in_force(rows, step: int) -> list:
    """The rows (first, last, ...) of a schedule that hold at ``step``."""
    return [row for row in rows if row[0] <= step <= row[1]]


def _ended(rows, b: int, at: int = 0, which=None) -> tuple:
    """``rows`` with those in force at step b (and chosen by ``which``) ended before b: their
    last step b - 1, or gone when they start at b. A row's first and last steps are its
    [at] and [at + 1] (a cut's: 2 and 3, after sender and receiver)."""
    out = []
    for row in rows:
        first, last = row[at], row[at + 1]
        if (which is None or which(row)) and first <= b <= last:
            if first == b:
                continue
            row = (*row[: at + 1], b - 1, *row[at + 2 :])
        out.append(row)
    return tuple(out)


def _window_row(w) -> list:
    first, last, drop, burst_steps, burst_loss = w
    row = [int(first), int(last), float(drop)]
    return row + ([float(burst_steps), float(burst_loss)] if burst_steps else [])
