"""An exact shortcut for a box QP solved over and over with nearly the same answer.

dmpc-coop's local update (agents/cooperative.py) is one box QP per exchange,

    min 1/2 v' (H0 + alpha g g') v + (q + c g)' v   over |v_i| <= 1,

where only the scalar c changes from one exchange to the next and the set of inputs that
sit on their bounds seldom changes much. So the bounds the last answer sat on are tried
first: with them fixed, the rest is one linear solve (a Cholesky factor of H0's free block,
kept per set of free inputs, with the rank-one term by Sherman-Morrison). The answer is taken
only if it is the optimum, that is if the KKT conditions hold: the free inputs are inside the
box and every fixed input's multiplier has the sign that keeps it on its bound. If not, a few
primal-dual active-set steps amend the bounds; when they do not end at the optimum either,
the caller solves with Clarabel and hands its answer's bounds back for the next time.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la

KKT_TOL = 1e-9  # a free input this far outside the box, or a multiplier this far below 0, fails


class BoundSetShortcut:
    """One QP family's (H0, g, alpha) shortcut; holds the factors of the free sets tried."""

    def __init__(self, h0: np.ndarray, g: np.ndarray, alpha: float, keep=8, tries=4):
        self.h0, self.g, self.alpha, self.keep, self.tries = h0, g, alpha, keep, tries
        self.signs: np.ndarray | None = None  # the last answer's bounds: -1, 0 (free), +1
        self._factors: dict[bytes, tuple] = {}

    def remember(self, v: np.ndarray) -> None:
        """The bounds an answer (from Clarabel, or ours) sits on, to try first next time."""
        signs = np.zeros(v.size, dtype=np.int8)
        signs[v >= 1.0 - 1e-7] = 1
        signs[v <= -1.0 + 1e-7] = -1
        self.signs = signs

    def solve(self, q: np.ndarray) -> np.ndarray | None:
        """The optimum for linear term q, or None. Starts from the remembered bounds; while
        the KKT conditions fail, a primal-dual active-set step (Hintermueller, Ito and
        Kunisch 2002) moves the inputs that left the box onto their bounds and frees those
        whose multiplier pulls them off, up to ``tries`` times."""
        if self.signs is None or not self.signs.any():
            return None  # no bounds: the caller's box-free formula already said no
        signs = self.signs.copy()
        for _ in range(self.tries):
            v, gradient = self._with_bounds(signs, q)
            outside = np.abs(v) > 1.0 + KKT_TOL
            pulled_off = (signs != 0) & (-signs * gradient < -KKT_TOL)
            if not outside.any() and not pulled_off.any():
                self.signs = signs
                return v
            signs[outside] = np.sign(v[outside]).astype(np.int8)
            signs[pulled_off] = 0
        return None

    def _with_bounds(self, signs: np.ndarray, q: np.ndarray):
        """The minimiser with the inputs of ``signs`` held on those bounds, and the
        objective's gradient there."""
        free = signs == 0
        fixed = signs.astype(float)
        chol, g_free, h_free_fixed = self._factor(free)
        # H_FF v_F = -(q_F + H_FA v_A), H = H0 + alpha g g' (Sherman-Morrison on the g term)
        g_fixed = float(self.g[~free] @ fixed[~free])
        v = fixed
        if chol is not None:
            rhs = -(q[free] + h_free_fixed @ fixed[~free] + self.alpha * g_fixed * g_free)
            y, z = la.cho_solve(chol[:2], rhs), chol[2]
            v[free] = y - z * (self.alpha * (g_free @ y) / (1.0 + self.alpha * (g_free @ z)))
        gradient = self.h0 @ v + q + self.alpha * (self.g @ v) * self.g
        return v, gradient

    def _factor(self, free: np.ndarray):
        """The free block's factors: they depend on which inputs are free, not on which
        bound the others sit on."""
        key = free.tobytes()
        found = self._factors.get(key)
        if found is None:
            if len(self._factors) >= self.keep:
                self._factors.pop(next(iter(self._factors)))
            chol = None
            if free.any():  # the factor, and H0_FF^-1 g_F for Sherman-Morrison
                factor = la.cho_factor(self.h0[np.ix_(free, free)])
                chol = (*factor, la.cho_solve(factor, self.g[free]))
            found = (chol, self.g[free], self.h0[np.ix_(free, ~free)])
            self._factors[key] = found
        return found
