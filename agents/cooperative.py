"""DMPC-coop: CentMPC's joint problem solved by the spacecraft themselves, over neighbor links.

CentMPC (agents/central.py) minimises sum_i f_i(v_i) + w sum_i (t_i - mean_{j in N_i} t_j -
c_i)^2, where f_i is satellite i's own cost, t_i = g.v_i + phi.s0_i its terminal angle
measured from its own current angle and c_i the mean offset of its neighbors now. Only the
terminal angles couple the satellites, and each coupling term h_i belongs to one satellite.

Each satellite i keeps a copy y_ij of each neighbor's terminal angle and owns its term
h_i(t_i, y_i). Consensus y_ij = t_j is enforced by ADMM on the edges (Boyd et al. 2011,
sec. 7.2, general form consensus; with the edge variable z_ij = (y_ij + t_j) / 2 and the
owner's dual the negative of the holder's, both ends of an edge compute the same z). One
iteration is one exchange: every satellite publishes its t_i and its copies y_ij to its
neighbors, then each updates the z and the duals of its edges from what it got. Its local
update minimises

    f_i(v) + h_i(t, y) + rho/2 sum_j (y_j - z_ij + u_ij)^2 + rho/2 sum_k (t - z_ki + u'_ki)^2

over v in the thrust box and y free. y is eliminated in closed form, which leaves one more
quadratic in the scalar t: the same QP as DMPC-IS's with another terminal weight, solved by the
exact box-free shortcut when it stays in the box; otherwise by holding the bounds of the last
saturated answer (agents/active_set.py, KKT-checked), and by Clarabel when that fails.

The penalty defaults to rho = sqrt(w / gamma), the geometric mean of the coupling's curvature
and that of the local cost in t (gamma = g' H0^-1 g); measured fastest on the paper's scenario
(docs/COOPERATIVE.md). z and the duals carry over from step to step (the z shifted by the
sensed change of each angle), so a step starts where the last one ended; with ``drift`` set,
each z also moves on by a share of its predicted drift (``CoopAgent._predict``).

A satellite stops iterating after ``iterations`` exchanges, or, with a ``tolerance`` set,
earlier once its residuals (the disagreement of its copies with the owners' values and the
change of its z, in rad) and those its neighbors reported are all within it, and at least
``min_iterations`` exchanges are made. That test is local: a quiet neighborhood far from a
disturbance can stop before the disturbance reaches it (a cold start after a deorbit does
exactly that), so it is off by default. Nor do the residuals show the slowest modes' lag
(the ring's common mode and first harmonics, the objective's flat directions:
benchmarks/bench_coop_spectrum.py), which the floor ``min_iterations`` keeps following. A
neighbor that has stopped keeps its last values; a missing message leaves that edge as it
was. The satellite never learns how many satellites there are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.linalg as la

from ringmpc.agents.active_set import BoundSetShortcut
from ringmpc.agents.controllers import Decision, PlanPredictor
from ringmpc.agents.kinds import HOLDER
from ringmpc.agents.model import THETA
from ringmpc.agents.neighbors import Neighbors, neighbor_offsets, select_neighbors, wrap_angle
from ringmpc.agents.params import CoopSettings, MpcParams
from ringmpc.agents.qp import BOX_TOL, NV, QpSolution, ScaledModel, SparseQP, scaled_model
from ringmpc.messages.names import QpPath


class RoundValues(NamedTuple):
    """What a satellite tells its neighbors after one local update (a named tuple: one is
    made per update and per neighbor's message; 1.3 us against a frozen dataclass's 3.3)."""

    t: float  # its terminal angle, rad, from its own current angle
    copies: Mapping[int, float]  # its copy of each neighbor's terminal angle (rad, theirs)
    # each copy's edge as this update found it, (consensus value rad, dual): the copy's owner
    # adopts it, so that a round one end missed does not leave the two ends apart
    edges: Mapping[int, tuple[float, float]]
    settled: bool  # its residuals were within tolerance before this update
    final: bool  # its last update of the step: use these values from now on


@dataclass
class _Edge:
    """One neighbor j, seen from satellite i: the consensus value and dual of i's copy of
    t_j (``z_copy``, ``u_copy``) and of j's copy of t_i (``z_own``, ``u_own``)."""

    z_copy: float = 0.0
    u_copy: float = 0.0
    z_own: float = 0.0
    u_own: float = 0.0
    theta: float = math.nan  # the neighbor's sensed angle when z_copy was last set (rad)
    # the drift prediction (CoopSettings.coop_drift): z_copy and z_own at the end of the last
    # step, each in its frame then, and their filtered change per step (rad)
    z_ends: tuple[float, float] | None = None
    drift_copy: float = 0.0
    drift_own: float = 0.0


