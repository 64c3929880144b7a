"""What happened, step by step: the plant's truth and the commands it was given."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ringmpc.messages.names import PATH_CODES, QpPath

ARRAYS = (
    "cyl", "eci_m", "accel_rtn_m_s2", "setpoint", "solve_s", "qp_path", "plans_missing",
    "rounds", "residual_rad", "step_solve_s", "active",
)  # fmt: skip


@dataclass
class Traces:
    """Per-step arrays; satellites on the second axis in ``ids`` order."""

    ids: list[int]
    steps: int
    cyl: np.ndarray = field(init=False)  # (steps + 1, M, 6) cylindrical truth
    eci_m: np.ndarray = field(init=False)  # (steps + 1, M, 6) ECI truth: r m, v m/s
    accel_rtn_m_s2: np.ndarray = field(init=False)  # (steps, M, 3) commanded, radial/along/normal
    setpoint: np.ndarray = field(init=False)  # (steps, M) theta_bar rad
    solve_s: np.ndarray = field(init=False)  # (steps, M) controller time per satellite
    qp_path: np.ndarray = field(init=False)  # (steps, M) PATH_CODES
    plans_missing: np.ndarray = field(init=False)  # (steps, M)
    rounds: np.ndarray = field(init=False)  # (steps, M) dmpc-coop: exchanges (0: not iterative)
    residual_rad: np.ndarray = field(init=False)  # (steps, M) dmpc-coop: the last one's residual
    step_solve_s: np.ndarray = field(init=False)  # (steps,) QP time of the step (CentMPC: joint)
    active: np.ndarray = field(init=False)  # (steps + 1, M) bool: in the ring (not deorbited)
    plans: list = field(default_factory=list)  # optional: per step {id: (Np, 6)}
    # mean guidance only (plant/mean_states.py): (steps + 1, M, 6) the mean cylindrical
    # states the controllers were told; None when they were told the truth
    mean_cyl: np.ndarray | None = None
    # geometric links only: (steps, 3) the sensed links announced per step, by state
    # (messages.links: direct, relayed, out); None under ideal links
    links: np.ndarray | None = None

    def __post_init__(self):
        m, s = len(self.ids), self.steps
        self.cyl = np.zeros((s + 1, m, 6))
        self.eci_m = np.zeros((s + 1, m, 6))
        self.accel_rtn_m_s2 = np.zeros((s, m, 3))
        self.setpoint = np.full((s, m), np.nan)
        self.solve_s = np.zeros((s, m))
        self.qp_path = np.full((s, m), PATH_CODES[QpPath.MISSING], dtype=int)
        self.plans_missing = np.zeros((s, m), dtype=int)
        self.rounds = np.zeros((s, m), dtype=int)
        self.residual_rad = np.zeros((s, m))
        self.step_solve_s = np.zeros(s)
        self.active = np.ones((s + 1, m), dtype=bool)

    def record_truth(self, k: int, cyl: np.ndarray, eci_m: np.ndarray, active=None) -> None:
        self.cyl[k], self.eci_m[k] = cyl, eci_m
        if active is not None:
            self.active[k] = active

    def record_mean(self, k: int, mean_cyl: np.ndarray) -> None:
        """Step k's mean cylindrical states (mean guidance), every column."""
        if self.mean_cyl is None:
            self.mean_cyl = np.full_like(self.cyl, np.nan)
        self.mean_cyl[k] = mean_cyl

    def count_links(self, k: int, states: np.ndarray) -> None:
        """Add one sensing's link states (its rows' first column) to step k's counts."""
        if self.links is None:
            self.links = np.zeros((self.steps, 3), dtype=int)
        self.links[k] += np.bincount(states.astype(int), minlength=3)[:3]

    def ring_ids(self, k: int = -1) -> list[int]:
        """The satellites in the ring at step k (all but the ones deorbited by then)."""
        return [sat for sat, on in zip(self.ids, self.active[k], strict=True) if on]

    def record_command(self, k: int, col: int, cmd) -> None:
        """Step k's command (messages.schemas.Command) of the satellite in column col."""
        self.accel_rtn_m_s2[k, col] = cmd.accel_rtn_m_s2
        self.setpoint[k, col] = cmd.setpoint_theta_rad
        self.solve_s[k, col] = cmd.solve_s
        self.qp_path[k, col] = PATH_CODES[cmd.qp_path]
        self.plans_missing[k, col] = cmd.plans_missing
        self.rounds[k, col] = cmd.rounds
        self.residual_rad[k, col] = cmd.residual_rad

    def truncated(self, steps: int) -> Traces:
        """The first ``steps`` steps (a run stopped early)."""
        out = Traces(list(self.ids), steps)
        for name in ARRAYS:
            full = getattr(self, name)
            setattr(
                out,
                name,
                full[: steps + 1].copy()
                if name in ("cyl", "eci_m", "active")
                else full[:steps].copy(),
            )
        if self.mean_cyl is not None:
            out.mean_cyl = self.mean_cyl[: steps + 1].copy()
        if self.links is not None:
            out.links = self.links[:steps].copy()
        return out
