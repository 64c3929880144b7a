"""Typed, versioned message schemas (frozen dataclasses). Arrays are float64, SI units.

Every message carries the integer ``step`` it belongs to; senders are named by ``sat``
(or ``sender`` for links). Shapes are fixed per type and checked on decode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ringmpc.messages.links import LINK_COLUMNS, OUT, LinkSchedule
from ringmpc.messages.names import ControlAction, InjectAction, MessageKind

SCHEMA_VERSION = 8  # 2: neighbor_*, accel_rtn_m_s2 and eci_m (unit and frame in the names);
# 3: the command's rounds and residual_rad (dmpc-coop reports its exchanges per step);
# 4: the truth's applied_* (what the plant applied over the step before: the viewer's commands);
# 5: PluginRound (a plugin controller's rounds); 6: the sensing's and the truth's links;
# 7: faults injected live (Injection, InjectReply, the sensing's link_schedule);
# 8: the sensing's own_eci_m (the navigation fix a controller that models forces is given)
MAX_AHEAD = 100  # lockstep window: a node refuses a message further ahead of it than this


def _array(values, shape_tail: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    return arr.reshape((-1, *shape_tail)) if shape_tail else arr.reshape(-1)


@dataclass(frozen=True)
class Sensing:
    """Plant -> agent: own state and the sensed current states of nearby satellites."""

    step: int
    sat: int
    own: np.ndarray  # (6,) cylindrical state
    neighbor_ids: tuple[int, ...]
    neighbor_states: np.ndarray  # (len(neighbor_ids), 6)
    # geometric links only: (len(neighbor_ids), 4) rows [state (messages.links: DIRECT,
    # RELAYED, OUT), delay in steps, loss probability, planned: both ends plan with it (1)
    # or not (0), messages.links.planned_with] of the link to each; (0, 4) otherwise
    links: np.ndarray = field(default_factory=lambda: np.zeros((0, LINK_COLUMNS)))
    # once faults were injected live: the link faults in force (None: the scenario's)
    link_schedule: LinkSchedule | None = None
    # the satellite's own navigation fix, (6,) ECI position m and velocity m/s, osculating:
    # only when its controller models forces on board (agents/feedforward.py); else None
    own_eci_m: np.ndarray | None = None

    def sensed(self) -> dict[int, np.ndarray]:
        """The neighbors this satellite plans with: all it senses, or under geometric links
        the ones whose link is planned (in reach, never out of sight)."""
        if not len(self.links):
            return dict(zip(self.neighbor_ids, self.neighbor_states, strict=True))
        return {
            i: x
            for i, x, row in zip(self.neighbor_ids, self.neighbor_states, self.links, strict=True)
            if row[0] != OUT and row[3] == 1.0
        }


@dataclass(frozen=True)
class NeighborPlan:
    """Agent -> neighbor (one inter-satellite link): the predicted trajectory made at step."""

    step: int
    sender: int
    states: np.ndarray  # (Np, 6) x(step+1)..x(step+Np), theta not wrapped


@dataclass(frozen=True)
class CoopRound:
    """Agent -> neighbors (dmpc-coop): its values after one local update of a step's
    distributed solve (agents.cooperative). Terminal angles, each from its owner's current
    angle: ``terminal_rad`` the sender's, ``copies_rad[k]`` its copy of neighbor
    ``copy_ids[k]``'s."""

    step: int
    sender: int
    round: int  # 1, 2, ...: the sender's update of the step this follows
    terminal_rad: float
    copy_ids: tuple[int, ...]
    copies_rad: np.ndarray  # (len(copy_ids),)
    # the sender's edge of each copy as it entered this update: consensus value (rad) and
    # dual, which the copy's owner adopts (agents.cooperative: the holder's edge is the truth)
    edge_z_rad: np.ndarray  # (len(copy_ids),)
    edge_dual: np.ndarray  # (len(copy_ids),)
    settled: bool  # its residuals were within tolerance before this update
    final: bool  # its last update of the step


@dataclass(frozen=True)
class PluginRound:
    """Agent -> neighbors (a plugin's rounds controller, agents/api.py RoundsControl): the
    values of one of its updates of a step."""

    step: int
    sender: int
    round: int  # 1, 2, ...: the sender's update of the step this follows
    values: np.ndarray  # (n,) what the controller tells each chosen neighbor
    final: bool  # its last update of the step


@dataclass(frozen=True)
class Command:
    """Agent (or the central node) -> plant: the acceleration to hold over the next Ts."""

    step: int
    sat: int
    accel_rtn_m_s2: np.ndarray  # (3,) radial, along-track, normal
    setpoint_theta_rad: float
    solve_s: float  # controller time for this decision (CentMPC: the joint solve)
    qp_path: str  # unconstrained | clarabel | fallback
    plans_missing: int = 0
    rounds: int = 0  # dmpc-coop: neighbor exchanges this step took (0: not iterative)
    residual_rad: float = 0.0  # dmpc-coop: the residual the last of them saw


