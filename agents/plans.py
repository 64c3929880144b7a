"""What a satellite remembers of its neighbors' plans, and how it degrades without them.

A plan made at step s by neighbor j is scheduled for use at step s + 1 + delay. At step k the
freshest plan that is due is used, shifted by its age (its states from step k on, the last one
held); a plan more than ``max_age`` steps past its due step is too old, and the neighbor's
sensed state is used instead. Both fallbacks are counted by the caller.
"""

from __future__ import annotations

import numpy as np


def shift_plan(states: np.ndarray, by: int) -> np.ndarray:
    """Drop the first ``by`` predicted states and hold the last one (shape kept)."""
    if by <= 0:
        return states
    by = min(by, len(states) - 1)
    return np.vstack([states[by:], np.repeat(states[-1:], by, axis=0)])


class PlanMemory:
    def __init__(self, max_age: int, delay_steps: int = 0):
        self.max_age, self.delay = max_age, delay_steps
        self.plans: dict[int, dict[int, np.ndarray]] = {}  # sender -> step made -> states

    def receive(self, sender: int, step: int, states: np.ndarray) -> None:
        self.plans.setdefault(sender, {})[step] = states

    def usable(self, k: int, senders) -> tuple[dict[int, np.ndarray], set[int]]:
        """({sender: plan as of step k}, senders whose plan is stale, i.e. shifted)."""
        out, stale = {}, set()
        for j in senders:
            due = [s for s in self.plans.get(j, ()) if s + 1 + self.delay <= k]
            if not due:
                continue
            s = max(due)
            lateness = k - (s + 1 + self.delay)
            if lateness > self.max_age:
                continue
            out[j] = shift_plan(self.plans[j][s], k - 1 - s)
            if lateness > 0:
                stale.add(j)
        return out, stale

    def forget_before(self, k: int) -> None:
        """Drop plans that can no longer be used at step k or later."""
        horizon = k - 2 - self.delay - self.max_age  # one more: the node checks it was sending
        for by_step in self.plans.values():
            for s in [s for s in by_step if s < horizon]:
                del by_step[s]

    def drop_made_before(self, step: int) -> None:
        """Forget every plan made before ``step`` (a restarted agent starts afresh)."""
        for by_step in self.plans.values():
            for s in [s for s in by_step if s < step]:
                del by_step[s]