@dataclass
class _Step:
    """What one step's iterations need."""

    own_state: np.ndarray
    s0: np.ndarray
    v0: np.ndarray  # box-free minimiser of f_i alone
    t0: float  # its terminal angle
    q_s0: np.ndarray  # f_i's linear term in v, q0_x @ s0
    t_free: float  # the terminal angle with no thrust, phi . s0 (rad)
    c: float  # mean neighbor offset now (rad)
    ids: tuple[int, ...]
    neighbors: Neighbors
    rounds: int = 0  # local updates so far
    residual: float = 0.0  # rad: the last absorbed exchange's, max(primal, change)
    settled: bool = False  # residuals within tolerance after the last exchange
    finish: bool = False  # the next update is the last (everyone around has settled)
    done: bool = False  # the last update is made: decide
    v: np.ndarray | None = None
    t: float = 0.0
    copies: dict = field(default_factory=dict)
    path: str = QpPath.UNCONSTRAINED
    status: str = "box-free"
    iterations: int = 0  # Clarabel's, summed over the step


class CoopAgent:
    """One satellite's side of the distributed solve: begin a step, then alternate
    ``absorb`` (the neighbors' values of the last exchange) and ``update``."""

    def __init__(
        self,
        sat: int,
        params: MpcParams,
        neighbors: int,
        settings: CoopSettings = CoopSettings(),
        model: ScaledModel | None = None,
    ):
        self.sat, self.neighbors, self.settings = sat, neighbors, settings
        self.model = m = model or scaled_model(params)
        self.predictor = m.shared("predictor", lambda: PlanPredictor(params))
        # v0 = k0 @ s0; kappa = H0^-1 g; gamma = g' H0^-1 g (read-only, shared in a process)
        self.k0, self.kappa, self.gamma = m.shared("coop", lambda: _coop_terms(m))
        self.w = m.w_theta
        self.rho = settings.rho or math.sqrt(self.w / self.gamma)
        self.edges: dict[int, _Edge] = {}
        self.own_theta = math.nan  # own angle at the last step (rad)
        self.step: _Step | None = None
        self._solvers: dict[float, tuple[SparseQP, BoundSetShortcut]] = {}

    # A step ------------------------------------------------------------------------------
    def begin(self, own_state: np.ndarray, sensed: Mapping[int, np.ndarray]) -> RoundValues:
        """A new step from the own and sensed states (SI, 6 each); returns the first
        update's values for the neighbors."""
        theta = float(own_state[THETA])
        sensed_theta = {i: float(x[THETA]) for i, x in sensed.items()}
        chosen = select_neighbors(theta, sensed_theta, self.neighbors)
        offsets = neighbor_offsets(theta, sensed_theta, chosen)
        c = float(np.mean(offsets)) if chosen.ids else 0.0
        s0 = self.model.to_scaled(own_state)
        v0 = self.k0 @ s0
        q_s0, t_free = self.model.q0_x @ s0, float(s0 @ self.model.phi_theta_end)
        t0 = float(v0 @ self.model.g_theta + t_free)
        self._carry_over(theta, sensed_theta, chosen.ids)
        self.step = _Step(own_state, s0, v0, t0, q_s0, t_free, c, chosen.ids, chosen)
        return self.update()

    def _carry_over(self, theta: float, sensed_theta: dict, ids: tuple) -> None:
        """Keep the edges of neighbors still chosen, their z moved to this step's frames
        (a terminal angle is measured from its owner's current angle, which moved), and on
        by their predicted drift when ``settings.coop_drift`` is set."""
        own_moved = float(wrap_angle(theta - self.own_theta)) if self.edges else 0.0
        # a step whose update hit the thrust box says nothing of the box-free optimum's drift
        saturated = self.step is not None and self.step.path != QpPath.UNCONSTRAINED
        kept = {}
        for j in ids:
            edge = self.edges.get(j)
            if edge is None:
                edge = _Edge()
            else:
                moved = float(wrap_angle(sensed_theta[j] - edge.theta))
                edge.z_copy -= moved
                edge.z_own -= own_moved
                if self.settings.coop_drift:
                    self._predict(edge, moved, own_moved, saturated)
            edge.theta = sensed_theta[j]
            kept[j] = edge
        self.edges, self.own_theta = kept, theta

    def _predict(self, edge: _Edge, moved: float, own_moved: float, saturated: bool) -> None:
        """Prediction-correction (as in time-varying optimisation): the optimum drifts from
        step to step as the ring closes its gaps, and K exchanges only follow it with a lag,
        longest for the slow ring-wide modes. So each consensus value starts the step moved
        on by a share of its drift, an exponentially filtered change of its end-of-step value.
        Only the consensus values: moving the duals too was measured worse (docs/
        COOPERATIVE.md). Both ends of an edge predict alike from the same values."""
        ends = (edge.z_copy, edge.z_own)
        if edge.z_ends is None or saturated:
            edge.drift_copy = edge.drift_own = 0.0
        else:
            eta, gain = self.settings.coop_drift_filter, self.settings.coop_drift
            change_copy = edge.z_copy - (edge.z_ends[0] - moved)
            change_own = edge.z_own - (edge.z_ends[1] - own_moved)
            edge.drift_copy += eta * (change_copy - edge.drift_copy)
            edge.drift_own += eta * (change_own - edge.drift_own)
            edge.z_copy += gain * edge.drift_copy
            edge.z_own += gain * edge.drift_own
        edge.z_ends = ends

    def update(self) -> RoundValues:
        """The local minimisation with the edges as they are: the step's last when the
        iterations are used up or everyone around has settled."""
        st = self.step
        assert st is not None, "begin() first"
        p = len(st.ids)
        w, rho = self.w, self.rho
        around = [self.edges[j] for j in st.ids]
        edges = {j: (e.z_copy, e.u_copy) for j, e in zip(st.ids, around, strict=True)}
        r = [e.z_copy - e.u_copy for e in around]
        q = [e.z_own - e.u_own for e in around]
        if p:
            shrink = 1.0 + 2.0 * w / (rho * p)
            w_eff, target = w / shrink, st.c + numpy_sum(r) / p
            alpha = 2.0 * w_eff + rho * p  # (alpha/2) t^2 - beta t is all the edges add
            beta = 2.0 * w_eff * target + rho * numpy_sum(q)
        else:  # alone: CentMPC's term is w t^2 (no neighbors, no offset)
            alpha, beta, target, shrink = 2.0 * w, 0.0, 0.0, 1.0
        v, t = self._minimise(alpha, beta)
        st.v, st.t, st.rounds = v, t, st.rounds + 1
        if p:
            s = (t - target) / shrink
            moved = float(2.0 * w * s / (rho * p))
            st.copies = {j: r_j + moved for j, r_j in zip(st.ids, r, strict=True)}
        st.done = st.finish or st.rounds >= self.settings.iterations
        return RoundValues(t, dict(st.copies), edges, st.settled, st.done)

    def reopen(self, values: RoundValues) -> RoundValues:
        """The last update was to be final, but a neighbor not known to have stopped will not
        hear of it (the link lost it), and may wait for our next round: iterate one more."""
        st = self.step
        assert st is not None, "begin() first"
        st.done = st.finish = False
        return values._replace(final=False)

    def _minimise(self, alpha: float, beta: float) -> tuple[np.ndarray, float]:
        """min f_i(v) + alpha/2 t^2 - beta t over the box, t = g.v + phi.s0."""
        st, m = self.step, self.model
        assert st is not None, "begin() first"
        t = (st.t0 + beta * self.gamma) / (1.0 + alpha * self.gamma)
        v = st.v0 - (alpha * t - beta) * self.kappa
        if np.abs(v).max() <= 1.0 + BOX_TOL:
            st.path, st.status = QpPath.UNCONSTRAINED, "box-free"
            return v, t
        sparse, bounds = self._solvers_for(alpha)
        z = bounds.solve(st.q_s0 + (alpha * st.t_free - beta) * m.g_theta)
        if z is not None:  # the bounds of the last answer are this one's: exact, no Clarabel
            st.path, st.status = QpPath.BOUND_SET, "bound set"
            return z, float(z @ m.g_theta + st.t_free)
        z, status, iters = sparse.solve(st.s0, {sparse.theta_end_offset: -beta})
        st.iterations += iters
        if z is None:
            st.path, st.status = QpPath.FALLBACK, status
            v = np.clip(v, -1.0, 1.0)
        else:
            st.path, st.status, v = QpPath.CLARABEL, status, z
            bounds.remember(z)
        return v, float(v @ m.g_theta + st.t_free)

    def _solvers_for(self, alpha: float) -> tuple[SparseQP, BoundSetShortcut]:
        if alpha not in self._solvers:  # one per neighbor count: built once
            coupling = np.array([[alpha]])
            self._solvers[alpha] = (
                SparseQP(self.model, coupling=coupling),
                BoundSetShortcut(self.model.h0, self.model.g_theta, alpha),
            )
        return self._solvers[alpha]

    def absorb(self, values: Mapping[int, RoundValues], settled=frozenset()) -> None:
        """The neighbors' values of the exchange after our last update (a neighbor missing
        from ``values`` leaves its edge as it was); ``settled``: neighbors done with the step
        whose residuals were within tolerance (they count as settled)."""
        st, relax = self.step, self.settings.relax
        assert st is not None, "begin() first"
        primal = change = 0.0
        everyone = all(j in values or j in settled for j in st.ids)
        for j in st.ids:
            got = values.get(j)
            if got is None:
                continue
            edge = self.edges[j]
            if self.settings.coop_edges == HOLDER and self.sat in got.edges:
                # j holds the copy of our t: its edge is the truth, ours a replica (equal
                # unless one of us missed a round: then the duals would drift apart for good)
                edge.z_own, u_copy = got.edges[self.sat]
                edge.u_own = -u_copy
            mine_there = got.copies.get(self.sat, st.t)  # its copy of our t
            primal = max(primal, abs(st.copies[j] - got.t), abs(st.t - mine_there))
            # over-relaxed (Boyd et al. 2011, sec. 3.4.3): both ends relax toward the same z
            a, b = relax, 1.0 - relax
            copy, theirs = a * st.copies[j] + b * edge.z_copy, a * got.t + b * edge.z_copy
            ours, mine = a * st.t + b * edge.z_own, a * mine_there + b * edge.z_own
            z_copy, z_own = 0.5 * (copy + theirs), 0.5 * (ours + mine)
            change = max(change, abs(z_copy - edge.z_copy), abs(z_own - edge.z_own))
            edge.z_copy, edge.z_own = z_copy, z_own
            edge.u_copy += copy - z_copy
            edge.u_own += ours - z_own
            everyone &= got.settled
        if values:
            st.residual = max(primal, change)
        tol = self.settings.tolerance
        # no message is no evidence of a small residual, unless no neighbor iterates any more
        heard = bool(values) or everyone
        floor = st.rounds >= self.settings.min_iterations
        st.settled = tol > 0.0 and heard and floor and primal <= tol and change <= tol
        st.finish = st.settled and everyone

    def decision(self) -> Decision:
        st = self.step
        assert st is not None and st.v is not None, "update() first"
        vi = st.v.reshape(-1, NV)
        return Decision(
            accel_rtn_m_s2=self.predictor.accel(vi),
            plan=self.predictor.plan(st.own_state, vi),
            setpoint_theta_rad=float(st.own_state[THETA] + st.c),
            neighbors=st.neighbors,
            qp=QpSolution(vi, st.path, st.status, st.iterations),
            rounds=st.rounds,
            residual_rad=st.residual,
        )


