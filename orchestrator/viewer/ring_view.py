"""What a run looks like in Rerun: entity paths, styling and the default blueprint, in one place.

Both ``ringmpc run`` (from the runner) and the swarm's viewer process (from Zenoh messages)
call :class:`RingLogger`, so a recording has the same entities whichever produced it.
Positions are logged in km (Rerun stores float32; km keeps ~1 m resolution at orbit radius).

Entities
    world/earth, world/reference_orbit, world/deorbited      static 3-D context
    world/satellites                                         all satellites, one row per step
    world/plans                                              DMPC-IS predicted trajectories
    world/links                                              geometric links, by state
    ring/satellites, ring/setpoints                          2-D: angle along the ring vs rho
    series/<metric>                                          one line per satellite
    stats/<metric>                                           per step: QP time, fallbacks, misses
Timelines: ``step`` (sequence) and ``sim_time`` (duration, s), the plant's integer clock.
"""

from __future__ import annotations

import colorsys

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ringmpc.messages.links import NO_FAULTS, OUT, RELAYED, LinkFaults, message_lost
from ringmpc.plant.frames import cylindrical_to_eci
from ringmpc.plant.orbit import ReferenceOrbit
from ringmpc.plant.shell import Shell, rows_by_plane

KM = 1e-3
# a link's line, by what became of the step's message on it (docs/LINK_GEOMETRY.md)
LINK_STYLE = {
    "direct": ([80, 200, 120], 12.0),
    "relayed": ([240, 180, 40], 12.0),
    "dropped": ([230, 40, 40], 16.0),
    "out of sight": ([120, 120, 120], 4.0),
}
SAT_SERIES = {
    "angle_error_setpoint_deg": "angular error from its setpoint (deg)",
    "angle_error_equal_deg": "angular error from equal spacing (deg)",
    "rho_km": "rho (km)",
    "thrust_mm_s2": "thrust |a| (mm/s^2)",
}


def sat_colors(ids) -> np.ndarray:
    """One stable colour per satellite id (hue by golden-ratio steps), (M, 3) uint8."""
    hues = (np.asarray(ids, dtype=float) * 0.618033988749895) % 1.0
    return np.array([[int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.75, 0.95)] for h in hues])


def blueprint() -> rrb.Blueprint:
    series = [
        rrb.TimeSeriesView(origin=f"series/{name}", name=title)
        for name, title in SAT_SERIES.items()
    ]
    stats = rrb.TimeSeriesView(origin="stats", name="per step: QP ms, fallbacks, deadline misses")
    events = rrb.TextLogView(origin="events", name="faults injected live")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="ring in 3-D (km, ECI)"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="ring", name="ring: angle (deg) vs rho (km)"),
                rrb.Tabs(*series, stats, events),
                row_shares=[1, 1],
            ),
            column_shares=[1, 1],
        ),
        # The play state left the blueprint in rerun-sdk 0.45; a viewer fed live follows the
        # newest step by itself, so only the timeline is named here.
        rrb.TimePanel(timeline="step"),
        collapse_panels=True,
    )


