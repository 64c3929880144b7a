"""Scheduled run events: agent crashes (with optional restart) and mid-run deorbits.

Pure and shared by the in-process runner and the swarm's plant, so both apply them at the
same step. A crashed agent's satellite flies uncontrolled (zero thrust, no plans sent, its
neighbors still sense it) from its crash step until its restart step; the restarted agent
starts with an empty plan memory. A deorbited satellite leaves the ring at its step: nobody
senses it any more, its agent is told to leave, and it no longer counts in the metrics.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Crash:
    sat: int
    step: int  # the first step the agent does not answer
    restart: int | None = None  # the first step the new agent answers; None = never

    def down(self, k: int) -> bool:
        return self.step <= k and (self.restart is None or k < self.restart)


@dataclass(frozen=True)
class RunEvents:
    crashes: tuple[Crash, ...] = ()
    deorbits: tuple[tuple[int, int], ...] = ()  # (sat, step)

    def __bool__(self) -> bool:
        return bool(self.crashes or self.deorbits)

    def controlled(self, sat: int, k: int) -> bool:
        """Does the satellite's agent answer at step k (as far as crashes go)?"""
        return not any(c.sat == sat and c.down(k) for c in self.crashes)

    def crash_of(self, sat: int) -> Crash | None:
        return next((c for c in self.crashes if c.sat == sat), None)

    def restarts_at(self, k: int) -> list[int]:
        return sorted(c.sat for c in self.crashes if c.restart == k)

    def crashes_at(self, k: int) -> list[int]:
        return sorted(c.sat for c in self.crashes if c.step == k)

    def deorbits_at(self, k: int) -> list[int]:
        return sorted(sat for sat, step in self.deorbits if step == k)