def numpy_sum(values: list[float]) -> float:
    """``np.sum`` of a few floats, bit for bit: numpy adds fewer than 8 values one after the
    other from 0 (tested), so Python's sum is the same, and over 10x cheaper than numpy on a
    list (0.5 against 6 us for two, measured under load); more go to numpy, whose 8-way
    pairwise order Python's sum would not repeat."""
    return sum(values, 0.0) if len(values) < 8 else float(np.add.reduce(values))


def penalty_terms(m: ScaledModel) -> tuple[float, float]:
    """(w, gamma): the coupling's weight on a terminal angle and the inverse curvature of a
    satellite's own cost in it (gamma = g' H0^-1 g), whose geometric mean sqrt(w / gamma) is
    the default penalty."""
    return m.w_theta, m.shared("coop", lambda: _coop_terms(m))[2]


def _coop_terms(m: ScaledModel):
    chol = la.cho_factor(m.h0)
    kappa = la.cho_solve(chol, m.g_theta)
    return -la.cho_solve(chol, m.q0_x), kappa, float(m.g_theta @ kappa)


def solve_together(agents: Mapping[int, CoopAgent], states: Mapping[int, np.ndarray]):
    """One step of every agent over perfect links, in one process, with the protocol's
    rounds (agents/coop_protocol.py): a round's values reach the neighbors once, an agent
    that has made its last update sends nothing more. Returns {sat: Decision}. (Tests and
    benchmarks; the runs go through the protocol itself.)"""
    values, finished = {}, set()
    for sat, agent in agents.items():
        others = {j: x for j, x in states.items() if j != sat}
        values[sat] = agent.begin(states[sat], others)
    while not all(_begun(a).done for a in agents.values()):
        finished |= {sat for sat, v in values.items() if v.final}
        inbox = {
            sat: {j: values[j] for j in _begun(a).ids if j in values} for sat, a in agents.items()
        }
        values = {}
        for sat, agent in agents.items():
            if not _begun(agent).done:
                agent.absorb(inbox[sat], settled=finished)
                values[sat] = agent.update()
    return {sat: a.decision() for sat, a in agents.items()}


def _begun(agent: CoopAgent) -> _Step:
    """The step ``agent`` has begun."""
    assert agent.step is not None, "begin() first"
    return agent.step
