"""Imported last by the fork server (launcher.PRELOAD): pay the first-call costs once, then
freeze the heap, so that every node forked after it starts warm.

- One step of a small ring with each controller runs the code a node runs first: scipy's
  lazily imported submodules, Clarabel's first solve, the integrator's first call. Measured in
  a forked agent: building its controller 0.15-0.23 s cold, 0.03 s after this.
- ``gc.freeze()`` moves everything imported so far out of the collector's reach: a child's
  collections no longer write to (and so copy) the server's pages. Measured in a forked
  agent: a full collection 0.18 s and 3300 page copies before, far less after
  (docs/ARCHITECTURE.md). The Python docs recommend it for fork without exec.
"""

from __future__ import annotations

import gc

from agents.controllers import CONTROLLERS
from orchestrator.sim.runner import run_in_process
from orchestrator.sim.scenario import Scenario


def warm_up() -> None:
    small = Scenario().replace("ring", satellites=6, deorbit=1).replace("run", steps=1)
    for kind in CONTROLLERS:
        run_in_process(small.replace("controller", kind=kind))


warm_up()
gc.freeze()
