"""Controller parameters: the paper's Table 1 and the unit convention for its weights."""

from __future__ import annotations

from dataclasses import dataclass

from ringmpc.agents.kinds import HOLDER, STALE_PLANS, TREND_STEPS


@dataclass(frozen=True)
class MpcParams:
    """Everything a satellite's MPC needs to know; nothing about the ring's size.

    The paper gives its weights without units. Our convention (docs/ARCHITECTURE.md,
    Conventions): the weights apply to rho in units of ``rho_scale_m`` (1 km), theta in rad
    and the input as a fraction of ``u_max_m_s2`` (so each component lies in [-1, 1]).
    Two readings of the paper's cost can be changed (docs/CALIBRATION.md):
    ``input_weight_scale`` is u_max in the unit alpha_u weighs the input in (1: a fraction of
    u_max; u_max_m_s2: m/s^2; the thrust in N: newtons), and ``input_cost_from_step`` 1 leaves
    u(0) out of the input cost, as the paper's sum from k = 1 (eq. 11) reads literally.
    """

    radius_m: float  # reference (virtual chief) orbit radius R
    mean_motion_rad_s: float  # n = sqrt(mu / R^3)
    dt_s: float = 355.0  # Ts
    horizon: int = 64  # Np
    u_max_m_s2: float = 1e-3  # 200 mN / 200 kg, per axis (infinity norm)
    alpha_u: float = 2.5e-3
    alpha_theta: float = 1.0
    alpha_rho: float = 1e-5
    alpha_end: float = 1e5
    rho_scale_m: float = 1000.0
    input_weight_scale: float = 1.0
    input_cost_from_step: int = 0
    radial_stiffness_s2: float = 0.0  # rho's coefficient in rho'' (agents/model.py); 0: 3 n^2

    def __post_init__(self) -> None:
        positive = (
            "radius_m", "mean_motion_rad_s", "dt_s", "u_max_m_s2", "rho_scale_m",
            "input_weight_scale",
        )  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon!r}")
        if self.input_cost_from_step not in (0, 1):
            got = self.input_cost_from_step
            raise ValueError(f"input_cost_from_step must be 0 or 1, got {got!r}")
        for name in ("alpha_u", "alpha_theta", "alpha_rho", "alpha_end"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class CoopSettings:
    """dmpc-coop's distributed solver's settings (agents/cooperative.py): the scenario's
    controller fields of the same names (orchestrator/scenario/schema.py), which checks them."""

    iterations: int = 10  # exchanges per step at most
    tolerance: float = 0.0  # rad: residuals under this end the step's iterations early (0: off)
    min_iterations: int = 0  # exchanges a step makes before the tolerance may end it
    rho: float = 0.0  # ADMM penalty; 0: sqrt(w_theta / gamma)
    relax: float = 1.8  # over-relaxation of the edge updates, in (0, 2); 1: plain ADMM
    coop_edges: str = HOLDER  # whose edge state counts: the holder's (its owner adopts it)
    # warm start: the fraction of each consensus value's predicted drift over a step that a
    # step starts with (0: off), and the weight of the newest step's change in that
    # prediction (an exponential filter: it keeps the ADMM's own oscillations out of it)
    coop_drift: float = 0.0
    coop_drift_filter: float = 0.1


@dataclass(frozen=True)
class PlanSettings:
    """How a satellite uses its neighbors' plans: the scenario's fields of the same names
    (orchestrator/scenario/schema.py), which checks them."""

    max_plan_age: int = 3  # steps a late plan is still used, shifted (faults.max_plan_age)
    stale_plans: str = STALE_PLANS[0]  # how its tail is filled: "hold" or "extrapolate"
    extrapolate_steps: int = 0  # "extrapolate": steps past a plan's end moved on (0: all)
    trend_steps: int = TREND_STEPS  # "extrapolate": the trend's baseline, steps at least
