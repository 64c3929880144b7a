"""ECI <-> cylindrical coordinates relative to the virtual chief, and local RTN frames.

Cylindrical state per satellite: [rho, theta, z, rho_dot, theta_dot, z_dot] with rho the
in-plane distance from the Earth's centre minus R, theta the in-plane angle ahead of the
chief in [0, 2 pi), z the height above the reference plane. Arrays carry satellites on
axis 0: ECI states are (M, 6) = [r_eci_m, v_eci_m_s]. A plane whose node drifts (J2,
``ReferenceOrbit.raan_rate_rad_s``) turns about the pole: velocities are taken relative to it.
"""

from __future__ import annotations

import numpy as np

from ringmpc.plant.orbit import ReferenceOrbit

TWO_PI = 2.0 * np.pi


def eci_to_cylindrical(state_eci: np.ndarray, t_s: float, ref: ReferenceOrbit) -> np.ndarray:
    """(M, 6) ECI states at time t_s -> (M, 6) cylindrical relative states."""
    c = ref.plane_at(t_s)
    r = state_eci[:, :3] @ c  # plane coordinates (x, y, z)
    v = (state_eci[:, 3:] - _plane_spin(state_eci[:, :3], ref)) @ c
    x, y = r[:, 0], r[:, 1]
    r_xy = np.hypot(x, y)
    phi = np.arctan2(y, x)
    out = np.empty_like(state_eci)
    out[:, 0] = r_xy - ref.radius_m
    theta = np.remainder(phi - ref.mean_motion_rad_s * t_s, TWO_PI)
    out[:, 1] = np.where(theta >= TWO_PI, 0.0, theta)  # a tiny negative angle rounds to 2 pi
    out[:, 2] = r[:, 2]
    out[:, 3] = (x * v[:, 0] + y * v[:, 1]) / r_xy
    out[:, 4] = (x * v[:, 1] - y * v[:, 0]) / r_xy**2 - ref.mean_motion_rad_s
    out[:, 5] = v[:, 2]
    return out


def cylindrical_to_eci(state_cyl: np.ndarray, t_s: float, ref: ReferenceOrbit) -> np.ndarray:
    """Inverse of :func:`eci_to_cylindrical`; ``t_s`` may be one time per row."""
    rho, theta, z, rho_dot, theta_dot, z_dot = state_cyl.T
    r_xy = ref.radius_m + rho
    phi = theta + ref.mean_motion_rad_s * t_s
    phi_dot = theta_dot + ref.mean_motion_rad_s
    cp, sp = np.cos(phi), np.sin(phi)
    r = np.column_stack([r_xy * cp, r_xy * sp, z])
    v = np.column_stack(
        [rho_dot * cp - r_xy * phi_dot * sp, rho_dot * sp + r_xy * phi_dot * cp, z_dot]
    )
    if ref.raan_rate_rad_s == 0.0:
        c = ref.plane_to_eci
        return np.hstack([r @ c.T, v @ c.T])
    c = np.broadcast_to(ref.plane_at(t_s), (len(r), 3, 3))
    out = np.hstack([np.einsum("mij,mj->mi", c, r), np.einsum("mij,mj->mi", c, v)])
    out[:, 3:] += _plane_spin(out[:, :3], ref)
    return out


def _plane_spin(r_eci_m: np.ndarray, ref: ReferenceOrbit):
    """The velocity a point fixed in the drifting plane has: raan_rate z x r (0 if fixed)."""
    w = ref.raan_rate_rad_s
    if w == 0.0:
        return 0.0
    return w * np.column_stack([-r_eci_m[:, 1], r_eci_m[:, 0], np.zeros(len(r_eci_m))])


def rtn_basis(r_eci_m: np.ndarray, v_eci_m_s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Unit radial, along-track and normal vectors, each (M, 3), of each satellite's own orbit."""
    radial = r_eci_m / np.linalg.norm(r_eci_m, axis=1, keepdims=True)
    h = np.cross(r_eci_m, v_eci_m_s)
    normal = h / np.linalg.norm(h, axis=1, keepdims=True)
    along = np.cross(normal, radial)
    return radial, along, normal


def rtn_to_eci(accel_rtn: np.ndarray, r_eci_m: np.ndarray, v_eci_m_s: np.ndarray) -> np.ndarray:
    """(M, 3) [radial, along-track, normal] components -> (M, 3) ECI vectors."""
    radial, along, normal = rtn_basis(r_eci_m, v_eci_m_s)
    return accel_rtn[:, :1] * radial + accel_rtn[:, 1:2] * along + accel_rtn[:, 2:] * normal
