"""The inter-satellite link fault model: seeded drops, scheduled cuts and partitions, delay.

Pure and deterministic: whether the message a satellite sends to another at step k is lost
depends only on (seed, sender, receiver, step), so the in-process run and the swarm (where the
sender applies it before putting, and the receiver uses it to know what not to wait for) give
the same result under the same faults.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinkFaults:
    seed: int = 0
    drop: float = 0.0  # probability that one message on one directed link is lost
    delay_steps: int = 0  # a plan made at step k is usable from step k + 1 + delay_steps
    cuts: tuple[tuple[int, int, int, int], ...] = ()  # (sender, receiver, first, last step)
    partitions: tuple[tuple[int, int, frozenset], ...] = ()  # (first, last, ids cut off)

    @property
    def active(self) -> bool:
        return bool(self.drop or self.delay_steps or self.cuts or self.partitions)

    def dropped(self, sender: int, receiver: int, step: int, rnd: int = 0) -> bool:
        """Is the message ``sender`` sends ``receiver`` at ``step`` lost? ``rnd``: the round
        of a step with several exchanges (dmpc-coop), each drawn on its own; cuts and
        partitions hold for whole steps."""
        for s, r, first, last in self.cuts:
            if s == sender and r == receiver and first <= step <= last:
                return True
        for first, last, group in self.partitions:
            if first <= step <= last and ((sender in group) != (receiver in group)):
                return True
        if self.drop <= 0.0:
            return False
        entropy = [self.seed, sender, receiver, step] + ([rnd] if rnd else [])
        draw = np.random.default_rng(entropy).random()
        return bool(draw < self.drop)

    def to_json(self) -> dict:
        return {
            "seed": self.seed,
            "drop": self.drop,
            "delay_steps": self.delay_steps,
            "cuts": [list(c) for c in self.cuts],
            "partitions": [[first, last, *sorted(group)] for first, last, group in self.partitions],
        }

    @classmethod
    def from_json(cls, data: dict) -> LinkFaults:
        return cls(
            seed=int(data.get("seed", 0)),
            drop=float(data.get("drop", 0.0)),
            delay_steps=int(data.get("delay_steps", 0)),
            cuts=tuple(tuple(int(v) for v in c) for c in data.get("cuts", ())),
            partitions=tuple(
                (int(p[0]), int(p[1]), frozenset(int(i) for i in p[2:]))
                for p in data.get("partitions", ())
            ),
        )


NO_FAULTS = LinkFaults()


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
