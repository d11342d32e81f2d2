"""The Heaviside step reformulation of a Filippov system [HEAV].

Each switching function ``c_j`` gets a set-valued step ``alpha_j in [0, 1]``
(1 where ``c_j > 0``, 0 where ``c_j < 0``): the solution of the LP
``min -c^T alpha`` over ``0 <= alpha <= 1``, whose KKT conditions are

    c(x) = lambda_p - lambda_n,
    0 <= lambda_n  ⟂  alpha >= 0,
    0 <= lambda_p  ⟂  1 - alpha >= 0.

``lambda_p = max(c, 0)`` and ``lambda_n = max(-c, 0)`` are continuous in
time, which is what FESD's cross complementarity reads. The Filippov
weights are products, ``theta_i = prod_j ((1 - S_ij)/2 + S_ij alpha_j)``
(unions of basic regions sum theirs), or the model gives ``f(x, u, alpha)``
directly (`fesd.model.StepForm`). ``m`` switching functions need ``m``
steps where Stewart's reformulation needs ``2^m`` weights.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from fesd.model import MAX_ENUMERATED_STEPS, FilippovModel, region_weights
from fesd.numeric import NumericFunction
from fesd.reformulation.base import PointAlgebraics, StageAlgebraics, VarSpec
from fesd.reformulation.groups import GroupedSides, pattern_overlap

__all__ = ["HeavisideReformulation"]

_INF = float("inf")


def _interleave(a: ca.SX, b: ca.SX) -> ca.SX:
    """``[a_0, b_0, a_1, b_1, ...]``: one group of two entries per switching function."""
    return ca.vec(ca.horzcat(a, b).T)


class HeavisideReformulation(GroupedSides):
    """Heaviside step DCS of a `FilippovModel` (one ``alpha, lambda_p, lambda_n`` per ``c_j``).

    Blocks: ``alpha``, ``lambda_p`` and ``lambda_n`` at a stage,
    ``lambda_p`` and ``lambda_n`` at a boundary point, each with one entry
    per switching function (subsystems concatenated).

    Sides: per switching function a group of two entries, the stage side
    ``(alpha_j, 1 - alpha_j)`` against the point side ``(lambda_n_j,
    lambda_p_j)``. Active entries of a group: ``alpha_j`` alone where
    ``c_j > 0``, ``1 - alpha_j`` alone where ``c_j < 0``, both on a sliding
    surface ``c_j = 0``.
    """

    name = "heaviside"

    def __init__(self, model: FilippovModel) -> None:
        self.model = model
        m = model.n_c
        self._n_c = m
        self._offsets = np.arange(0, 2 * m + 1, 2)
        # Parameters and time (`FilippovModel.pt`): the time of a point comes with p.
        x, u, p = model.x, model.u, model.pt
        alpha = ca.SX.sym("alpha", m)
        form = model.step_form
        if form is not None:
            f = ca.substitute(form.f, form.alpha, alpha)
        else:
            f = model.f0
            start = 0
            for sub in model.subsystems:
                theta = sub.region_weights(alpha[start : start + sub.n_c])
                f = f + ca.mtimes(sub.F, theta)
                start += sub.n_c
        self._f = ca.Function("f", [x, u, p, alpha], [f], ["x", "u", "p", "alpha"], ["f"])
        self._c = ca.Function("c", [x, p], [model.c], ["x", "p"], ["c"])
        self._c_numeric = NumericFunction(self._c)
        self._alpha = alpha

    # -- the DCS ----------------------------------------------------------------

    def stage_layout(self) -> tuple[VarSpec, ...]:
        m = self._n_c
        return (
            VarSpec("alpha", m, 0.0, 1.0, 0.5),
            VarSpec("lambda_p", m, 0.0, _INF, 1.0),
            VarSpec("lambda_n", m, 0.0, _INF, 1.0),
        )

    def point_layout(self) -> tuple[VarSpec, ...]:
        m = self._n_c
        return (VarSpec("lambda_p", m, 0.0, _INF, 1.0), VarSpec("lambda_n", m, 0.0, _INF, 1.0))

    def rhs(self, x: ca.SX, u: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        return self._f(x, u, p, alg["alpha"])

    def _lp_stationarity(self, x: ca.SX, p: ca.SX, alg: PointAlgebraics) -> ca.SX:
        return self._c(x, p) - alg["lambda_p"] + alg["lambda_n"]

    def stage_conditions(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        return self._lp_stationarity(x, p, alg)

    def point_conditions(self, x: ca.SX, p: ca.SX, alg: PointAlgebraics) -> ca.SX:
        return self._lp_stationarity(x, p, alg)

    def stage_side(self, alg: StageAlgebraics) -> ca.SX:
        return _interleave(alg["alpha"], 1 - alg["alpha"])

    def point_side(self, alg: StageAlgebraics | PointAlgebraics) -> ca.SX:
        return _interleave(alg["lambda_n"], alg["lambda_p"])

    # -- Gauss-Legendre end point -------------------------------------------------

    def end_layout(self) -> tuple[VarSpec, ...]:
        return (self.stage_layout()[0],)  # alpha at the end point

    def end_correction(
        self, x: ca.SX, u: ca.SX, p: ca.SX, alg: PointAlgebraics, side_end: ca.SX
    ) -> ca.SX:
        # The steps at the end, complementary to the element's multipliers,
        # against the stage steps extrapolated to the end: equal outside
        # sliding modes (no move), a move onto the surface in them.
        extrapolated = side_end[0::2]
        return self._f(x, u, p, alg["alpha"]) - self._f(x, u, p, extrapolated)

    # -- switch detection -----------------------------------------------------------

    def switch_indicator(
        self, back_stage: ca.SX, back_point: ca.SX, fwd_stage: ca.SX, fwd_point: ca.SX
    ) -> ca.SX:
        """Per switching function: zero exactly where its sign pattern changes.

        The ``lambda_p`` and ``lambda_n`` terms are those of [HEAV (39)]: sums
        over the element before and after the boundary, multiplied, so that
        each vanishes when ``c_j`` leaves or reaches its sign. Inside a sliding
        mode both multipliers vanish on both sides, so a third term, the
        product of ``sum alpha_j`` and ``sum (1 - alpha_j)`` on both sides,
        positive only when ``alpha_j`` is strictly between 0 and 1, keeps the
        steps of a sliding mode equidistant; it is zero at every entry or exit
        of a sliding mode, where one side has ``alpha_j`` at 0 or 1.
        """
        b_slide = back_stage[0::2] * back_stage[1::2]
        f_slide = fwd_stage[0::2] * fwd_stage[1::2]
        b_neg, b_pos = back_point[0::2], back_point[1::2]
        f_neg, f_pos = fwd_point[0::2], fwd_point[1::2]
        # Normalised (`pattern_overlap`): with many switching functions the raw
        # product of m such terms underflows.
        return pattern_overlap([b_pos, b_neg, b_slide], [f_pos, f_neg, f_slide])

    # -- values at a known state ----------------------------------------------------

    def filippov_multipliers(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        """Weights of the model's regions (for a step-form model, its ``2^m`` basic
        regions) from the steps; for a step-form model with more switching
        functions than `MAX_ENUMERATED_STEPS`, too many regions to list, the
        weights ``(alpha_j, 1 - alpha_j)`` of the two sides of every surface."""
        if self.model.step_form is not None and self._n_c > MAX_ENUMERATED_STEPS:
            return self.stage_side(alg)
        alpha = alg["alpha"]
        parts, start = [], 0
        for sub in self.model.subsystems:
            parts.append(region_weights(sub.S, alpha[start : start + sub.n_c]))
            start += sub.n_c
        return ca.vertcat(*parts)

    def _c_at(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        (c,) = self._c_numeric(x, p)
        if not np.all(np.isfinite(c)):
            raise ValueError(
                f"x: the switching functions are not finite at x = {np.ravel(x).tolist()} "
                f"(c = {c.tolist()})"
            )
        return c

    def point_values(self, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        c = self._c_at(x, p)
        return {"lambda_p": np.maximum(c, 0.0), "lambda_n": np.maximum(-c, 0.0)}

    def symbolic_point_values(self, x: ca.SX, p: ca.SX) -> dict[str, ca.SX]:
        c = self._c(x, p)
        return {"lambda_p": ca.fmax(c, 0.0), "lambda_n": ca.fmax(-c, 0.0)}

    def symbolic_next_guess(
        self, x: ca.SX, p: ca.SX, last: Mapping[str, ca.SX]
    ) -> dict[str, ca.SX]:
        return {"alpha": last["alpha"], **self.symbolic_point_values(x, p)}

    def stage_guess(
        self,
        x: np.ndarray,
        p: np.ndarray,
        active: list[frozenset[int]] | None = None,
        inactive_floor: float = 0.0,
    ) -> dict[str, np.ndarray]:
        """Stage algebraics at ``x`` with the given active entries per switching function.

        Entry 0 of a group is ``alpha_j`` (active: ``alpha_j = 1``), entry 1 is
        ``1 - alpha_j`` (active: ``alpha_j = 0``), both: a sliding mode
        (``alpha_j = 1/2``). Multipliers of active entries are zero, the others
        follow from ``c(x)`` (at least ``inactive_floor``). By default from the
        sign of ``c(x)``.
        """
        c = self._c_at(x, p)
        scale = max(1.0, float(np.max(np.abs(c), initial=0.0)))
        if active is None:
            active = [
                frozenset({0, 1}) if abs(cj) <= 1e-12 * scale else frozenset({0} if cj > 0 else {1})
                for cj in c
            ]
        alpha = np.empty_like(c)
        lam_p, lam_n = np.zeros_like(c), np.zeros_like(c)
        for j, entries in enumerate(active):
            if entries == {0}:
                alpha[j], lam_p[j] = 1.0, max(c[j], inactive_floor)
            elif entries == {1}:
                alpha[j], lam_n[j] = 0.0, max(-c[j], inactive_floor)
            else:
                alpha[j] = 0.5
        return {"alpha": alpha, "lambda_p": lam_p, "lambda_n": lam_n}

    def _guess_side(self, guess: dict[str, np.ndarray]) -> np.ndarray:
        return np.ravel(np.column_stack([guess["alpha"], 1.0 - guess["alpha"]]))

    def _guess_with_side(self, guess: dict[str, np.ndarray], side: np.ndarray) -> dict:
        return {**guess, "alpha": side[0::2]}

    def next_stage_guess(
        self, x: np.ndarray, p: np.ndarray, last: Mapping[str, np.ndarray]
    ) -> dict[str, np.ndarray]:
        """The last steps carried over; the multipliers follow from the state exactly."""
        return {"alpha": last["alpha"], **self.point_values(x, p)}
