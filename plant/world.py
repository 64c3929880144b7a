"""The plant: every surviving satellite's true ECI state, advanced one sampling period a call."""

from __future__ import annotations

import numpy as np

from ringmpc.plant.dynamics import DEFAULT_INTEGRATOR, propagate
from ringmpc.plant.frames import cylindrical_to_eci, eci_to_cylindrical
from ringmpc.plant.orbit import ReferenceOrbit
from ringmpc.plant.sensing import sensed_sets
from ringmpc.plant.shell import PlaneRows, Shell, rows_by_plane
from ringmpc.plant.spec import IntegratorSettings


def ring_initial_state(satellites: int, ref: ReferenceOrbit) -> np.ndarray:
    """(N, 6) ECI states at t = 0: satellite i at argument of latitude 2 pi i / N, on the
    circular orbit of radius R at its natural rate (Keplerian, or in the zonal field's mean),
    whatever rate the chief's frame turns at."""
    return circle_states(2.0 * np.pi * np.arange(satellites) / satellites, ref)


def circle_states(angles_rad: np.ndarray, ref: ReferenceOrbit) -> np.ndarray:
    """(M, 6) ECI states at t = 0 on ``ref``'s circle at the arguments of latitude given."""
    if ref.mean_sma_m > 0.0:  # an inclined ring in the zonal field: its mean orbit
        from ringmpc.plant.chief import mean_orbit_states

        return mean_orbit_states(
            ref.mean_sma_m, ref.inclination_rad, ref.raan_rad, angles_rad, ref.mu_m3_s2
        )
    cyl = np.zeros((len(angles_rad), 6))
    cyl[:, 1] = angles_rad
    cyl[:, 4] = ref.natural_rate_rad_s - ref.mean_motion_rad_s  # 0 unless the chief's
    # period is set apart from the orbit's (conventions.chief_period_s)
    return cylindrical_to_eci(cyl, 0.0, ref)


def shell_initial_state(shell: Shell, ref: ReferenceOrbit, ids) -> np.ndarray:
    """(M, 6) ECI states at t = 0 of the satellites ``ids`` of a Walker shell whose plane 0
    flies ``ref``."""
    ids = list(ids)
    if shell.planes == 1 and shell.phasing == 0:
        return ring_initial_state(shell.satellites, ref)[ids]
    out = np.empty((len(ids), 6))
    planes, angles = shell.plane_of(ids), shell.slot_angles_rad(ids)
    for j, rows in enumerate(rows_by_plane(planes)):
        if rows.size:
            out[rows] = circle_states(angles[rows], shell.plane_orbit(ref, j))
    return out


def ring_plant(
    ref, dt_s, satellites, survivors, settings=DEFAULT_INTEGRATOR, perturb=None, shell=None,
    guidance: str = "osculating", initial_eci: np.ndarray | None = None,
) -> Plant:  # fmt: skip
    """The plant of a ring (or a Walker ``shell``, plant.shell.Shell) of ``satellites`` of
    which only ``survivors`` remain at t = 0; ``perturb``: plant.forces.perturbations(...) or
    None (two-body); ``guidance``: what the controllers are told (:class:`Plant`);
    ``initial_eci``: the survivors' states at t = 0 (a start from TLEs), else their slots."""
    shell = Shell(satellites) if shell is None else shell
    state = shell_initial_state(shell, ref, survivors) if initial_eci is None else initial_eci
    if shell.planes == 1:
        return Plant(ref, dt_s, survivors, state, settings, perturb, guidance=guidance)
    planes = tuple(shell.plane_of(survivors).tolist())
    return Plant(ref, dt_s, survivors, state, settings, perturb, shell.plane_orbits(ref), planes,
                 guidance)  # fmt: skip


