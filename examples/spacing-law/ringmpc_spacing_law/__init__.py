"""spacing-law: each satellite drifts to the mean angle of its neighbors on its mean orbit.

Relative to the virtual chief (HCW, cylindrical), a satellite whose orbit is higher by da
drifts back at theta_dot = -1.5 n da / R; along-track thrust a_t changes da at 2 a_t / n
(Gauss), and da is estimated from the state as 4 rho + 2 R theta_dot / n (the secular part of
the HCW solution). The law: the angle error e = mean(wrap(theta_j - theta)) asks for the drift
e / t_settle, that is da* = -(2 R / (3 n)) e / t_settle, bounded by max_sma_offset_m; a_t brings
da to da* within time_constant_s, bounded by u_max. No radial or normal thrust, no plan shared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ringmpc.agents.api import Action, ControllerSetup, ControllerSpec, StepInput
from ringmpc.messages.names import Exchange, QpPath
from ringmpc.messages.options import option

RHO, THETA, THETA_DOT = 0, 1, 4  # indices of the cylindrical state


@dataclass(frozen=True)
class SpacingOptions:
    """spacing-law's options: the scenario's [spacing-law] section and its flags."""

    settle_orbits: float = option(6.0, "the angle error is closed at error / (this many "
                                  "orbits)", unit="orbits", low=0.1, high=1000.0,
                                  flag="--spacing-law-settle-orbits")  # fmt: skip
    max_sma_offset_m: float = option(20000.0, "the mean orbit's offset from the chief, at most",
                                     unit="m", low=1.0, high=1e6,
                                     flag="--spacing-law-max-sma-offset")  # fmt: skip
    time_constant_s: float = option(2000.0, "how fast the mean orbit follows its target",
                                    unit="s", low=1.0, high=1e7)  # fmt: skip


class SpacingLaw:
    def __init__(self, setup: ControllerSetup):
        p, o = setup.params, setup.options
        self.n, self.radius_m, self.u_max = p.mean_motion_rad_s, p.radius_m, p.u_max_m_s2
        self.horizon, self.dt_s = p.horizon, p.dt_s
        self.t_settle_s = o.settle_orbits * 2.0 * math.pi / self.n
        self.max_da_m, self.tau_s = o.max_sma_offset_m, o.time_constant_s

    def decide(self, step: StepInput) -> Action:
        own = step.own
        offsets = [_wrap(float(nb.state[THETA] - own[THETA])) for nb in step.neighbors]
        error = float(np.mean(offsets)) if offsets else 0.0
        target = -(2.0 * self.radius_m / (3.0 * self.n)) * error / self.t_settle_s
        target = float(np.clip(target, -self.max_da_m, self.max_da_m))
        da = 4.0 * own[RHO] + 2.0 * self.radius_m * own[THETA_DOT] / self.n
        a_t = float(np.clip(0.5 * self.n * (target - da) / self.tau_s, -self.u_max, self.u_max))
        return Action(
            accel_rtn_m_s2=np.array([0.0, a_t, 0.0]),
            setpoint_theta_rad=float(own[THETA]) + error,
            qp_path=QpPath.UNCONSTRAINED,  # a closed-form law: no QP
        )


def _wrap(angle: float) -> float:
    """To (-pi, pi]."""
    return float(math.pi - (math.pi - angle) % (2.0 * math.pi))


SPEC = ControllerSpec(
    name="spacing-law",
    summary="a spacing law on the mean orbit, thrust-bounded (examples/spacing-law)",
    exchange=Exchange.SENSING,
    make=SpacingLaw,
    options=SpacingOptions,
)
