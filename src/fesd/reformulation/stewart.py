"""Stewart's reformulation of a Filippov system [FESD (8)].

With the indicator ``g(x) = -S c(x)`` (smallest entry marks the active
region), the Filippov weights ``theta`` solve ``min g^T theta`` over the
unit simplex; its KKT conditions give, per subsystem,

    xdot = f0 + F theta,   0 = g(x) - lambda - mu e,   1 = e^T theta,
    0 <= theta  ⟂  lambda >= 0.

``lambda = g - min(g) e`` and ``mu = min(g)`` are continuous in time; that
is what lets FESD locate switches through the boundary values of lambda.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from fesd.model import FilippovModel, FilippovSubsystem
from fesd.numeric import NumericFunction
from fesd.reformulation.base import PointAlgebraics, StageAlgebraics, VarSpec
from fesd.reformulation.groups import GroupedSides, pattern_overlap

__all__ = ["StewartReformulation"]

_INF = float("inf")


def _basic_regions(sub: FilippovSubsystem) -> tuple[FilippovSubsystem, np.ndarray]:
    """``sub`` with every union region (zeros in its row of ``S``) split into its basic
    regions, and the 0/1 matrix that sums basic weights back into the given regions.

    Stewart's indicator ``-S c`` singles out the region of a point only for
    full sign rows, so a union enters the DCS as its basic regions, each
    with the union's field.
    """
    rows, fields, owner = [], [], []
    for i, row in enumerate(np.asarray(sub.S)):
        free = np.flatnonzero(row == 0)
        for k in range(2 ** len(free)):
            basic = row.copy()
            for b, j in enumerate(free):
                basic[j] = 1 - 2 * ((k >> b) & 1)
            rows.append(basic)
            fields.append(sub.fields[i])
            owner.append(i)
    merge = np.zeros((sub.n_f, len(rows)))
    merge[owner, np.arange(len(rows))] = 1.0
    S = np.array(rows, dtype=int)
    S.setflags(write=False)
    return FilippovSubsystem(c=sub.c, S=S, fields=tuple(fields)), merge


class StewartReformulation(GroupedSides):
    """Stewart DCS of a `FilippovModel` (one ``theta, lambda, mu`` block per subsystem).

    Blocks: ``theta`` and ``lambda`` have one entry per basic region
    (subsystems concatenated; a region that is a union of basic regions,
    zeros in its row of ``S``, counts as its basic regions), ``mu`` has one
    entry per subsystem. Reported weights (`stage_outputs`) are per region
    of the model.
    """

    name = "stewart"

    def __init__(self, model: FilippovModel) -> None:
        self.model = model
        split = [_basic_regions(s) for s in model.subsystems]
        subsystems = [sub for sub, _ in split]
        self._n_sub = len(subsystems)
        # Offsets of each subsystem inside the concatenated theta/lambda.
        sizes = [s.n_f for s in subsystems]
        self._offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self._n_theta = int(self._offsets[-1])
        merge = np.zeros((model.n_theta, self._n_theta))
        row = 0
        for k, (_, m) in enumerate(split):
            merge[row : row + m.shape[0], self._offsets[k] : self._offsets[k + 1]] = m
            row += m.shape[0]
        # None where every region is basic: weights are reported as they are.
        self._merge = None if merge.shape[0] == merge.shape[1] else ca.DM(merge)
        g = ca.vertcat(*[-ca.mtimes(ca.DM(s.S.astype(float)), s.c) for s in subsystems])
        # Parameters and time (`FilippovModel.pt`): the time of a point comes with p.
        pt = model.pt
        self._g = ca.Function("g", [model.x, pt], [g], ["x", "p"], ["g"])
        self._F = [
            ca.Function(f"F{k}", [model.x, model.u, pt], [s.F]) for k, s in enumerate(subsystems)
        ]
        self._f0 = ca.Function("f0", [model.x, model.u, pt], [model.f0])
        self._g_numeric = NumericFunction(self._g)

    @property
    def n_theta(self) -> int:
        """Weights of the DCS: one per basic region."""
        return self._n_theta

    def indicator(self, x: ca.SX, p: ca.SX) -> ca.SX:
        """``g(x) = -S c(x)``, all subsystems stacked."""
        return self._g(x, p)

    def stage_layout(self) -> tuple[VarSpec, ...]:
        n, k = self._n_theta, self._n_sub
        # Initial weights on each subsystem's simplex.
        sizes = np.diff(self._offsets)
        theta0 = np.concatenate([np.full(n_f, 1.0 / n_f) for n_f in sizes])
        return (
            VarSpec("theta", n, 0.0, _INF, theta0),
            VarSpec("lam", n, 0.0, _INF, 1.0),
            VarSpec("mu", k, -_INF, _INF, 0.0),
        )

    def point_layout(self) -> tuple[VarSpec, ...]:
        return (
            VarSpec("lam", self._n_theta, 0.0, _INF, 1.0),
            VarSpec("mu", self._n_sub, -_INF, _INF, 0.0),
        )

    def end_layout(self) -> tuple[VarSpec, ...]:
        return (self.stage_layout()[0],)  # theta at the end point

    def end_conditions(self, alg: PointAlgebraics) -> ca.SX:
        return ca.vertcat(*[ca.sum1(t) - 1 for t in self._split(alg["theta"])])

    def end_correction(
        self, x: ca.SX, u: ca.SX, p: ca.SX, alg: PointAlgebraics, side_end: ca.SX
    ) -> ca.SX:
        # Weights that sum to zero per subsystem, on the regions active in the
        # element: in a sliding mode a move across the surface, else nothing.
        out = ca.SX.zeros(x.shape)
        for F, theta, extrapolated in zip(
            self._F, self._split(alg["theta"]), self._split(side_end), strict=True
        ):
            out = out + ca.mtimes(F(x, u, p), theta - extrapolated)
        return out

    def rhs(self, x: ca.SX, u: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        out = self._f0(x, u, p)
        for F, theta in zip(self._F, self._split(alg["theta"]), strict=True):
            out = out + ca.mtimes(F(x, u, p), theta)
        return out

    def _lp_stationarity(self, x: ca.SX, p: ca.SX, lam: ca.SX, mu: ca.SX) -> ca.SX:
        parts = []
        for k, (g_k, lam_k) in enumerate(
            zip(self._split(self._g(x, p)), self._split(lam), strict=True)
        ):
            parts.append(g_k - lam_k - mu[k])
        return ca.vertcat(*parts)

    def stage_conditions(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        sums = [ca.sum1(t) - 1 for t in self._split(alg["theta"])]
        return ca.vertcat(self._lp_stationarity(x, p, alg["lam"], alg["mu"]), *sums)

    def point_conditions(self, x: ca.SX, p: ca.SX, alg: PointAlgebraics) -> ca.SX:
        return self._lp_stationarity(x, p, alg["lam"], alg["mu"])

    def stage_side(self, alg: StageAlgebraics) -> ca.SX:
        return alg["theta"]

    def point_side(self, alg: StageAlgebraics | PointAlgebraics) -> ca.SX:
        return alg["lam"]

    def filippov_multipliers(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        if self._merge is None:
            return alg["theta"]
        return ca.mtimes(self._merge, alg["theta"])

    def point_values(self, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        (g,) = self._g_numeric(x, p)
        lam = np.empty_like(g)
        mu = np.empty(self._n_sub)
        for k in range(self._n_sub):
            sl = slice(int(self._offsets[k]), int(self._offsets[k + 1]))
            mu[k] = g[sl].min()
            lam[sl] = g[sl] - mu[k]
        return {"lam": lam, "mu": mu}

    def symbolic_point_values(self, x: ca.SX, p: ca.SX) -> dict[str, ca.SX]:
        g = self._g(x, p)
        lam, mu = [], []
        for k in range(self._n_sub):
            g_k = g[int(self._offsets[k]) : int(self._offsets[k + 1])]
            mu.append(ca.mmin(g_k))
            lam.append(g_k - mu[-1])
        return {"lam": ca.vertcat(*lam), "mu": ca.vertcat(*mu)}

    def symbolic_next_guess(
        self, x: ca.SX, p: ca.SX, last: Mapping[str, ca.SX]
    ) -> dict[str, ca.SX]:
        return {"theta": last["theta"], **self.symbolic_point_values(x, p)}

    def stage_guess(
        self,
        x: np.ndarray,
        p: np.ndarray,
        active: list[frozenset[int]] | None = None,
        inactive_floor: float = 0.0,
    ) -> dict[str, np.ndarray]:
        """Stage algebraics at ``x`` with the given regions active (one set per subsystem).

        Weights are spread evenly over each active set; multipliers of active
        regions are zero, the others follow from the indicator ``g(x)`` (at
        least ``inactive_floor``). By default the regions of smallest
        indicator are active.
        """
        (g,) = self._g_numeric(x, p)
        if not np.all(np.isfinite(g)):
            # No region is the active one where a switching function is undefined.
            raise ValueError(
                f"x: the switching functions are not finite at x = {np.ravel(x).tolist()} "
                f"(g = -S c = {g.tolist()})"
            )
        theta, lam = np.zeros_like(g), np.zeros_like(g)
        mu = np.empty(self._n_sub)
        for k in range(self._n_sub):
            lo, hi = int(self._offsets[k]), int(self._offsets[k + 1])
            g_k = g[lo:hi]
            if active is None:
                spread = g_k - g_k.min()
                idx = np.flatnonzero(spread <= 1e-12 * max(1.0, float(spread.max())))
            else:
                idx = np.array(sorted(active[k]), dtype=int)
            theta[lo + idx] = 1.0 / len(idx)
            mu[k] = g_k[idx].min()
            lam[lo:hi] = np.maximum(g_k - mu[k], inactive_floor)
            lam[lo + idx] = 0.0
        return {"theta": theta, "lam": lam, "mu": mu}

    def switch_indicator(
        self,
        back_stage: ca.SX,
        back_point: ca.SX,
        fwd_stage: ca.SX,
        fwd_point: ca.SX,
    ) -> ca.SX:
        """Per region: ``lambda^B lambda^F + theta^B theta^F`` of [FESD (31)], normalised
        (`pattern_overlap`): zero exactly where the region enters or leaves."""
        return pattern_overlap([back_point, back_stage], [fwd_point, fwd_stage])

    # -- switching (simulation) ----------------------------------------------

    def stage_outputs(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> dict[str, ca.SX]:
        if self._merge is None:
            return {"theta": alg["theta"], "lam": alg["lam"], "mu": alg["mu"]}
        # A union region's multiplier is its smallest basic one.
        lam = [
            ca.mmin(alg["lam"][np.flatnonzero(np.asarray(row))]) for row in np.asarray(self._merge)
        ]
        return {
            "theta": self.filippov_multipliers(x, p, alg),
            "lam": ca.vertcat(*lam),
            "mu": alg["mu"],
        }

    def _guess_side(self, guess: dict[str, np.ndarray]) -> np.ndarray:
        return guess["theta"]

    def _guess_with_side(self, guess: dict[str, np.ndarray], side: np.ndarray) -> dict:
        return {**guess, "theta": side}

    def next_stage_guess(
        self, x: np.ndarray, p: np.ndarray, last: Mapping[str, np.ndarray]
    ) -> dict[str, np.ndarray]:
        """The last weights carried over; the multipliers follow from the state exactly."""
        return {"theta": last["theta"], **self.point_values(x, p)}
