"""The plant's lockstep protocol, sans I/O: it owns the clock and the truth.

Start-up: wait until every expected controller is alive (up to ``ready_s``), then at most
``observer_grace_s`` more for the observers (the viewer). Per step k: apply the step's
scheduled events (deorbits are announced; a restarting agent is waited for, up to
``ready_s``; at a step with network faults the orchestrator carries out, it is asked to and
waited for, likewise), send the truth and each controlled satellite's sensing, collect the
step-k commands of the satellites whose controller is alive up to ``deadline_s`` (a missing
one is zero thrust, counted; with nothing new for ``ask_again_s`` the step is sent again),
integrate Ts. After the last step, the final truth.

The caller passes liveness reports, decoded commands and the time (monotonic seconds) in, and
puts what :meth:`PlantProtocol.poll` returns. ``timer`` only measures (step and phase wall
times); no decision depends on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ringmpc.messages.links import LinkSchedule
from ringmpc.messages.names import ControlAction, PlantPhase, QpPath, Role, RunStatus
from ringmpc.messages.schemas import Command, Injection, InjectReply, RunControl, Sensing, Truth
from ringmpc.messages.typed import from_jsonable, to_jsonable
from ringmpc.plant.events import RunEvents
from ringmpc.plant.injections import LiveFaults, RunState
from ringmpc.plant.link_geometry import LinkGeometry
from ringmpc.plant.orbit import ReferenceOrbit
from ringmpc.plant.record import Traces
from ringmpc.plant.shell import Shell
from ringmpc.plant.spec import IntegratorSettings, WorldSpec
from ringmpc.plant.world import Plant, ring_plant

NO_LINKS = np.zeros((0, 4))  # a sensing's link rows under ideal links
NO_PAIRS = np.zeros((0, 5))  # the truth's under ideal links
ASK_AGAIN_S = 1.0  # no new command for this long: send the step again (lost to a router
# restart, say); nodes that answered resend their answers, receivers keep one per step
# A live token that answers nothing (a forged one in an open run, a node whose receiving
# thread died) must not cost every step the deadline: after this many misses in a row the
# satellite is "quiet" and waited for only QUIET_WAIT_SHARE of the deadline, until anything
# of its comes again (a late command too). Not zero: a plant that waits for nobody outruns
# every agent, each then always late, and the ring never catches up (tried: docs/FAULTS.md).
QUIET_AFTER_MISSES = 10
QUIET_WAIT_SHARE = 0.1


def build_plant(spec: WorldSpec) -> Plant:
    """The plant a WorldSpec describes."""
    ref = ReferenceOrbit(**spec.orbit)
    return ring_plant(
        ref,
        spec.dt_s,
        spec.satellites,
        spec.survivors,
        IntegratorSettings(**spec.integrator),
        perturbations(spec, ref.mu_m3_s2),
        Shell(**spec.shell) if spec.shell else None,
        spec.guidance,
        np.array(spec.initial_eci, dtype=float) if spec.initial_eci else None,
    )


def perturbations(spec: WorldSpec, mu_m3_s2: float):
    if not spec.forces:
        return None
    # brahe is imported only here, by a plant that has forces beyond two-body
    from ringmpc.plant.forces import ForceModel, Perturbations, Spacecraft

    model = spec.forces["model"]
    model = ForceModel(**(model | {"forces": tuple(model["forces"])}))
    craft = Spacecraft(**{k: tuple(v) for k, v in spec.forces["craft"].items()})
    if model.backend == "brahe":
        from ringmpc.plant.forces_library import LibraryPerturbations

        return LibraryPerturbations(model, craft, mu_m3_s2)
    return Perturbations(model, craft, mu_m3_s2)


def ideal_rows(count: int) -> np.ndarray:
    """Link rows for ``count`` ideal links: direct, no delay, no loss, planned."""
    rows = np.zeros((count, 4))
    rows[:, 3] = 1.0
    return rows


def named_pairs(named: list) -> np.ndarray:
    """The truth's link rows [a, b, state, loss, planned], each pair a < b once, from every
    sensing's (sat, ids, rows) (a pair is named from both ends: the lower keeps it)."""
    sats = np.repeat([sat for sat, _, _ in named], [len(seen) for _, seen, _ in named])
    others = np.array([j for _, seen, _ in named for j in seen], dtype=int)
    rows = np.concatenate([links for _, _, links in named])
    mine = others > sats
    return np.column_stack([sats[mine], others[mine], rows[mine][:, [0, 2, 3]]]).astype(float)


