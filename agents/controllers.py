"""FD-MPC and DMPC-IS: one satellite's control law, a pure function of what it knows.

Inputs per step: its own sensed state, the sensed current states of nearby satellites, and
(DMPC-IS) the plans its neighbors sent at the previous step. Output: the acceleration to
apply now, its predicted trajectory (the plan it shares) and bookkeeping.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ringmpc.agents.kinds import DMPC_IS, FD_MPC
from ringmpc.agents.model import INPUT_DIM, STATE_DIM, THETA, discrete_hcw, prediction_matrices
from ringmpc.agents.neighbors import Neighbors, select_neighbors, setpoint_offset
from ringmpc.agents.params import MpcParams
from ringmpc.agents.qp import LocalQP, QpSolution, ScaledModel, scaled_model


@dataclass(frozen=True)
class Decision:
    """What one satellite does this step."""

    accel_rtn_m_s2: np.ndarray  # (3,) in its own radial / along-track / normal frame
    plan: np.ndarray  # (Np, 6) predicted states x(k+1)..x(k+Np), SI, theta not wrapped
    setpoint_theta_rad: float  # theta_bar, absolute (own angle + mean neighbor offset)
    neighbors: Neighbors
    qp: QpSolution
    plans_missing: int = 0  # chosen neighbors with no plan, so their sensed angle was used
    rounds: int = 0  # dmpc-coop: the neighbor exchanges of this step (0: not iterative)
    # dmpc-coop: the residual its last update saw, the larger of the primal one (copies
    # against the owners' values) and the change of the consensus values (rad)
    residual_rad: float = 0.0


class PlanPredictor:
    """Predicted 6-state trajectory in SI from the QP's scaled inputs."""

    def __init__(self, params: MpcParams):
        p = params
        a6, b6 = discrete_hcw(p.radius_m, p.mean_motion_rad_s, p.dt_s, p.radial_stiffness_s2)
        phi, gamma = prediction_matrices(a6, b6, params.horizon)
        in_plane_cols = np.arange(gamma.shape[1]).reshape(-1, INPUT_DIM)[:, :2].ravel()
        self.phi = phi
        self.gamma = gamma[:, in_plane_cols] * params.u_max_m_s2
        self.u_max = params.u_max_m_s2
        self.horizon = params.horizon

    def plan(self, x0: np.ndarray, v: np.ndarray) -> np.ndarray:
        return (self.phi @ x0 + self.gamma @ v.ravel()).reshape(self.horizon, STATE_DIM)

    def accel(self, v: np.ndarray) -> np.ndarray:
        """First input of the horizon as [a_rho, a_t, a_z] in m/s^2 (a_z = 0: z is free)."""
        return np.array([v[0, 0] * self.u_max, v[0, 1] * self.u_max, 0.0])


class LocalController:
    """FD-MPC (sensing only) or DMPC-IS (neighbors' previous plans, shift and hold)."""

    def __init__(
        self, params: MpcParams, kind: str, neighbors: int, model: ScaledModel | None = None
    ):
        if kind not in (FD_MPC, DMPC_IS):
            raise ValueError(f"kind must be one of {FD_MPC}, {DMPC_IS}; got {kind!r}")
        self.kind, self.neighbors = kind, neighbors
        model = model or scaled_model(params)
        self.qp = LocalQP(model)
        self.predictor = model.shared("predictor", lambda: PlanPredictor(params))

    def decide(
        self,
        own_state: np.ndarray,
        sensed: Mapping[int, np.ndarray],
        plans: Mapping[int, np.ndarray] | None = None,
    ) -> Decision:
        """own_state (6,); sensed {id: (6,)}; plans {id: (Np, 6)} from the previous step."""
        theta_own = float(own_state[THETA])
        sensed_theta = {i: float(x[THETA]) for i, x in sensed.items()}
        chosen = select_neighbors(theta_own, sensed_theta, self.neighbors)
        predicted, missing = None, 0
        if self.kind == DMPC_IS:
            plans = plans or {}
            # Shift and hold: a plan made at k-1 ends at k-1+Np; its last point stands for k+Np.
            predicted = {i: float(plans[i][-1, THETA]) for i in chosen.ids if i in plans}
            missing = len(chosen.ids) - len(predicted)
        offset = setpoint_offset(theta_own, sensed_theta, chosen, predicted)
        sol = self.qp.solve(own_state, offset)
        return Decision(
            accel_rtn_m_s2=self.predictor.accel(sol.v),
            plan=self.predictor.plan(own_state, sol.v),
            setpoint_theta_rad=theta_own + offset,
            neighbors=chosen,
            qp=sol,
            plans_missing=missing,
        )
