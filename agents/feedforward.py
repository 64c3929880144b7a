"""Feed-forward of the forces a satellite models on board: drag and solar pressure, cancelled
by its thrust so that its controller's model (HCW, which has neither) holds again.

Why: a controller that weighs its input holds a satellite against a steady force only with
a standing error, and the atmosphere's diurnal bulge pulls a satellite harder on one side of
its orbit than on the other. That once-per-orbit pull gives every satellite of a plane the
same small eccentricity, so neighbours that are equally spaced in time are not in angle:
0.3 m on the Walker shell (docs/FIDELITY.md). Operators plan drag make-up with a density
model; so does this.

Each step the satellite takes its navigation fix (its own ECI state, ``Sensing.own_eci_m``)
and the on-board models (agents.configs.OnBoardForces: the plant's density and shadow
models, a density scale, its nominal ballistic properties). It averages the modelled
acceleration over the step along its orbit (the fix turned about the orbit normal at the
mean motion, ``SAMPLES`` points) in its radial and along-track axes, the frame the plant
holds the thrust in, and thrusts the controller's command less it. The normal axis is left
alone: the controllers do not steer it. The controller plans as before, so its plan, the
one its neighbours get, is what the satellite will fly. Each axis stays within u_max.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ringmpc.agents.configs import OnBoardForces
from ringmpc.agents.params import MpcParams
from ringmpc.agents.qp import MODELS_KEPT

SAMPLES = 3  # points per step the modelled acceleration is averaged over (midpoint rule)


class FeedForward:
    """The modelled non-gravitational acceleration of any satellite of the run."""

    def __init__(self, model: OnBoardForces, params: MpcParams):
        import brahe  # only a run whose controllers model forces loads it

        self.brahe, self.model, self.params = brahe, model, params
        self.epoch = brahe.Epoch(model.epoch_utc)
        self.eye = np.eye(3)
        self.r_earth_m = brahe.constants.R_EARTH
        self.p_sun_n_m2 = brahe.constants.P_SUN
        self.rows = {int(row[0]): tuple(row[1:]) for row in model.craft_rows}
        step_angle = params.mean_motion_rad_s * params.dt_s
        angles = [step_angle * (j + 0.5) / SAMPLES for j in range(SAMPLES)]
        self.cos = np.cos(angles)[:, None]
        self.sin = np.sin(angles)[:, None]
        self.drag, self.srp = "drag" in model.forces, "srp" in model.forces
        # the plant's shadow model; "off" (None here): always in full sunlight, as the plant
        self.shadow = {"conical": brahe.eclipse_conical,
                       "cylindrical": brahe.eclipse_cylindrical}.get(model.shadow)  # fmt: skip

    def density(self, r: np.ndarray, r_sun: np.ndarray) -> float:
        m = self.model
        if m.density == "harris-priester":
            rho = self.brahe.density_harris_priester(r, r_sun)
        else:  # the plant's exponential layer (plant/forces.py)
            h = float(np.linalg.norm(r)) - self.r_earth_m
            rho = m.exp_density_kg_m3 * math.exp(
                -(h - m.exp_base_altitude_m) / m.exp_scale_height_m
            )
        return m.density_scale * rho

    def accel_eci(self, sat: int, x: np.ndarray, r_sun: np.ndarray) -> np.ndarray:
        """The modelled acceleration (m/s^2, ECI) at state x (6,)."""
        mass, drag_area, cd, srp_area, cr = self.rows.get(sat, self.model.craft)
        r, out = x[:3], np.zeros(3)
        if self.drag:
            out = self.brahe.accel_drag(x, self.density(r, r_sun), mass, drag_area, cd, self.eye)
        if self.srp:
            lit = 1.0 if self.shadow is None else self.shadow(r, r_sun)
            out = out + lit * self.brahe.accel_solar_radiation_pressure(
                r, r_sun, mass, cr, srp_area, self.p_sun_n_m2
            )
        return np.asarray(out)

    def accel_rtn(self, sat: int, step: int, fix_eci: np.ndarray) -> np.ndarray:
        """The modelled [a_rho, a_t, 0] (m/s^2) averaged over step ``step``, from the fix."""
        r0, v0 = fix_eci[:3], fix_eci[3:]
        radius = math.sqrt(r0 @ r0)
        radial0 = r0 / radius
        v_r = v0 @ radial0
        along0 = v0 - v_r * radial0  # the fix's along-track axis: v less its radial part
        v_t = math.sqrt(along0 @ along0)
        along0 = along0 / v_t
        # the fix turned about its orbit normal to each sample point, all at once
        radial = self.cos * radial0 + self.sin * along0  # (SAMPLES, 3)
        along = self.cos * along0 - self.sin * radial0
        states = np.concatenate([radius * radial, v_r * radial + v_t * along], axis=1)
        t_mid = (step + 0.5) * self.params.dt_s
        r_sun = np.asarray(self.brahe.sun_position(self.epoch + t_mid))
        accel = np.array([self.accel_eci(sat, x, r_sun) for x in states])  # (SAMPLES, 3)
        # each sample's acceleration on its own axes, summed over the samples (vdot: both)
        mean_radial = np.vdot(accel, radial) / SAMPLES
        mean_along = np.vdot(accel, along) / SAMPLES
        return np.array([mean_radial, mean_along, 0.0])

    def cancel(self, sat: int, step: int, fix_eci: np.ndarray | None, decision):
        """``decision`` with the modelled acceleration taken off its thrust (each axis held
        to u_max); as it is without a fix."""
        if fix_eci is None:
            return decision
        u_max = self.params.u_max_m_s2
        thrust = np.clip(
            decision.accel_rtn_m_s2 - self.accel_rtn(sat, step, fix_eci), -u_max, u_max
        )
        return dataclasses.replace(decision, accel_rtn_m_s2=thrust)


@functools.lru_cache(maxsize=MODELS_KEPT)
def feed_forward(model: OnBoardForces, params: MpcParams) -> FeedForward | None:
    """The feed-forward of ``model``, None when it models nothing: one per process and
    model, shared by its agents (it keeps nothing of any satellite's between steps)."""
    return FeedForward(model, params) if model.forces else None