def _no_rows(width: int):
    return field(default_factory=lambda: np.zeros((0, width)) if width else np.zeros(0))


@dataclass(frozen=True)
class Truth:
    """Plant -> observers: every live satellite's true state at the start of a step, and what
    the plant applied over the step before (step - 1; nothing at step 0): the commands that
    came in time, as their senders reported them. An observer needs no command of its own
    (the viewer: 35 messages a step fewer on the paper's scenario, docs/PERFORMANCE.md)."""

    step: int
    t_s: float
    ids: tuple[int, ...]
    eci_m: np.ndarray  # (M, 6) ECI position m, velocity m/s
    cyl: np.ndarray  # (M, 6)
    applied_ids: tuple[int, ...] = ()  # the satellites whose command was applied
    applied_accel_rtn_m_s2: np.ndarray = _no_rows(3)  # (len(applied_ids), 3)
    applied_setpoint_theta_rad: np.ndarray = _no_rows(0)  # (len(applied_ids),)
    applied_solve_s: float = 0.0  # the controllers' time (summed; CentMPC: its joint solve)
    applied_fallbacks: int = 0  # commands that took the fallback path
    # geometric links only: (K, 5) rows [a, b, state, loss, planned] of each pair a < b that a
    # sensing named this step (messages.links: state DIRECT, RELAYED, OUT; the viewer draws them)
    links: np.ndarray = _no_rows(5)


NOW = -1  # an Injection's step: the next step boundary


@dataclass(frozen=True)
class Injection:
    """Operator -> plant (`ringmpc inject`, a query): a fault for a running swarm, from
    ``step`` on (NOW: the next step boundary); once accepted, the plant's record of it, with
    the step it takes effect from (plant/injections.py)."""

    step: int
    action: InjectAction
    sats: tuple[int, ...] = ()  # cut, restore: (sender, receiver); partition: its ids; ...
    drop: float = 0.0  # drop: the probability per directed link and message (the mean)
    burst_steps: float = 0.0  # drop: 0 independent drops, else gilbert-elliott's mean burst
    burst_loss: float = 1.0  # drop with bursts: the loss probability while bad

    def describe(self) -> str:
        """One line: what it does, from which step."""
        a, ids = self.action, self.sats
        what = {
            InjectAction.CUT: lambda: f"cut {ids[0]} -> {ids[1]}",
            InjectAction.RESTORE: lambda: f"restore {ids[0]} -> {ids[1]}",
            InjectAction.PARTITION: lambda: "partition " + ",".join(map(str, ids)),
            InjectAction.DROP: lambda: f"drop {self.drop:g}"
            + (f" in bursts of {self.burst_steps:g} steps (loss {self.burst_loss:g})"
               if self.burst_steps else ""),
        }.get(a, lambda: f"{a} " + ",".join(map(str, ids)) if ids else str(a))()  # fmt: skip
        return what + (" now" if self.step == NOW else f" from step {self.step}")


@dataclass(frozen=True)
class InjectReply:
    """Plant -> operator: the injection accepted from ``step``, or refused (``text`` says
    why in one line; ``step``: the plant's next step boundary)."""

    step: int
    accepted: bool
    text: str


@dataclass(frozen=True)
class RunControl:
    """Plant / orchestrator -> everyone: lifecycle of the run."""

    step: int
    action: ControlAction  # stop: the run is over; deorbit: ``sats`` leave the ring now
    reason: str = ""
    sats: tuple[int, ...] = ()  # the satellites the action concerns (deorbit)
    injection: Injection | None = None  # injected: the fault accepted (its step: from when)


@dataclass(frozen=True)
class NodeStats:
    """Any node -> orchestrator at exit: what it sent and what it had to do without."""

    step: int
    role: str  # agent | plant | central
    node: int  # satellite id, or 0
    counters: dict = field(default_factory=dict)


MESSAGE_TYPES = {
    MessageKind.SENSE: Sensing,
    MessageKind.PLAN: NeighborPlan,
    MessageKind.ROUND: CoopRound,
    MessageKind.PLUGIN_ROUND: PluginRound,
    MessageKind.CMD: Command,
    MessageKind.TRUTH: Truth,
    MessageKind.CONTROL: RunControl,
    MessageKind.STATS: NodeStats,
    MessageKind.INJECT: Injection,
    MessageKind.INJECT_REPLY: InjectReply,
}
TYPE_TAGS = {cls: tag for tag, cls in MESSAGE_TYPES.items()}
CONTROL_ACTIONS = tuple(ControlAction)
