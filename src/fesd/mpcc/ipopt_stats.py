"""What one IPOPT solve did, read from CasADi's ``stats()`` of its `nlpsol`."""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["function_time", "iterations"]

#: CasADi's timers of the NLP functions IPOPT calls (``record_time``).
_FUNCTION_TIMERS = ("nlp_f", "nlp_g", "nlp_grad", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


def iterations(stats: Mapping[str, object]) -> int:
    """IPOPT iterations of one solve from CasADi's ``stats()``.

    CasADi leaves ``iter_count`` unset (arbitrary memory) when IPOPT stops
    before iterating (``Not_Enough_Degrees_Of_Freedom``); its per-iteration
    record is then absent too.
    """
    record = stats.get("iterations")
    if not isinstance(record, Mapping) or not record.get("obj"):
        return 0
    return int(stats.get("iter_count", 0))


def function_time(stats: Mapping[str, object]) -> float:
    """Seconds in function and derivative evaluations of one solve."""
    times = [
        float(stats[f"t_wall_{name}"]) for name in _FUNCTION_TIMERS if f"t_wall_{name}" in stats
    ]
    return float(sum(times)) if times else math.nan
