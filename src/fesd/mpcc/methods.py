"""One entry point for every MPCC method: ``solve(mpcc, method=..., **options)``.

Methods are selected by name from `METHODS`, the single source of the valid
names (used by validation and the command line). Relaxation methods run the
homotopy of `HomotopySolver` with that relaxation; ``"active_set"`` (the
default) runs `ActiveSetSolver`. Every result's ``status`` is ``"solved"``
only when the returned point itself meets the tolerances: constraint
violation ``<= constraint_tol`` and ``max_i min(|G_i|, |H_i|) <= comp_tol``.
"""

from __future__ import annotations

import math
import time
from dataclasses import fields, replace

import numpy as np

from fesd.mpcc.active_set import ActiveSetOptions, ActiveSetSolver
from fesd.mpcc.homotopy import HomotopyOptions, HomotopySolver, MpccResult, PhaseStats
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.relaxations import RELAXATIONS
from fesd.mpcc.sides import BOUND_SHARE, bound_anchors, separable_support, side_floors, side_reach
from fesd.status import Status

__all__ = ["DEFAULT_METHOD", "METHODS", "solve"]

#: Method name -> the option classes it accepts (by field name).
METHODS: dict[str, tuple[type, ...]] = {
    **{name: (HomotopyOptions,) for name in RELAXATIONS},
    "active_set": (HomotopyOptions, ActiveSetOptions),
}
DEFAULT_METHOD = "active_set"
#: Constraint violation below which a relaxation's point counts as feasible.
_CONSTRAINT_TOL = 1e-6


def _split(method: str, options: dict) -> list[dict]:
    classes = METHODS[method]
    names = [{f.name for f in fields(cls)} for cls in classes]
    valid = sorted(set().union(*names) - {"relaxation"})
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown option of method {method!r}; valid options are {valid}"
        )
    return [{k: v for k, v in options.items() if k in n} for n in names]


def solve(
    mpcc: Mpcc,
    method: str = DEFAULT_METHOD,
    *,
    w0: np.ndarray | None = None,
    p: np.ndarray | None = None,
    **options,
) -> MpccResult:
    """Solve ``mpcc`` by ``method`` from ``w0`` (default ``mpcc.w0``) with parameters ``p``.

    Parameters
    ----------
    mpcc : Mpcc
    method : str
        One of `METHODS`: the relaxation homotopies ``"scholtes"``,
        ``"smoothing"``, ``"l1_penalty"``, ``"scholtes_linf"``,
        ``"lin_fukushima"``, ``"scholtes_grouped"``, or ``"active_set"``
        (relaxation until the branch is clear, then branch NLPs and LPECs to
        a B-stationary point).
    **options
        Fields of `HomotopyOptions` (all methods; ``time_limit`` in seconds
        bounds the whole solve) and of `ActiveSetOptions` (``"active_set"``),
        e.g. ``comp_tol=1e-9, time_limit=60``. Unknown names raise
        ``ValueError``; ``relaxation`` is set by ``method`` (for
        ``"active_set"`` it may be given, default ``"scholtes"``).

    Returns
    -------
    MpccResult
        With ``constraint_violation``, ``comp_residual``, ``stationarity``
        and ``n_biactive`` measured at the returned point.
    """
    if not isinstance(mpcc, Mpcc):
        raise ValueError(f"mpcc: expected an Mpcc, got {type(mpcc).__name__}")
    if method not in METHODS:
        raise ValueError(f"method: expected one of {sorted(METHODS)}, got {method!r}")
    t_start = time.perf_counter()
    relaxation = options.pop("relaxation", "scholtes") if method == "active_set" else method
    parts = _split(method, options)
    homotopy = HomotopyOptions(relaxation=relaxation, **parts[0])
    tol = ActiveSetOptions(**parts[1]).constraint_tol if method == "active_set" else None
    bound_tol = BOUND_SHARE * (_CONSTRAINT_TOL if tol is None else tol)
    mpcc = _with_data_pairs_fixed(mpcc, mpcc.p0 if p is None else p, homotopy.comp_tol, bound_tol)

    def remaining() -> float:
        # The time limit bounds the whole call, building the NLPs included.
        return max(homotopy.time_limit - (time.perf_counter() - t_start), 1e-3)

    if method == "active_set":
        solver = ActiveSetSolver(mpcc, ActiveSetOptions(**parts[1]), homotopy)
        return solver.solve(w0, p, time_limit=remaining(), run_limit=homotopy.time_limit)
    solver = HomotopySolver(mpcc, homotopy)
    result = solver.solve(w0, p, time_limit=remaining(), run_limit=homotopy.time_limit)
    return _checked(mpcc, result, homotopy, p)


def _with_data_pairs_fixed(
    mpcc: Mpcc, p: np.ndarray, comp_tol: float, bound_tol: float = 0.0
) -> Mpcc:
    """``mpcc`` with the other side fixed to zero wherever a side cannot come near zero.

    A side of data only is a number at ``p``, and one of data plus a positive
    combination of nonnegative variables is at least its floor (`side_floors`:
    the value at the variables' lower bounds). Where that floor is above
    ``comp_tol``, even with the variables ``bound_tol`` past their bounds (as a
    solved point may be; `side_reach`), the pair holds only with the other
    side zero. A relaxation sees that only once ``sigma`` falls below the
    product (never, for a floor of 1e-9), so fix it up front where the other
    side is a nonnegative combination of variables: through their bounds.
    """
    if mpcc.n_comp == 0:
        return mpcc
    supports = (separable_support(mpcc, mpcc.G), separable_support(mpcc, mpcc.H))
    anchors = (bound_anchors(mpcc, mpcc.G), bound_anchors(mpcc, mpcc.H))
    floors = side_floors(mpcc, anchors, p)
    # (NOSBENCH RFB1S: floor 2.4e-9, zero with the multipliers 1.2e-9 below 0.)
    floors = tuple(f - side_reach(a, bound_tol) for f, a in zip(floors, anchors, strict=True))
    lbw, ubw = mpcc.lbw.copy(), mpcc.ubw.copy()
    changed = False
    pairs = ((floors[0], supports[1], anchors[1]), (floors[1], supports[0], anchors[0]))
    for floor, other, other_anchor in pairs:
        for i in np.flatnonzero(floor > comp_tol):
            if other[i]:
                # The other side vanishes with its variables at their bounds.
                lbw[other[i]] = ubw[other[i]] = other_anchor[i][0]
                changed = True
    if not changed:
        return mpcc
    return replace(mpcc, lbw=lbw, ubw=ubw, w0=np.clip(mpcc.w0, lbw, ubw))


def _checked(
    mpcc: Mpcc, result: MpccResult, options: HomotopyOptions, p: np.ndarray | None
) -> MpccResult:
    """The result with its status and measures taken at the point itself."""
    p = mpcc.p0 if p is None else p
    violation = mpcc.constraint_violation(result.w, p)
    residual = mpcc.complementarity_residual(result.w, p)
    ok = violation <= _CONSTRAINT_TOL and residual <= options.comp_tol
    status = result.status
    message = result.message
    if result.success and not ok:
        status = Status.NOT_CONVERGED
        message = f"{message}; but constraint violation {violation:.1e} > {_CONSTRAINT_TOL:.0e}"
    phase = PhaseStats(
        "homotopy",
        nlps=result.n_nlp,
        ipopt_iterations=result.iterations,
        time=sum(s.cpu_time for s in result.nlp_stats if math.isfinite(s.cpu_time)),
    )
    return replace(
        result,
        status=status,
        message=message,
        comp_residual=residual,
        constraint_violation=violation,
        phases=(phase,),
    )
