"""The paper's three controllers and dmpc-coop, as ControllerSpecs: registered under the
entry-point group ``ringmpc.controllers`` in pyproject.toml, as any plugin registers its own.
Their protocols build their controllers themselves (agents/protocol.py, coop_protocol.py,
central_protocol.py), so no solver is imported here."""

from __future__ import annotations

from ringmpc.agents.api import ControllerSpec
from ringmpc.messages.names import Controller, Exchange

CENTMPC = ControllerSpec(
    Controller.CENTMPC, "the paper's centralized MPC: one QP for the ring at a ground station",
    exchange=Exchange.SENSING, central=True, builtin=True,
)  # fmt: skip
FD_MPC = ControllerSpec(
    Controller.FD_MPC, "fully decentralized MPC: the neighbors' current states, held",
    exchange=Exchange.SENSING, builtin=True,
)  # fmt: skip
DMPC_IS = ControllerSpec(
    Controller.DMPC_IS, "decentralized MPC with information sharing: the neighbors' plans",
    exchange=Exchange.PLANS, builtin=True,
)  # fmt: skip
DMPC_COOP = ControllerSpec(
    Controller.DMPC_COOP, "distributed MPC: the neighbors solve the joint QP by ADMM rounds",
    exchange=Exchange.ROUNDS, builtin=True,
)  # fmt: skip
