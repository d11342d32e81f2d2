"""Dynamic complementarity reformulations of a Filippov model."""

from fesd.reformulation.base import PointAlgebraics, Reformulation, StageAlgebraics
from fesd.reformulation.smoothing import SmoothedReformulation
from fesd.reformulation.stewart import StewartReformulation

__all__ = [
    "PointAlgebraics",
    "Reformulation",
    "SmoothedReformulation",
    "StageAlgebraics",
    "StewartReformulation",
]
