"""What one IPOPT solve did, read from CasADi's ``stats()`` of its `nlpsol`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["IPOPT_SUCCESS", "function_time", "iterations", "succeeded"]

#: IPOPT's return statuses of a converged solve (the second: to its acceptable tolerances).
IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: CasADi's timers of the NLP functions IPOPT calls (``record_time``).
_FUNCTION_TIMERS = ("nlp_f", "nlp_g", "nlp_grad", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


#: IPOPT settings of the NLPs whose solution is used as it is (branch NLPs, the
#: violation measure): quiet, bounds not relaxed (IPOPT's default relaxes them by
#: 1e-8, more than a branch's exact sides allow), tolerance 1e-10.
EXACT_NLP: dict[str, object] = {
    "print_level": 0,
    "sb": "yes",
    "bound_relax_factor": 0.0,
    "tol": 1e-10,
}


def iterations(stats: Mapping[str, Any]) -> int:
    """IPOPT iterations of one solve from CasADi's ``stats()``.

    CasADi leaves ``iter_count`` unset (arbitrary memory) when IPOPT stops
    before iterating (``Not_Enough_Degrees_Of_Freedom``); its per-iteration
    record is then absent too.
    """
    record = stats.get("iterations")
    if not isinstance(record, Mapping) or not record.get("obj"):
        return 0
    return int(stats.get("iter_count", 0))


def function_time(stats: Mapping[str, Any]) -> float:
    """Seconds in function and derivative evaluations of one solve."""
    times = [
        float(stats[f"t_wall_{name}"]) for name in _FUNCTION_TIMERS if f"t_wall_{name}" in stats
    ]
    return float(sum(times)) if times else math.nan


def succeeded(status: object, *, acceptable: bool = True) -> bool:
    """Whether IPOPT's return ``status`` is a converged solve; ``acceptable=False``: only
    to its own tolerances (``Solve_Succeeded``), not to the acceptable ones."""
    return str(status) in (IPOPT_SUCCESS if acceptable else IPOPT_SUCCESS[:1])