# What the plant's protocol asks its transport to put, one event class per kind (h11's style).
@dataclass(frozen=True)
class PutTruth:
    """The step's truth, to the observers (and CentMPC's station)."""

    message: Truth


@dataclass(frozen=True)
class PutSense:
    """Satellite ``to``'s sensing, to its agent (or the station)."""

    message: Sensing
    to: int


@dataclass(frozen=True)
class PutControl:
    """A run control (a deorbit, the end), to every node."""

    message: RunControl


@dataclass(frozen=True)
class PutHold:
    """Ask the orchestrator to carry out the network faults due at ``step`` (keys.hold); the
    step goes on once it answers (:meth:`PlantProtocol.on_released`)."""

    step: int


Put = PutTruth | PutSense | PutControl | PutHold


class PlantProtocol:
    def __init__(
        self, spec: WorldSpec, deadline_s: float, ready_s: float, timer: Callable[[], float],
        live_crashes: bool = True, holds: tuple[int, ...] = (),
    ):  # fmt: skip
        """``live_crashes``: an agent may be crashed live (each has a process of its own).
        ``holds``: the steps whose network faults the orchestrator carries out (between
        hosts, faults.host_*): each waits for it, so a fault holds from exactly its step,
        however late the orchestrator follows."""
        self.holds, self.released = frozenset(holds), -1  # the last step released
        self.spec, self.deadline_s, self.ready_s, self.timer = spec, deadline_s, ready_s, timer
        self.plant = build_plant(spec)
        self.ids = list(self.plant.ids)
        self.col = {sat: c for c, sat in enumerate(self.ids)}
        self.traces = Traces(self.ids, spec.steps)
        self.events = from_jsonable(RunEvents, spec.events, "world.events")
        schedule = (from_jsonable(LinkSchedule, spec.link_schedule, "world.link_schedule")
                    if spec.link_schedule else LinkSchedule())  # fmt: skip
        local = spec.controller != Role.CENTRAL
        self.live = LiveFaults(schedule, self.events, spec.steps, spec.satellites, local,
                               live_crashes)  # fmt: skip
        self.seen: dict[int, tuple[int, ...]] = {}  # whom each sensed last: the links there are
        self.geometry = (
            from_jsonable(LinkGeometry, spec.links, "world.links") if spec.links else None
        )
        # the step's links in the truth, for the viewer to draw: only when one is there to
        # draw them (built, they cost as much as the links themselves on a shell), and under
        # ideal links only when link faults may drop messages (the scenario's, or injected)
        self.links_in_truth = bool(spec.observers) and (
            self.geometry is not None or bool(spec.link_schedule)
        )
        self.alive: set[tuple[str, int]] = set()  # (role, node) with a live token
        self.token_step: dict[int, int] = {}  # agent -> the step when its token appeared
        self.commands: dict = {}
        self.applied: dict = {}  # the last step's applied commands, for the next truth
        self.step = 0
        self.steps_done = 0
        self.step_wall_s: list[float] = []
        self.phase_s: list[tuple[float, float, float]] = []  # publish, wait, integrate
        self.missed = np.zeros(len(self.ids), dtype=int)  # deadline misses per satellite
        self.in_a_row = np.zeros(len(self.ids), dtype=int)  # misses in a row, per satellite
        self.quiet: set[int] = set()  # live but answering nothing: waited for briefly
        self.counts = {"late_commands": 0, "foreign_commands": 0, "unexpected_commands": 0,
                       "quiet_agents": 0}  # fmt: skip
        self.sent_to: set[int] = set()  # satellites sent this step's sensing (commands due)
        # of those, the ones whose controller lives and whose command has not come: kept up
        # to date per command and per liveness change, so a step costs O(N), not O(N^2)
        self.outstanding: set[int] = set()
        self.step_puts: list[Put] = []  # this step's truth, sensing and notices (re-sent)
        self.rejoined_sats: list[int] = []  # restarted agents that answered at their step
        self.phase = PlantPhase.READY
        self.status = ""  # once done: complete | not ready | interrupted
        self.until: float | None = None  # the current wait's end (monotonic s)
        self.until_quiet = 0.0  # the wait's end for quiet satellites (QUIET_AFTER_MISSES)
        self.heard, self.asked = 0, 0.0  # commands counted, and when the step was last sent
        self.marks: list[float] = []  # timer marks of the step in progress

    # Inputs ----------------------------------------------------------------------------
    def on_presence(self, role: str, node: int, appeared: bool, alive: bool) -> None:
        """A liveness report: ``appeared`` for a token that came up, ``alive`` whether the
        node has any live token now."""
        was = (role, node) in self.alive
        (self.alive.add if alive else self.alive.discard)((role, node))
        if appeared and role == Role.AGENT:
            self.token_step[node] = self.step
            if node in self.col:  # a new process: waited for in full until it proves quiet
                self.quiet.discard(node)
                self.in_a_row[self.col[node]] = 0
        if was != alive and self.phase == PlantPhase.COLLECT:
            self.outstanding = (self.sent_to & self.awaited()) - set(self.commands)

    def on_command(self, msg: Command, key_sat: int | None) -> None:
        """A decoded command, as put on satellite ``key_sat``'s key."""
        if key_sat != msg.sat or msg.sat not in self.col:
            self.counts["foreign_commands"] += 1
            return
        if msg.sat in self.quiet:  # it answers again: waited for in full from now on
            self.quiet.discard(msg.sat)
            self.in_a_row[self.col[msg.sat]] = 0
        if msg.step != self.step:
            self.counts["late_commands"] += 1
        elif msg.sat not in self.sent_to:  # crashed or deorbited by the schedule, or joining
            self.counts["unexpected_commands"] += 1
        else:
            self.commands[msg.sat] = msg
            self.outstanding.discard(msg.sat)

    def on_released(self, step: int) -> None:
        """The orchestrator carried out the network faults of ``step``."""
        self.released = max(self.released, step)

    def on_inject(self, wanted: Injection) -> tuple[InjectReply, list[Put]]:
        """A fault injected live (plant/injections.py): the reply, and the notice to every
        node of one accepted. It holds from the next step boundary on (or a later step)."""
        if self.phase == PlantPhase.DONE:
            return InjectReply(self.step, False, "refused: the run is over"), []
        started = self.phase not in (PlantPhase.READY, PlantPhase.OBSERVERS)
        boundary = self.step + 1 if started else 0
        if not started and not self.seen:  # before step 0: whom each will sense at it
            cyl = self.plant.cylindrical()
            told = self.plant.told(cyl)
            self.seen = {
                sat: tuple(seen) for sat, seen, _ in self.sensed(cyl if told is None else told)
            }
        state = RunState(boundary, frozenset(self.plant.active_ids), self.seen)
        reply = self.live.take(wanted, state)
        if not reply.accepted:
            return reply, []
        self.events = self.live.events
        self.links_in_truth |= self.live.links_changed and bool(self.spec.observers)
        injection = self.live.accepted[-1][1]
        notice = RunControl(self.step, ControlAction.INJECTED, injection.describe(),
                            injection.sats, injection)  # fmt: skip
        return reply, [PutControl(notice)]

    def stop(self, status: str = RunStatus.INTERRUPTED) -> None:
        """Stopped from outside (a signal, the orchestrator's death): the step in progress is
        not finished."""
        if self.phase != PlantPhase.DONE:
            self.phase, self.status = PlantPhase.DONE, status

    # Who is waited for -------------------------------------------------------------------
    def controllers(self) -> set[tuple[str, int]]:
        if self.spec.controller == Role.CENTRAL:
            return {(Role.CENTRAL, 0)}
        return {(Role.AGENT, sat) for sat in self.ids}

    def observers(self) -> set[tuple[str, int]]:
        return {(role, 0) for role in self.spec.observers}

    def awaited(self) -> set[int]:
        """Satellites whose controller is alive: a dead agent's satellite is not waited for."""
        if self.spec.controller == Role.CENTRAL:
            return set(self.ids) if (Role.CENTRAL, 0) in self.alive else set()
        return {s for s in self.ids if (Role.AGENT, s) in self.alive}

    def rejoined(self, sat: int) -> bool:
        """An agent for ``sat`` is alive whose token appeared after the crash."""
        crash = self.events.crash_of(sat)
        return (Role.AGENT, sat) in self.alive and self.token_step.get(sat, -1) >= crash.step

    # The clock ---------------------------------------------------------------------------
    def poll(self, now_s: float) -> list[Put]:
        """Advance as far as what has arrived allows; what to send."""
        out: list[Put] = []
        while True:
            before = (self.phase, self.step)
            out += self._advance(now_s)
            if self.phase == PlantPhase.DONE or (self.phase, self.step) == before:
                return out

    def _advance(self, now_s: float) -> list[Put]:
        if self.phase == PlantPhase.READY:
            return self._wait_ready(now_s)
        if self.phase == PlantPhase.OBSERVERS:
            return self._wait_observers(now_s)
        if self.phase == PlantPhase.HOLD:
            return self._wait_hold(now_s)
        if self.phase == PlantPhase.RESTART:
            return self._wait_restarts(now_s)
        if self.phase == PlantPhase.COLLECT:
            return self._collect(now_s)
        return []

    def _wait_ready(self, now_s: float) -> list[Put]:
        self.until = now_s + self.ready_s if self.until is None else self.until
        if self.controllers() <= self.alive:
            self.phase, self.until = PlantPhase.OBSERVERS, now_s + self.spec.observer_grace_s
        elif now_s >= self.until:
            self.phase, self.status = PlantPhase.DONE, RunStatus.NOT_READY
        return []

    def _wait_observers(self, now_s: float) -> list[Put]:
        missing = self.observers() - self.alive
        assert self.until is not None  # every phase past READY sets its wait's end
        if missing and now_s < self.until:
            return []
        if missing:
            self.counts["observers_missing"] = len(missing)
        return self._start_step(0, now_s)

    def _start_step(self, k: int, now_s: float) -> list[Put]:
        """Step k's scheduled deorbits (announced, so the agent leaves) and restarts (the
        new agent's token is awaited, so it answers from exactly this step)."""
        self.step, self.commands, self.marks = k, {}, [self.timer()]
        gone = self.events.deorbits_at(k)
        for sat in gone:
            self.plant.deorbit(sat)
        self.step_puts = []  # sent again with the step's sensing when it is re-asked
        if gone:
            self.step_puts.append(PutControl(RunControl(k, ControlAction.DEORBIT, "", tuple(gone))))
        if k in self.holds and self.released < k:
            self.phase, self.until, self.asked = PlantPhase.HOLD, now_s + self.ready_s, now_s
            return [PutHold(k)]
        self.phase, self.until = PlantPhase.RESTART, now_s + self.ready_s
        return []

    def _wait_hold(self, now_s: float) -> list[Put]:
        """Until the orchestrator says the step's network faults are done (asked again each
        ASK_AGAIN_S), at most ``ready_s``: then the step goes on without (counted)."""
        assert self.until is not None  # set by _start_step
        if self.released < self.step and now_s < self.until:
            if now_s - self.asked <= ASK_AGAIN_S:
                return []
            self.asked = now_s
            return [PutHold(self.step)]
        if self.released < self.step:
            self.counts["holds_unanswered"] = self.counts.get("holds_unanswered", 0) + 1
        self.phase, self.until = PlantPhase.RESTART, now_s + self.ready_s
        return []

    def _wait_restarts(self, now_s: float) -> list[Put]:
        restarting = self.events.restarts_at(self.step)
        assert self.until is not None  # set by _start_step
        if not all(self.rejoined(sat) for sat in restarting) and now_s < self.until:
            return []
        back = [sat for sat in restarting if self.rejoined(sat)]
        self.rejoined_sats += back
        missed = len(restarting) - len(back)
        self.counts["restarts_missed"] = self.counts.get("restarts_missed", 0) + missed
        return self._publish(now_s)

    def _publish(self, now_s: float) -> list[Put]:
        """The truth (ring members only) and each answering satellite's sensing."""
        k, plant = self.step, self.plant
        cyl = plant.cylindrical()
        told = self.record(self.traces, k, cyl)  # mean guidance: the mean states; else cyl
        truth_at = len(self.step_puts)  # the truth goes first; its links once they are known
        due = self.awaited()
        self.sent_to = set()
        named, sent_states = [], []  # geometric links: every sensing's, and those sent
        for sat, seen, links in self.sensed(told):
            if self.links_in_truth:  # ideal links: every sensed one direct, planned
                named.append((sat, seen, links if len(links) else ideal_rows(len(seen))))
            if not self.events.controlled(sat, k):
                continue  # a crashed agent gets nothing until its restart step
            rows = [self.col[j] for j in seen]
            self.seen[sat] = ids = tuple(seen)
            fix = plant.state_eci[self.col[sat]].copy() if self.spec.navigation_fix else None
            sensing = Sensing(k, sat, told[self.col[sat]], ids, told[rows].reshape(-1, 6),
                              links, self.live.announced, fix)  # fmt: skip
            if self.geometry is not None:
                sent_states.append(links[:, 0])
            self.step_puts.append(PutSense(sensing, sat))
            if sat in due:
                self.sent_to.add(sat)
        if sent_states:
            self.traces.count_links(k, np.concatenate(sent_states))
        pairs = named_pairs(named) if named else NO_PAIRS
        self.step_puts.insert(truth_at, PutTruth(self.truth_message(cyl, pairs)))
        self.outstanding = (self.sent_to & due) - set(self.commands)
        self.phase, self.until = PlantPhase.COLLECT, now_s + self.deadline_s
        self.until_quiet = now_s + QUIET_WAIT_SHARE * self.deadline_s
        self.heard, self.asked = 0, now_s
        self.marks.append(self.timer())
        return list(self.step_puts)

    def sensed(self, told: np.ndarray):
        """(sat, the ids it senses, its link rows) of every ring satellite: under geometric
        links from the true positions (plant/link_geometry.py), else no rows."""
        per_side = self.spec.per_side
        if self.geometry is None:
            for sat, seen in self.plant.sensing_from(told, per_side).items():
                yield sat, seen, NO_LINKS
        else:
            for sat, (seen, links) in self.plant.links_from(told, per_side, self.geometry).items():
                yield sat, seen, links

    def truth_message(self, cyl: np.ndarray, links: np.ndarray | None = None) -> Truth:
        """The ring's states now, the commands applied over the step before, and (geometric
        links) the step's links."""
        on = self.plant.active
        ring = tuple(self.plant.active_ids)
        links = NO_PAIRS if links is None else links
        return Truth(
            self.step, self.plant.t_s, ring, self.plant.state_eci[on], cyl[on], **self.applied,
            links=links,
        )  # fmt: skip

    def _collect(self, now_s: float) -> list[Put]:
        """Wait for the commands of the satellites sent sensing whose agent still lives."""
        assert self.until is not None  # set by _publish
        if self.waiting(now_s):
            if len(self.commands) > self.heard:
                self.heard, self.asked = len(self.commands), now_s
            elif now_s - self.asked > min(ASK_AGAIN_S, self.deadline_s / 3):
                self.counts["asked_again"] = self.counts.get("asked_again", 0) + 1
                self.asked = now_s
                return list(self.step_puts)
            return []
        self.marks.append(self.timer())
        self._apply()
        self.marks.append(self.timer())
        t0, t1, t2, t3 = self.marks
        self.steps_done = self.step + 1
        self.step_wall_s.append(t3 - t0)
        self.phase_s.append((t1 - t0, t2 - t1, t3 - t2))
        if self.steps_done < self.spec.steps:
            return self._start_step(self.steps_done, now_s)
        return self._finish_steps()

    def wake_at(self) -> float | None:
        """When the current wait ends (monotonic s), None when nothing is waited for."""
        if self.until is None:
            return None
        if self.phase == PlantPhase.COLLECT and self.outstanding and self.outstanding <= self.quiet:
            return min(self.until, self.until_quiet)
        return self.until

    def waiting(self, now_s: float) -> bool:
        """Commands still due: a loud satellite's up to the deadline, a quiet one's (see
        QUIET_AFTER_MISSES) up to its share of it."""
        if not self.outstanding or self.until is None or now_s >= self.until:
            return False
        return now_s < self.until_quiet or not self.outstanding <= self.quiet

    def _apply(self) -> None:
        k, step_time = self.step, 0.0
        central = self.spec.controller == Role.CENTRAL
        applied = []
        for sat, col in self.col.items():
            cmd = self.commands.get(sat)
            if cmd is None:
                # zero thrust: the row stays zero, path "missing"; a miss if it was due
                due = self.plant.active[col] and self.events.controlled(sat, k)
                self.missed[col] += due
                if due and sat in self.sent_to:  # a live agent's: quiet after so many
                    self.in_a_row[col] += 1
                    if self.in_a_row[col] == QUIET_AFTER_MISSES:
                        self.quiet.add(sat)
                        self.counts["quiet_agents"] += 1
                continue
            self.in_a_row[col] = 0
            self.traces.record_command(k, col, cmd)
            applied.append(cmd)
            step_time = max(step_time, cmd.solve_s) if central else step_time + cmd.solve_s
        self.traces.step_solve_s[k] = step_time
        self.plant.advance(self.traces.accel_rtn_m_s2[k])
        self.applied = {
            "applied_ids": tuple(cmd.sat for cmd in applied),
            "applied_accel_rtn_m_s2": np.array([c.accel_rtn_m_s2 for c in applied]).reshape(-1, 3),
            "applied_setpoint_theta_rad": np.array([c.setpoint_theta_rad for c in applied]),
            "applied_solve_s": step_time,
            "applied_fallbacks": sum(c.qp_path == QpPath.FALLBACK for c in applied),
        }

    def _finish_steps(self) -> list[Put]:
        self.step = self.spec.steps
        cyl = self.plant.cylindrical()
        self.record(self.traces, self.step, cyl)
        self.phase, self.status = PlantPhase.DONE, RunStatus.COMPLETE
        return [PutTruth(self.truth_message(cyl))]

    # The end -----------------------------------------------------------------------------
    def final_traces(self) -> Traces:
        """What was simulated: after an unfinished run, the truth up to the last full step."""
        done = self.steps_done
        if done >= self.spec.steps:
            return self.traces
        traces = self.traces.truncated(done)
        self.record(traces, done, self.plant.cylindrical())
        return traces

    def record(self, traces: Traces, k: int, cyl: np.ndarray) -> np.ndarray:
        """Step k's truth into ``traces``, and (mean guidance) the mean states; returns what
        the controllers are told."""
        plant = self.plant
        traces.record_truth(k, cyl, plant.state_eci, plant.active)
        told = plant.told(cyl)
        if told is None:
            return cyl
        traces.record_mean(k, told)
        return told

    def injections(self) -> dict:
        """result.json's ``injections``: each fault injected live, accepted or refused, with
        the step it came at (the plant's next boundary) and the faults the run flew with."""
        live = self.live
        if not live.accepted and not live.refused:
            return {}
        accepted = [to_jsonable(inj) | {"came_at_step": at, "text": inj.describe()}
                    for at, inj in live.accepted]  # fmt: skip
        refused = [to_jsonable(inj) | {"came_at_step": at, "why": why}
                   for at, inj, why in live.refused]  # fmt: skip
        return {"accepted": accepted, "refused": refused, "faults": live.as_faults()}

    def meta(self) -> dict:
        return {
            "injections": self.injections(),
            "status": self.status,
            "steps_completed": self.steps_done,
            "deadline_misses": self.missed.tolist(),
            "rejoined": self.rejoined_sats,
            "step_wall_s": self.step_wall_s,
            "phase_s": self.phase_s,
            "rhs_evaluations": self.plant.rhs_evaluations,
        }
