"""The inter-satellite link fault model: seeded drops, scheduled cuts and partitions, delay.

Pure and deterministic: whether the message a satellite sends to another at step k is lost
depends only on (seed, sender, receiver, step), so the in-process run and the swarm (where the
sender applies it before putting, and the receiver uses it to know what not to wait for) give
the same result under the same faults.

Two loss processes, both with the mean rate ``drop`` per directed link and step:

- ``"independent"``: every message is lost on its own draw (Bernoulli).
- ``"gilbert-elliott"``: each directed link is a two-state Markov chain, good (nothing lost)
  and bad (each message lost with probability ``burst_loss``), staying bad for
  ``burst_steps`` steps on average; the chance of turning bad is set so that the mean loss
  is ``drop``. The chain starts in its stationary distribution and is drawn from
  (seed, sender, receiver) alone, so it is the same in every process.

Under geometric links (``geometric``, plant/link_geometry.py) the plant announces with each
satellite's sensing the state of its links that step: direct, relayed or out of sight, the
delay in steps and the loss probability of a link budget. :class:`LinkHistory` keeps what was
announced and composes it with the model above: a message is lost when its link is out, when
the budget's draw loses it, or when the model above drops it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property, lru_cache

import numpy as np

LOSS_MODELS = ("independent", "gilbert-elliott")
DIRECT, RELAYED, OUT = 0, 1, 2  # a geometric link's state, as the plant announces it
LINK_COLUMNS = 4  # a sensing's link row: [state, delay steps, loss probability, planned 0/1]
LINK_STATES = ("direct", "relayed", "out")  # their names, in that order
_BUDGET_TAG = 0x1B7D  # keeps the link budget's draws apart from the drop model's
_CHAIN_BLOCK = 256  # steps of a link's chain drawn at once
_CHAIN_TAG = 0x6745  # keeps the chain's draws apart from the per-message ones
_WINDOW_TAG = 0x3D1F  # a drop window's draws: apart from the model's and each other's


def gilbert_elliott_rates(
    drop: float, burst_steps: float, burst_loss: float
) -> tuple[float, float]:
    """(P(good -> bad), P(bad -> good)) per step for mean loss ``drop``; ValueError when the
    mean cannot be reached (drop must be <= burst_loss * L / (L + 1), L = burst_steps)."""
    leave = 1.0 / burst_steps
    bad_share = drop / burst_loss
    enter = leave * bad_share / (1.0 - bad_share) if bad_share < 1.0 else np.inf
    if not enter <= 1.0:
        limit = burst_loss * burst_steps / (burst_steps + 1.0)
        raise ValueError(
            f"must be <= {limit:.4g} with link_burst_steps = {burst_steps:g} and "
            f"link_burst_loss = {burst_loss:g} (longer or lossier bursts reach more), "
            f"got {drop:g}"
        )
    return float(enter), float(leave)


@lru_cache(maxsize=4096)
def _chain_block(
    seed: int, sender: int, receiver: int, enter: float, leave: float, block: int,
    stream: tuple[int, ...] = (_CHAIN_TAG,),
):  # fmt: skip
    """(the chain's states over one block of steps, True: bad; its state after the block).
    ``stream``: whose chain (the drop model's, or a drop window's: each its own draws)."""
    if block == 0:
        start = np.random.default_rng([seed, sender, receiver, *stream]).random()
        bad = bool(start < enter / (enter + leave))  # the stationary share of bad steps
    else:
        bad = _chain_block(seed, sender, receiver, enter, leave, block - 1, stream)[1]
    moves = np.random.default_rng([seed, sender, receiver, *stream, block + 1]).random(_CHAIN_BLOCK)
    states = np.empty(_CHAIN_BLOCK, dtype=bool)
    for i, u in enumerate(moves):
        states[i] = bad
        bad = bool(u >= leave) if bad else bool(u < enter)
    return states, bad


@dataclass(frozen=True)
class LinkFaults:
    seed: int = 0
    drop: float = 0.0  # probability that one message on one directed link is lost
    delay_steps: int = 0  # a plan made at step k is usable from step k + 1 + delay_steps
    cuts: tuple[tuple[int, int, int, int], ...] = ()  # (sender, receiver, first, last step)
    # (first, last, id, ...): the ids cut off from the rest in steps first..last
    partitions: tuple[tuple[int, ...], ...] = ()
    loss_model: str = "independent"  # or "gilbert-elliott" (bursts; see the module)
    burst_steps: float = 5.0  # gilbert-elliott: mean steps a link stays bad
    burst_loss: float = 1.0  # gilbert-elliott: probability a message is lost while bad
    geometric: bool = False  # the plant announces each link's state (plant/link_geometry.py)
    geometric_delay_max_steps: int = 0  # the most steps geometry can add to delay_steps
    geometric_sight_rad: float = 0.0  # the widest angle in direct sight on the ring (rad)
    # (first, last, drop, burst_steps, burst_loss): a drop model of its own in steps
    # first..last, composed with the one above; burst_steps 0: independent drops, else
    # gilbert-elliott bursts (faults.drop_windows; injected live, messages/injections.py)
    windows: tuple[tuple[float, float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.loss_model not in LOSS_MODELS:
            raise ValueError(
                f"loss_model must be one of {', '.join(LOSS_MODELS)}, got {self.loss_model!r}"
            )

    @property
    def active(self) -> bool:
        return bool(
            self.drop or self.delay_steps or self.cuts or self.partitions or self.geometric
            or self.windows
        )  # fmt: skip

    def dropped(self, sender: int, receiver: int, step: int, rnd: int = 0) -> bool:
        """Is the message ``sender`` sends ``receiver`` at ``step`` lost? ``rnd``: the round
        of a step with several exchanges (dmpc-coop), each drawn on its own; cuts and
        partitions hold for whole steps."""
        for s, r, first, last in self.cuts:
            if s == sender and r == receiver and first <= step <= last:
                return True
        for first, last, group in self._partition_groups:
            if first <= step <= last and ((sender in group) != (receiver in group)):
                return True
        if self.drop > 0.0 and self._model_drops(sender, receiver, step, rnd):
            return True
        for i, window in enumerate(self.windows):
            if window[0] <= step <= window[1] and self._window_drops(
                i, sender, receiver, step, rnd
            ):
                return True
        return False

    def _model_drops(self, sender: int, receiver: int, step: int, rnd: int) -> bool:
        rate = self.drop
        if self.loss_model == "gilbert-elliott":
            if not self.link_bad(sender, receiver, step):
                return False
            if self.burst_loss >= 1.0:
                return True
            rate = self.burst_loss
        entropy = [self.seed, sender, receiver, step] + ([rnd] if rnd else [])
        draw = np.random.default_rng(entropy).random()
        return bool(draw < rate)

    def _window_drops(self, i: int, sender: int, receiver: int, step: int, rnd: int) -> bool:
        """Window i's own model: independent draws, or its own gilbert-elliott chain."""
        _, _, rate, burst_steps, burst_loss = self.windows[i]
        if burst_steps > 0:
            enter, leave = self._window_rates[i]
            block, at = divmod(step, _CHAIN_BLOCK)
            stream = self._window_streams[i]
            if not _chain_block(self.seed, sender, receiver, enter, leave, block, stream)[0][at]:
                return False
            rate = burst_loss
            if rate >= 1.0:
                return True
        entropy = [self.seed, sender, receiver, step, rnd, *self._window_streams[i]]
        return bool(np.random.default_rng(entropy).random() < rate)

    @cached_property
    def _window_streams(self) -> tuple[tuple[int, int, int], ...]:
        """Each window's draws: keyed by its first step and its place among the windows that
        share it, not by its index, so a window that ends early (a live "drop-stop",
        plant/injections.py) leaves every other window's draws as they were."""
        streams: list[tuple[int, int, int]] = []
        seen: dict[int, int] = {}
        for w in self.windows:
            first = int(w[0])
            seen[first] = seen.get(first, -1) + 1
            streams.append((_WINDOW_TAG, first, seen[first]))
        return tuple(streams)

    @cached_property
    def _window_rates(self) -> tuple[tuple[float, float], ...]:
        return tuple(
            gilbert_elliott_rates(w[2], w[3], w[4]) if w[3] > 0 else (0.0, 1.0)
            for w in self.windows
        )

    @cached_property
    def _chain_rates(self) -> tuple[float, float]:
        return gilbert_elliott_rates(self.drop, self.burst_steps, self.burst_loss)

    def link_bad(self, sender: int, receiver: int, step: int) -> bool:
        """Is the directed link in its bad state at ``step`` (gilbert-elliott)?"""
        enter, leave = self._chain_rates
        block, i = divmod(step, _CHAIN_BLOCK)
        return bool(_chain_block(self.seed, sender, receiver, enter, leave, block)[0][i])

    @cached_property
    def _partition_groups(self) -> tuple[tuple[int, int, frozenset[int]], ...]:
        return tuple((p[0], p[1], frozenset(p[2:])) for p in self.partitions)


NO_FAULTS = LinkFaults()


@dataclass(frozen=True)
class LinkSchedule:
    """The scheduled link faults in force once faults were injected live (messages/schemas.py
    Injection): LinkFaults' cuts, partitions and drop windows, whole. The plant sends it with
    every sensing from then on, so every agent, a restarted one too, holds the same."""

    cuts: tuple[tuple[int, int, int, int], ...] = ()
    partitions: tuple[tuple[int, ...], ...] = ()
    windows: tuple[tuple[float, float, float, float, float], ...] = ()

    @classmethod
    def of(cls, faults: LinkFaults) -> LinkSchedule:
        return cls(faults.cuts, faults.partitions, faults.windows)

    def onto(self, faults: LinkFaults) -> LinkFaults:
        """``faults`` with this schedule in place of its own."""
        return replace(faults, cuts=self.cuts, partitions=self.partitions, windows=self.windows)


def planned_with(front: list[int], back: list[int], per_side: int) -> set[int]:
    """Whom a satellite wants to plan with among those it reaches, ``front`` ahead and
    ``back`` behind, each nearest first in ring order: as many on each side as it reaches on
    both, at most ``per_side``, so the mean of their offsets is still its place in an equally
    spaced ring; when it reaches nobody on one side, the nearest on the other. The plant
    announces a link as planned when both ends want it (the handshake of a link layer), so
    neighbor relations stay mutual (plant/link_geometry.py)."""
    keep = min(len(front), len(back), per_side)
    if keep:
        return set(front[:keep] + back[:keep])
    return set((front or back)[:1])


def message_lost(
    faults: LinkFaults, sender: int, receiver: int, step: int, state: int, loss: float,
    rnd: int = 0,
) -> bool:  # fmt: skip
    """Is a message lost on a link of ``state`` (DIRECT, RELAYED, OUT) with a link budget's
    ``loss``: out of sight, lost by the budget's draw, or dropped by the fault model."""
    if state == OUT:
        return True
    if loss > 0.0:
        entropy = [faults.seed, sender, receiver, step, rnd, _BUDGET_TAG]
        if np.random.default_rng(entropy).random() < loss:
            return True
    return faults.dropped(sender, receiver, step, rnd)


class LinkHistory:
    """One satellite's view of its links: the fault model, and what the plant announced of
    each link at each recent step (geometric links; nothing kept otherwise). Both ends of a
    link are told the same row, so sender and receiver agree on every message."""

    def __init__(self, sat: int, faults: LinkFaults):
        self.sat, self.faults, self.launched = sat, faults, faults
        self.by_step: dict[int, dict[int, tuple[int, int, float]]] = {}  # step -> other -> row
        self.schedule: LinkSchedule | None = None  # the plant's, once faults were injected

    def record(self, step: int, ids, rows, schedule: LinkSchedule | None = None) -> None:
        """Step ``step``'s announced rows [state, delay steps, loss, ...] of the links to
        ``ids``, and the link schedule in force (None: the scenario's)."""
        if schedule is not None and schedule != self.schedule:
            self.schedule, self.faults = schedule, schedule.onto(self.launched)
        if self.faults.geometric and len(rows):
            self.by_step[step] = {
                j: (int(r[0]), int(r[1]), float(r[2])) for j, r in zip(ids, rows, strict=True)
            }

    def forget_before(self, step: int) -> None:
        for s in [s for s in self.by_step if s < step]:
            del self.by_step[s]

    def row(self, other: int, step: int) -> tuple[int, int, float] | None:
        return self.by_step.get(step, {}).get(other)

    def dropped(self, sender: int, receiver: int, step: int, rnd: int = 0) -> bool:
        """Is the message ``sender`` sends ``receiver`` at ``step`` (round ``rnd``) lost? A
        link not announced (before the first step, or not among ours) is the model's alone."""
        row = self.row(receiver if sender == self.sat else sender, step)
        state, loss = (DIRECT, 0.0) if row is None else (row[0], row[2])
        return message_lost(self.faults, sender, receiver, step, state, loss, rnd)

    def extra_delay(self, other: int, step: int) -> int:
        """Steps the geometry adds to the delay of the plan ``other`` made at ``step``."""
        row = self.row(other, step)
        return 0 if row is None else row[1]


FAULT_COUNTERS = ("dropped", "delayed", "plan_shifted", "plan_sensed")


def fault_counters() -> dict[str, int]:
    return dict.fromkeys(FAULT_COUNTERS, 0)


def count_plan_fallbacks(counts: dict, k: int, faults: LinkFaults, decision, stale: set) -> None:
    """Count how a DMPC-IS decision did without fresh plans (none are due before the first
    plan can arrive, at step 1 + delay)."""
    if k < 1 + faults.delay_steps:
        return
    counts["plan_sensed"] += decision.plans_missing
    counts["plan_shifted"] += len(stale & set(decision.neighbors.ids))
