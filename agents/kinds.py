"""The names the scenario, the command line and the nodes share: the controllers and their
options. Free of numerics: the command line validates a scenario with them before it loads
a solver (orchestrator/cli/entry.py)."""

from __future__ import annotations

from ringmpc.messages.names import Controller

FD_MPC, DMPC_IS, CENTMPC, DMPC_COOP = (
    Controller.FD_MPC, Controller.DMPC_IS, Controller.CENTMPC, Controller.DMPC_COOP
)  # fmt: skip
CONTROLLERS = tuple(Controller)
PAPER_CONTROLLERS = (CENTMPC, FD_MPC, DMPC_IS)  # the paper's experiments (a sweep's default)

HOLDER = "holder"
# How the two ends of an edge stay one (dmpc-coop, agents/cooperative.py): "holder", the end
# that holds the copy is the truth and the copy's owner adopts its edge from each message it
# gets (no drift after a lost round); "each-end", both ends update alone from what they got
# (the textbook form, which drifts apart under loss: docs/COOPERATIVE.md)
COOP_EDGES = (HOLDER, "each-end")

# How a shifted plan's tail is filled (agents/plans.py)
STALE_PLANS = ("hold", "extrapolate")
TREND_STEPS = 2  # default: the terminal trend is measured over at least this many steps

# The prediction model (agents/model.py): HCW (the paper), or Schweighart and Sedwick's form
# with J2's mean radial pull (docs/FIDELITY.md)
MODELS = ("hcw", "schweighart-sedwick")