class RingLogger:
    """Logs one run into a Rerun recording stream."""

    def __init__(
        self, rec: rr.RecordingStream, ref: ReferenceOrbit, dt_s: float, shell: Shell | None = None,
        faults: LinkFaults = NO_FAULTS, link_round: int = 0,
    ):  # fmt: skip
        """``shell``: a Walker shell's geometry (every plane drawn, each satellite in its
        plane's frame); None for the one ring of ``ref``. ``faults``: the run's link model,
        which says which of a step's messages were lost; ``link_round``: the exchange drawn
        (0: the plans; 1: a rounds controller's first round)."""
        self.rec, self.ref, self.dt_s = rec, ref, dt_s
        self.faults, self.link_round = faults, link_round
        self.shell = shell if shell is not None and shell.planes > 1 else None
        self.ids: list[int] = []
        self.colors = np.zeros((0, 3), dtype=np.uint8)
        self.planes = np.zeros(0, dtype=int)  # each satellite's plane, in ``ids`` order

    def _time(self, step: int) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=step * self.dt_s)

    def log_static(self, satellites: int, survivors, deorbited) -> None:
        rec, r_km = self.rec, self.ref.radius_m * KM
        self.ids = list(survivors)
        self.colors = sat_colors(self.ids)
        if self.shell is not None:
            self.planes = self.shell.plane_of(self.ids)
        earth = self.ref.earth_radius_m * KM
        rec.log(
            "world/earth",
            rr.Ellipsoids3D(half_sizes=[[earth] * 3], colors=[[40, 90, 170]], fill_mode="solid"),
            static=True,
        )
        phi = np.linspace(0.0, 2 * np.pi, 361)
        circle = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)]) * r_km
        orbits = [circle @ ref.plane_to_eci.T for ref in self._plane_orbits()]
        rec.log(
            "world/reference_orbit", rr.LineStrips3D(orbits, colors=[[150, 150, 150]]), static=True
        )
        if deorbited:
            cyl = np.zeros((len(deorbited), 6))
            shell = self.shell or Shell(satellites)
            cyl[:, 1] = shell.slot_angles_rad(deorbited)
            pos = self._to_eci(cyl, 0.0, shell.plane_of(deorbited))[:, :3] * KM
            labels = [f"{i} deorbited" for i in deorbited]
            rec.log(
                "world/deorbited",
                rr.Points3D(pos, colors=[[230, 30, 30]], radii=[120.0], labels=labels),
                static=True,
            )
            ring = np.column_stack([np.degrees(cyl[:, 1]), np.zeros(len(deorbited))])
            rec.log(
                "ring/deorbited",
                rr.Points2D(ring, colors=[[230, 30, 30]], radii=[2.0], labels=labels),
                static=True,
            )
        names = [f"sat {i}" for i in self.ids]
        for name in SAT_SERIES:
            rec.log(f"series/{name}", rr.SeriesLines(names=names, colors=self.colors), static=True)

    def _plane_orbits(self) -> tuple[ReferenceOrbit, ...]:
        return (self.ref,) if self.shell is None else self.shell.plane_orbits(self.ref)

    def _to_eci(self, cyl: np.ndarray, t_s, planes) -> np.ndarray:
        """Cylindrical rows, each in its plane's frame (``planes``), to ECI."""
        if self.shell is None:
            return cylindrical_to_eci(cyl, t_s, self.ref)
        out = np.empty_like(cyl)
        t_s = np.broadcast_to(t_s, len(cyl))
        orbits = self._plane_orbits()
        for j, rows in enumerate(rows_by_plane(planes)):
            if rows.size:
                out[rows] = cylindrical_to_eci(cyl[rows], t_s[rows], orbits[j])
        return out

    def _spacing_error_deg(self, theta: np.ndarray, on: np.ndarray) -> np.ndarray:
        """Each satellite's angle from equal spacing in its own ring (NaN once gone)."""
        from ringmpc.orchestrator.sim.metrics import equal_spacing_error_rad

        out = np.full(len(on), np.nan)
        planes = self.planes if self.shell is not None else np.zeros(len(on), dtype=int)
        for rows in rows_by_plane(planes):
            rows = rows[on[rows]]
            if rows.size:
                out[rows] = np.degrees(equal_spacing_error_rad(theta[rows]))
        return out

    def _ring(self, active) -> np.ndarray:
        return np.ones(len(self.ids), dtype=bool) if active is None else np.asarray(active, bool)

    def log_truth(self, step: int, eci: np.ndarray, cyl: np.ndarray, active=None) -> None:
        """All satellites' true state at the start of ``step``; (M, 6) in ``ids`` order.
        ``active`` (M,) bool: who is still in the ring (a deorbited one is not drawn)."""
        self._time(step)
        on = self._ring(active)
        rec, labels = self.rec, [str(i) for i, a in zip(self.ids, on, strict=True) if a]
        colors = self.colors[on]
        rec.log(
            "world/satellites",
            rr.Points3D(eci[on, :3] * KM, colors=colors, radii=[80.0], labels=labels),
        )
        ring = np.column_stack([np.degrees(cyl[on, 1]), cyl[on, 0] * KM])
        rec.log("ring/satellites", rr.Points2D(ring, colors=colors, radii=[1.5], labels=labels))
        rec.log("series/rho_km", rr.Scalars(np.where(on, cyl[:, 0] * KM, np.nan)))
        rec.log("series/angle_error_equal_deg", rr.Scalars(self._spacing_error_deg(cyl[:, 1], on)))

    def log_commands(
        self, step: int, accel, setpoint, theta, solve_s, fallbacks: int, missing: int, active=None
    ) -> None:
        """The step's commands, (M, 3), setpoints and own angles (M,), in ``ids`` order; the
        controllers' time (s), the commands on the fallback path and the missing ones."""
        self._time(step)
        rec, on = self.rec, self._ring(active)
        error = np.angle(np.exp(1j * (np.asarray(theta) - np.asarray(setpoint))))
        rec.log("series/angle_error_setpoint_deg", rr.Scalars(np.degrees(error)))
        thrust = np.where(on, np.linalg.norm(accel, axis=1) * 1e3, np.nan)
        rec.log("series/thrust_mm_s2", rr.Scalars(thrust))
        marks = np.column_stack(
            [np.degrees(np.remainder(setpoint, 2 * np.pi)), np.zeros(len(setpoint))]
        )
        rec.log("ring/setpoints", rr.Points2D(marks[on], colors=self.colors[on], radii=[0.8]))
        rec.log("stats/qp_ms", rr.Scalars(solve_s * 1e3))
        rec.log("stats/fallbacks", rr.Scalars(fallbacks))
        rec.log("stats/deadline_misses", rr.Scalars(missing))

    def log_links(self, step: int, eci: np.ndarray, rows: np.ndarray) -> None:
        """The step's links (geometric links: the truth's rows [a, b, state, loss, planned]),
        one line each, colored by what became of the step's message on it: direct, relayed,
        dropped (either way), out of sight; the links nobody planned with are not drawn.
        ``eci``: (M, 6) in ``ids`` order."""
        if not len(rows):
            return
        self._time(step)
        col = {sat: c for c, sat in enumerate(self.ids)}
        kinds = []
        for a, b, state, loss, planned in rows.tolist():
            a, b, state = int(a), int(b), int(state)
            if state == OUT:
                kinds.append("out of sight")
            elif not planned:
                kinds.append("")
            elif any(message_lost(self.faults, s, r, step, state, loss, self.link_round)
                     for s, r in ((a, b), (b, a))):  # fmt: skip
                kinds.append("dropped")
            else:
                kinds.append("relayed" if state == RELAYED else "direct")
        drawn = [i for i, kind in enumerate(kinds) if kind]
        ends = rows[drawn][:, :2].astype(int)
        pos = eci[[col[a] for a in ends[:, 0]]], eci[[col[b] for b in ends[:, 1]]]
        strips = np.stack([pos[0][:, :3], pos[1][:, :3]], axis=1) * KM
        styles = [LINK_STYLE[kinds[i]] for i in drawn]
        self.rec.log(
            "world/links",
            rr.LineStrips3D(
                strips, colors=[c for c, _ in styles], radii=[r for _, r in styles],
                labels=[f"{a}-{b} {kinds[i]}" for i, (a, b) in zip(drawn, ends.tolist(),
                                                                   strict=True)],
            ),
        )  # fmt: skip
        counts = {kind: kinds.count(kind) for kind in LINK_STYLE}
        for kind, n in counts.items():
            self.rec.log(f"stats/links_{kind.replace(' ', '_')}", rr.Scalars(n))

    def log_injection(self, injection) -> None:
        """A fault injected live (messages/schemas.py Injection): an event on the timeline at
        the step it holds from."""
        self._time(injection.step)
        self.rec.log(
            "events/injected", rr.TextLog(injection.describe(), level=rr.TextLogLevel.WARN)
        )

    def log_plans(self, step: int, plans: dict[int, np.ndarray]) -> None:
        """DMPC-IS plans made at ``step``, {sat: states x(step+1..step+Np)} cylindrical SI,
        as one batched entity: a line strip per satellite."""
        if not plans:
            return
        self._time(step)
        sats = sorted(plans)
        horizon = len(plans[sats[0]])
        times = (step + 1 + np.arange(horizon)) * self.dt_s
        states = np.concatenate([plans[s] for s in sats])
        planes = np.repeat(self.shell.plane_of(sats), horizon) if self.shell else None
        pos = self._to_eci(states, np.tile(times, len(sats)), planes)[:, :3] * KM
        strips = pos.reshape(len(sats), horizon, 3)
        self.rec.log(
            "world/plans",
            rr.LineStrips3D(
                strips, colors=sat_colors(sats), radii=[15.0], labels=[str(s) for s in sats]
            ),
        )


def open_recording(run_id: str, save_path=None, grpc_url: str | None = None) -> rr.RecordingStream:
    """A recording stream for one run, saved to ``save_path`` and/or streamed to a viewer."""
    rec = rr.RecordingStream("ringmpc", recording_id=run_id)
    sinks = []
    if save_path is not None:
        sinks.append(rr.FileSink(str(save_path)))
    if grpc_url is not None:
        sinks.append(rr.GrpcSink(grpc_url))
    rec.set_sinks(*sinks, default_blueprint=blueprint())
    return rec
