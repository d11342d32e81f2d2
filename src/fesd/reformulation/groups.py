"""Complementarity sides made of groups: what Stewart's and the Heaviside reformulation share.

Both reformulations have sides whose entries come in groups, one group per
subsystem (Stewart: the regions of a subsystem) or per switching function
(Heaviside: ``alpha_j`` and ``1 - alpha_j``). Within a group, the *active*
entries are those whose stage side is positive; exactly one active entry
is a region, several are a sliding mode. Switch prediction, the exit
condition and the pure-exit test only need that structure, so they are
written once here.
"""

from __future__ import annotations

from abc import abstractmethod

import casadi as ca
import numpy as np

from fesd.reformulation.base import Reformulation, SwitchOption, SwitchPrediction

__all__ = ["GroupedSides", "pattern_overlap"]

# Keeps the 0/1 indicators of the exit condition defined where both of their
# terms vanish (degenerate points); far below any multiplier FESD resolves.
_TINY = 1e-30


def pattern_overlap(back: list[ca.SX], fwd: list[ca.SX]) -> ca.SX:
    """``sum_k b_k f_k / ((sum_k b_k) (sum_k f_k))``, elementwise, of nonnegative components.

    ``back`` and ``fwd`` are the components of a sign pattern on either side
    of an element boundary (say, sums of the two sides of one entry). The
    overlap is in ``[0, 1]``: 1 where both patterns have the same single
    nonzero component, 0 exactly where they share none (a switch). Unlike
    the raw products of [FESD (31)] it does not scale with the magnitude of
    the multipliers, so the product over many entries stays of order one away
    from switches instead of underflowing.
    """
    # Plain sums from the first term: works for SX and for NumPy arrays alike.
    dot, total_back, total_fwd = back[0] * fwd[0], back[0], fwd[0]
    for b, f in zip(back[1:], fwd[1:], strict=True):
        dot, total_back, total_fwd = dot + b * f, total_back + b, total_fwd + f
    return dot / (total_back * total_fwd + _TINY)


class GroupedSides(Reformulation, SwitchPrediction):
    """A reformulation whose side entries fall into contiguous groups.

    Subclasses set ``_offsets``: the first entry of every group and, last,
    the number of entries (``[0, n_1, n_1 + n_2, ...]``).
    """

    _offsets: np.ndarray

    def _groups(self) -> list[slice]:
        o = self._offsets
        return [slice(int(o[k]), int(o[k + 1])) for k in range(len(o) - 1)]

    def _split(self, v: ca.SX) -> list[ca.SX]:
        return [v[sl] for sl in self._groups()]

    def active_sets(self, side: np.ndarray, threshold: float) -> list[frozenset[int]]:
        """Active entries per group: stage side above ``threshold``."""
        side = np.asarray(side)
        return [frozenset(np.flatnonzero(side[sl] > threshold).tolist()) for sl in self._groups()]

    def switch_options(
        self,
        active: list[frozenset[int]],
        side_min: np.ndarray,
        point_min: np.ndarray,
        tol: float,
    ) -> list[SwitchOption]:
        """Entries whose point side went negative want to enter (alone, or joining
        the active ones: a sliding mode), entries whose stage side went negative
        want to leave (if any entry of the group stays)."""
        out = []
        for k, (sl, entries) in enumerate(zip(self._groups(), active, strict=True)):
            in_k = np.zeros(side_min.size, dtype=bool)
            in_k[sl] = True
            entering = frozenset(np.flatnonzero(point_min[sl] < -tol).tolist()) - entries
            leaving = frozenset(np.flatnonzero(side_min[sl] < -tol).tolist()) & entries
            sets: list[frozenset[int]] = []
            if entering:
                sets += [entering, entries | entering]
            if leaving and entries - leaving:
                sets.append(entries - leaving)
            if sets:
                out.append(
                    SwitchOption(
                        k, tuple(sets), in_k & (point_min < -tol), in_k & (side_min < -tol)
                    )
                )
        return out

    def exit_indicator(
        self, back_stage: ca.SX, back_point: ca.SX, fwd_stage: ca.SX, fwd_point: ca.SX
    ) -> ca.SX:
        # With exact complementarity each factor is exactly 0 or 1, so the
        # condition xi * side = 0 reads side = 0 at a pure exit whatever the
        # scale of the multipliers (they grow only quadratically after a
        # tangential exit, and a raw product would be tiny).
        # inactive_i: entry i inactive after the boundary.
        # not_entering_i: nu_i = stage^-_i + point^+_i vanishes exactly when i
        # enters; the denominator adds stage^+_i point^-_i, which is zero
        # unless it does.
        parts = []
        for back_st, back_pt, fwd_st, fwd_pt in zip(
            self._split(back_stage),
            self._split(back_point),
            self._split(fwd_stage),
            self._split(fwd_point),
            strict=True,
        ):
            inactive = fwd_pt / (fwd_pt + fwd_st + _TINY)
            nu = back_st + fwd_pt
            not_entering = nu / (nu + fwd_st * back_pt + _TINY)
            nothing_enters = not_entering[0]
            for i in range(1, int(nu.numel())):
                nothing_enters = nothing_enters * not_entering[i]
            parts.append(inactive * nothing_enters)
        return ca.vertcat(*parts)

    def pure_exits(self, before: frozenset[int], after: frozenset[int]) -> frozenset[int]:
        out: set[int] = set()
        for sl in self._groups():
            group = set(range(sl.start, sl.stop))
            b, a = before & group, after & group
            if a and a < b:
                out |= b - a
        return frozenset(out)

    def switch_guess(
        self,
        x: np.ndarray,
        p: np.ndarray,
        sets: list[frozenset[int]],
        active: list[frozenset[int]],
        side_before: np.ndarray,
        inactive_floor: float,
    ) -> dict[str, np.ndarray]:
        """`stage_guess` with ``sets`` active; the groups that keep their active set
        take the stage side the previous step ended with, rescaled to the group's
        total (a sliding mode's weights are far from an even spread, and Newton
        needs them close)."""
        guess = self.stage_guess(x, p, sets, inactive_floor=inactive_floor)
        if not np.any(side_before):
            return guess
        side = self._guess_side(guess)
        out = side.copy()
        for sl, new, old in zip(self._groups(), sets, active, strict=True):
            carried = np.maximum(side_before[sl], 0.0)
            if new == old and carried.sum() > 0:
                out[sl] = carried / carried.sum() * side[sl].sum()
        return self._guess_with_side(guess, out)

    @abstractmethod
    def _guess_side(self, guess: dict[str, np.ndarray]) -> np.ndarray:
        """The stage side of a `stage_guess`."""

    @abstractmethod
    def _guess_with_side(self, guess: dict[str, np.ndarray], side: np.ndarray) -> dict:
        """``guess`` with the blocks that make up the stage side set from ``side``."""