class Plant:
    """Truth for the live satellites; integer step k owns the clock (t_s = k * dt_s).

    A Walker shell's plant has one chief per plane (``plane_orbits``) and each row's plane
    (``plane_of_row``): cylindrical states and sensing are taken plane by plane, one
    integration moves every satellite. Without them, the one ring of ``ref``.

    ``guidance`` is what the controllers are told: "osculating", the true states, or "mean",
    the mean states of an inclined ring under zonal gravity (plant/mean_states.py).
    """

    def __init__(
        self,
        ref: ReferenceOrbit,
        dt_s: float,
        ids,
        state_eci: np.ndarray,
        settings: IntegratorSettings = DEFAULT_INTEGRATOR,
        perturb=None,
        plane_orbits: tuple[ReferenceOrbit, ...] | None = None,
        plane_of_row: tuple[int, ...] = (),
        guidance: str = "osculating",
    ):
        self.ref, self.dt_s, self.settings, self.perturb = ref, dt_s, settings, perturb
        self.guidance = guidance
        self.plane_orbits = plane_orbits
        self.plane_rows = PlaneRows(tuple(plane_of_row)).rows if plane_orbits else ()
        # each row's plane (0 for the one ring), for the links of every plane at once
        self.plane_index = np.asarray(plane_of_row if plane_orbits else [0] * len(ids), int)
        self.ids = list(ids)
        self.state_eci = np.array(state_eci, dtype=float)
        self.step_index = 0
        self.rhs_evaluations = 0
        self.active = np.ones(len(self.ids), dtype=bool)  # False once a satellite deorbited

    @property
    def t_s(self) -> float:
        return self.step_index * self.dt_s

    def cylindrical(self) -> np.ndarray:
        if self.plane_orbits is None:
            return eci_to_cylindrical(self.state_eci, self.t_s, self.ref)
        out = np.empty_like(self.state_eci)
        for ref, rows in zip(self.plane_orbits, self.plane_rows, strict=False):
            if rows.size:
                out[rows] = eci_to_cylindrical(self.state_eci[rows], self.t_s, ref)
        return out

    def told(self, cyl: np.ndarray) -> np.ndarray | None:
        """The mean cylindrical states the controllers are told (mean guidance), given this
        step's true ones; None when they are told the truth (``cyl`` itself)."""
        if self.guidance != "mean":
            return None
        from ringmpc.plant.mean_states import mean_cylindrical

        degree = self.perturb.model.degree  # the free motion tabulated: the zonal field's
        if self.plane_orbits is None:
            return mean_cylindrical(self.state_eci, self.t_s, self.ref, degree)
        nodes = np.array([ref.raan_rad for ref in self.plane_orbits])[self.plane_index]
        return mean_cylindrical(self.state_eci, self.t_s, self.ref, degree, nodes)

    @property
    def active_ids(self) -> list[int]:
        return [sat for sat, on in zip(self.ids, self.active, strict=True) if on]

    def deorbit(self, sat: int) -> None:
        """The satellite leaves the ring: it is still integrated (uncontrolled), never sensed."""
        self.active[self.ids.index(sat)] = False

    def sensing_from(self, cyl: np.ndarray, per_side: int) -> dict[int, tuple[int, ...]]:
        """Who each ring satellite senses, given this step's cylindrical states (M, 6): in a
        shell, satellites of its own plane (a sort per plane, no pairwise work)."""
        if self.plane_orbits is None:
            return sensed_sets(self.active_ids, cyl[self.active, 1], per_side)
        out: dict[int, tuple[int, ...]] = {}
        for rows in self.plane_rows:
            on = rows[self.active[rows]]
            out.update(sensed_sets([self.ids[r] for r in on.tolist()], cyl[on, 1], per_side))
        return out

    def links_from(self, cyl: np.ndarray, per_side: int, geometry) -> dict:
        """:meth:`sensing_from` under geometric links (plant.link_geometry.LinkGeometry):
        each satellite's sensed ids and the (n, 4) rows of its links to them, from the true
        positions (every plane at once)."""
        from ringmpc.plant.link_geometry import many_ring_links

        on = np.flatnonzero(self.active)
        ids = [self.ids[r] for r in on.tolist()]
        return many_ring_links(
            ids, self.plane_index[on], cyl[on, 1], self.state_eci[on, :3], per_side, geometry
        )

    def advance(self, accel_rtn_m_s2: np.ndarray) -> None:
        """Integrate dt_s with (M, 3) accelerations held in each satellite's RTN frame."""
        extra = None if self.perturb is None else self.perturb.accel
        self.state_eci, nfev = propagate(
            self.state_eci, self.dt_s, self.ref.mu_m3_s2, accel_rtn_m_s2, self.settings,
            extra, self.t_s,
        )  # fmt: skip
        self.rhs_evaluations += nfev
        self.step_index += 1
