"""A controller brought by a plugin (agents/api.py LocalControl) behind the agent protocol:
the protocol chooses the neighbors and keeps their plans, this adapter hands the controller
its StepInput and turns its Action into the Decision the protocol sends on."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ringmpc.agents.api import Action, ControllerSetup, ControllerSpec, NeighborInput, StepInput
from ringmpc.agents.configs import AgentConfig
from ringmpc.agents.controllers import Decision
from ringmpc.agents.model import STATE_DIM, THETA
from ringmpc.agents.neighbors import select_neighbors
from ringmpc.agents.qp import QpSolution
from ringmpc.messages.names import QP_PATHS, Exchange
from ringmpc.messages.typed import from_jsonable


class PluginError(ValueError):
    """A plugin controller broke the interface (its Action); names the controller."""


class PluginController:
    def __init__(self, spec: ControllerSpec, cfg: AgentConfig):
        assert spec.make is not None, "a plugin's spec builds its controller"
        options = None  # the scenario checked them; here they are read back from the config
        if spec.options is not None:
            options = from_jsonable(spec.options, cfg.options, spec.name)
        setup = ControllerSetup(cfg.params, cfg.neighbors, cfg.sat, options)
        self.control, self.name, self.cfg = spec.make(setup), spec.name, cfg
        self.shares_plans = spec.exchange == Exchange.PLANS

    def decide(
        self, step: int, own: np.ndarray, sensed: Mapping[int, np.ndarray],
        plans: Mapping[int, np.ndarray], ages: Mapping[int, int],
    ) -> Decision:  # fmt: skip
        theta = float(own[THETA])
        chosen = select_neighbors(theta, {i: float(x[THETA]) for i, x in sensed.items()},
                                  self.cfg.neighbors)  # fmt: skip
        behind_to_ahead = (*reversed(chosen.behind), *chosen.ahead)
        given = tuple(
            NeighborInput(j, sensed[j], plans.get(j), ages.get(j) if j in plans else None)
            for j in behind_to_ahead
        )
        action = self.control.decide(StepInput(step, self.cfg.sat, own, given))
        accel, plan = self.checked(action, own)
        missing = sum(n.plan is None for n in given) if self.shares_plans else 0
        setpoint = theta if action.setpoint_theta_rad is None else action.setpoint_theta_rad
        sol = QpSolution(np.zeros((0, 2)), action.qp_path, self.name, 0)
        return Decision(accel, plan, float(setpoint), chosen, sol, plans_missing=missing)

    def checked(self, action: Action, own: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The command and the plan, as the wire takes them; a broken Action is named."""
        if not isinstance(action, Action):
            raise PluginError(f"{self.name}: decide() returned {type(action).__name__}, not Action")
        accel = np.asarray(action.accel_rtn_m_s2, dtype=float)
        if accel.shape != (3,) or not np.isfinite(accel).all():
            raise PluginError(f"{self.name}: accel_rtn_m_s2 must be 3 finite numbers (m/s^2)")
        if action.qp_path not in QP_PATHS:
            raise PluginError(f"{self.name}: qp_path must be one of {', '.join(QP_PATHS)}")
        shape = (self.cfg.params.horizon, STATE_DIM)
        if action.plan is None:  # nothing predicted: the current state held
            return accel, np.repeat(own[None, :], shape[0], axis=0)
        plan = np.asarray(action.plan, dtype=float)
        if plan.shape != shape or not np.isfinite(plan).all():
            raise PluginError(f"{self.name}: plan must be {shape[0]}x{shape[1]} finite states")
        return accel, plan
