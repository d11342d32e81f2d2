"""Dynamic complementarity reformulations of a Filippov model."""

from fesd.reformulation.base import (
    PointAlgebraics,
    Reformulation,
    StageAlgebraics,
    SwitchOption,
    SwitchPrediction,
    VarSpec,
    predicts_switches,
)
from fesd.reformulation.heaviside import HeavisideReformulation
from fesd.reformulation.registry import (
    REFORMULATIONS,
    ReformulationFactory,
    check_factory,
    reformulation_of,
)
from fesd.reformulation.smoothing import SmoothedReformulation
from fesd.reformulation.stewart import StewartReformulation

__all__ = [
    "REFORMULATIONS",
    "HeavisideReformulation",
    "PointAlgebraics",
    "Reformulation",
    "ReformulationFactory",
    "SmoothedReformulation",
    "StageAlgebraics",
    "StewartReformulation",
    "SwitchOption",
    "SwitchPrediction",
    "VarSpec",
    "check_factory",
    "predicts_switches",
    "reformulation_of",
]
