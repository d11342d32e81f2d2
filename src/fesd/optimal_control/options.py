"""Options of an optimal control problem: its transcription (`OcpOptions`), a free
final time (`FreeTime`) and the homotopy it is solved by without ``solver=``."""

from __future__ import annotations

import math
from dataclasses import dataclass

from fesd._validate import (
    check_bool,
    check_number,
)
from fesd.mpcc import HomotopyOptions
from fesd.optimal_control.methods import METHODS, Fesd, OcpMethod, Smoothing, as_method

__all__ = ["METHODS", "OCP_IPOPT", "FreeTime", "OcpOptions", "default_solver"]


# Adaptive barrier updates and a moderate warm start (primal and dual) of
# each homotopy step: on the degenerate relaxed NLPs of optimal control these
# took the fewest IPOPT iterations of the settings tried (Stewart–Anitescu
# and sliding-mode problems; the homotopy's defaults are tuned for the tiny
# simulation steps).
# The homotopy's NLPs only have to lead to the right branch; the branch NLP
# (tolerance _BRANCH_TOL) gives the returned solution.
_OCP_NLP_TOL = 1e-6
# A branch solve finishes the homotopy once its residual is below polish_below,
# so long steps in sigma pay: 0.01 took 20-35% fewer IPOPT iterations than 0.1 on
# both sliding-mode grids and the Stewart–Anitescu guesses, with the same optima.
_OCP_KAPPA = 0.01
OCP_IPOPT = {
    "mu_strategy": "adaptive",
    "mu_oracle": "quality-function",
    "mu_init": 1e-2,
    "warm_start_bound_push": 1e-3,
    "warm_start_bound_frac": 1e-3,
    "warm_start_slack_bound_push": 1e-3,
    "warm_start_slack_bound_frac": 1e-3,
    "warm_start_mult_bound_push": 1e-3,
}


def default_solver() -> HomotopyOptions:
    """The homotopy options `Ocp.solve` uses without ``solver=``.

    Scholtes from ``sigma = 1`` with ``kappa = 0.01``, IPOPT's adaptive
    barrier strategy and a moderate warm start, each relaxed NLP to
    ``nlp_tol = 1e-6``; the branch NLP that finishes the solve is solved to
    1e-10.
    """
    return HomotopyOptions(ipopt_options=dict(OCP_IPOPT), nlp_tol=_OCP_NLP_TOL, kappa=_OCP_KAPPA)


@dataclass(frozen=True)
class FreeTime:
    """A free final time ``lb <= T <= ub`` (time-optimal problems), initial guess ``guess``."""

    guess: float
    lb: float = 0.0
    ub: float = math.inf

    def __post_init__(self) -> None:
        for name in ("guess", "lb", "ub"):
            check_number(f"t_final.{name}", getattr(self, name), finite=False)
        if not (0.0 <= self.lb <= self.guess <= self.ub) or not math.isfinite(self.guess):
            raise ValueError(
                "t_final: expected 0 <= lb <= guess <= ub with a finite guess, "
                f"got lb={self.lb}, guess={self.guess}, ub={self.ub}"
            )


@dataclass(frozen=True)
class OcpOptions:
    """Options of the optimal control transcription.

    Parameters
    ----------
    method : OcpMethod or str
        The transcription: `Fesd()` (default), `TimeStepping()` or
        `Smoothing(sigmas=...)`, or one of their names `METHODS` (stored as
        the object).
    smoothing_sigmas : sequence of float, optional
        The continuation of the smoothing parameter for the name
        ``method="smoothing"`` (default: `Smoothing`'s); only with that
        method. Stored in the method (``method.sigmas``), this field then reads
        None.
    polish : bool
        Finish the homotopy by the branch NLP of its active set (exact
        complementarity and exact step equilibration).
    polish_below : float
        Try the branch NLP as soon as the complementarity residual of a
        homotopy step is below this (and once more at the end).
    constraints_everywhere : bool
        Impose path constraints at every RK stage value, not only at the
        control interval boundaries.
    """

    # A name is accepted too, and stored as its object (__post_init__).
    method: OcpMethod = Fesd()
    smoothing_sigmas: tuple[float, ...] | None = None
    polish: bool = True
    polish_below: float = 1e-2
    constraints_everywhere: bool = False

    def __post_init__(self) -> None:
        method = as_method(self.method, self.smoothing_sigmas)
        if self.smoothing_sigmas is not None:
            if not isinstance(method, Smoothing):
                raise ValueError(
                    f"smoothing_sigmas: only with method 'smoothing', got method {method.name!r}"
                )
            given = as_method(Smoothing.name, self.smoothing_sigmas).continuation
            if isinstance(self.method, Smoothing) and method.sigmas != given:
                raise ValueError(
                    f"smoothing_sigmas: {self.smoothing_sigmas!r} differs from the method's "
                    f"sigmas {method.sigmas!r}; give the schedule once, in Smoothing(sigmas=...)"
                )
        object.__setattr__(self, "method", method)
        object.__setattr__(self, "smoothing_sigmas", None)
        check_number("polish_below", self.polish_below, low=0.0, finite=False)
        for name in ("polish", "constraints_everywhere"):
            check_bool(name, getattr(self, name))
