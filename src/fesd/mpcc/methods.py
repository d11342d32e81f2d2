"""One entry point for every MPCC method: ``solve(mpcc, method=..., **options)``.

Methods are selected by name from `METHODS`, the single source of the valid
names (used by validation and the command line), or given as a solver class
or instance (`MpccSolver`: the built-in two, or one of the user's).
Relaxation methods run the homotopy of `HomotopySolver` with that
relaxation; ``"active_set"`` (the default) runs `ActiveSetSolver`. Every
result's ``status`` is ``"solved"`` only when the returned point itself meets
the tolerances: constraint violation ``<= constraint_tol`` and
``max_i min(|G_i|, |H_i|) <= comp_tol``.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Protocol

import numpy as np

from fesd._validate import split_options
from fesd.mpcc.active_set import ActiveSetOptions, ActiveSetSolver
from fesd.mpcc.homotopy import (
    HomotopyOptions,
    HomotopySolver,
    MpccResult,
    PhaseStats,
    homotopy_phase,
)
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.relaxations import RELAXATIONS
from fesd.mpcc.sides import BOUND_SHARE, bound_anchors, separable_support, side_floors, side_reach
from fesd.status import Status

__all__ = ["DEFAULT_METHOD", "METHODS", "MpccSolver", "solve"]

#: Method name -> the option classes it accepts (by field name).
METHODS: dict[str, tuple[type, ...]] = {
    **{name: (HomotopyOptions,) for name in RELAXATIONS},
    "active_set": (HomotopyOptions, ActiveSetOptions),
}
DEFAULT_METHOD = "active_set"
#: Constraint violation below which a relaxation's point counts as feasible.
_CONSTRAINT_TOL = 1e-6


class MpccSolver(Protocol):
    """What `solve` takes as a method besides a name: a solver of one `Mpcc`.

    A class is built as ``cls(mpcc, **options)``; an instance (built for
    that ``mpcc``) is used as it is. `HomotopySolver` and `ActiveSetSolver`
    are such classes (built by `solve` from the options as their names are).
    """

    mpcc: Mpcc

    def solve(self, w0: np.ndarray | None = None, p: np.ndarray | None = None) -> MpccResult:
        """Solve from ``w0`` (default ``mpcc.w0``) with the parameters ``p`` (``mpcc.p0``)."""
        ...


def solve(
    mpcc: Mpcc,
    method: str | type | MpccSolver = DEFAULT_METHOD,
    *,
    w0: np.ndarray | None = None,
    p: np.ndarray | None = None,
    **options: object,
) -> MpccResult:
    """Solve ``mpcc`` by ``method`` from ``w0`` (default ``mpcc.w0``) with parameters ``p``.

    Parameters
    ----------
    mpcc : Mpcc
    method : str, solver class or solver instance
        One of `METHODS`: the relaxation homotopies ``"scholtes"``,
        ``"smoothing"``, ``"l1_penalty"``, ``"scholtes_linf"``,
        ``"lin_fukushima"``, ``"scholtes_grouped"``, or ``"active_set"``
        (relaxation until the branch is clear, then branch NLPs and LPECs to
        a B-stationary point). Or a solver (`MpccSolver`): `HomotopySolver`
        (the relaxation named by the ``relaxation`` option, default
        ``"scholtes"``) and `ActiveSetSolver` as their names; any other class
        ``cls`` is built as ``cls(mpcc, **options)`` and its ``solve(w0, p)``
        called; an instance (its ``mpcc`` this one, no options) is solved with.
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
        and ``n_biactive`` measured at the returned point; ``status`` is
        ``"solved"`` only where that point meets the tolerances (for a
        solver of the user's: violation <= 1e-6 and the residual <= the
        default ``comp_tol``, or the solver instance's ``comp_tol`` attribute).
    """
    if not isinstance(mpcc, Mpcc):
        raise ValueError(f"mpcc: expected an Mpcc, got {type(mpcc).__name__}")
    if isinstance(method, str):
        return _by_name(mpcc, method, w0, p, dict(options))
    if method is ActiveSetSolver:
        return _by_name(mpcc, "active_set", w0, p, dict(options))
    if method is HomotopySolver:
        rest = dict(options)
        relaxation = rest.pop("relaxation", "scholtes")
        if not isinstance(relaxation, str) or relaxation not in RELAXATIONS:
            raise ValueError(
                f"relaxation: expected one of {sorted(RELAXATIONS)}, got {relaxation!r}"
            )
        return _by_name(mpcc, relaxation, w0, p, rest)
    return _by_solver(mpcc, method, w0, p, options)


def _by_solver(
    mpcc: Mpcc,
    method: type | MpccSolver,
    w0: np.ndarray | None,
    p: np.ndarray | None,
    options: dict[str, object],
) -> MpccResult:
    """`solve` by a solver class (built here) or instance of the caller's."""
    if isinstance(method, type):
        solver = method(mpcc, **options)
    else:
        if not callable(getattr(method, "solve", None)):
            raise ValueError(
                f"method: expected one of {sorted(METHODS)}, a solver class or a solver "
                f"with a solve method, got {method!r}"
            )
        if options:
            raise ValueError(
                f"{next(iter(options))}: options go to a solver class, not to a solver "
                "instance (built with its options already)"
            )
        if getattr(method, "mpcc", mpcc) is not mpcc:
            raise ValueError("method: the solver instance was built for another Mpcc")
        solver = method
    if isinstance(solver, ActiveSetSolver):
        return solver.solve(w0, p, time_limit=solver.homotopy_options.time_limit)
    result = solver.solve(w0, p)
    if not isinstance(result, MpccResult):
        raise ValueError(
            f"method: {type(solver).__name__}.solve returned a {type(result).__name__}, "
            "expected an MpccResult"
        )
    if isinstance(solver, HomotopySolver):
        return _checked(mpcc, result, solver.options.comp_tol, p)
    comp_tol = float(getattr(solver, "comp_tol", HomotopyOptions.comp_tol))
    return _checked(mpcc, result, comp_tol, p, phases=result.phases)


def _by_name(
    mpcc: Mpcc,
    method: str,
    w0: np.ndarray | None,
    p: np.ndarray | None,
    options: dict[str, object],
) -> MpccResult:
    """`solve` by a method name of `METHODS`."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {sorted(METHODS)}, got {method!r}")
    t_start = time.perf_counter()
    relaxation = options.pop("relaxation", "scholtes") if method == "active_set" else method
    parts = split_options(
        options, *METHODS[method], exclude=("relaxation",), context=f" of method {method!r}"
    )
    homotopy = HomotopyOptions(relaxation=relaxation, **parts[0])  # type: ignore[arg-type]
    tol = ActiveSetOptions(**parts[1]).constraint_tol if method == "active_set" else None
    bound_tol = BOUND_SHARE * (_CONSTRAINT_TOL if tol is None else tol)
    mpcc = _with_data_pairs_fixed(mpcc, mpcc.p0 if p is None else p, homotopy.comp_tol, bound_tol)

    def remaining() -> float:
        # The time limit bounds the whole call, building the NLPs included.
        return max(homotopy.time_limit - (time.perf_counter() - t_start), 1e-3)

    if method == "active_set":
        solver = ActiveSetSolver(mpcc, ActiveSetOptions(**parts[1]), homotopy)
        return solver.solve(w0, p, time_limit=remaining(), run_limit=homotopy.time_limit)
    homotopy_solver = HomotopySolver(mpcc, homotopy)
    result = homotopy_solver.solve(w0, p, time_limit=remaining(), run_limit=homotopy.time_limit)
    return _checked(mpcc, result, homotopy.comp_tol, p)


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
            support, anchor = other[i], other_anchor[i]
            if support and anchor is not None:
                # The other side vanishes with its variables at their bounds.
                lbw[support] = ubw[support] = anchor[0]
                changed = True
    if not changed:
        return mpcc
    return replace(mpcc, lbw=lbw, ubw=ubw, w0=np.clip(mpcc.w0, lbw, ubw))


def _checked(
    mpcc: Mpcc,
    result: MpccResult,
    comp_tol: float,
    p: np.ndarray | None,
    phases: tuple[PhaseStats, ...] | None = None,
) -> MpccResult:
    """The result with its status and measures taken at the point itself; ``phases``
    (default: the homotopy's, from its NLPs)."""
    p = mpcc.p0 if p is None else p
    violation = mpcc.constraint_violation(result.w, p)
    residual = mpcc.complementarity_residual(result.w, p)
    ok = violation <= _CONSTRAINT_TOL and residual <= comp_tol
    status = result.status
    message = result.message
    if result.success and not ok:
        status = Status.NOT_CONVERGED
        message = f"{message}; but constraint violation {violation:.1e} > {_CONSTRAINT_TOL:.0e}"
    return replace(
        result,
        status=status,
        message=message,
        comp_residual=residual,
        constraint_violation=violation,
        phases=(homotopy_phase(result.nlp_stats),) if phases is None else phases,
    )
