"""How an optimal control problem is transcribed: the OCP methods `Fesd`,
`TimeStepping` and `Smoothing`.

A method decides three things of the transcription: whether the step sizes are
free with switch detection (`OcpMethod.uses_fesd`), which `Reformulation` the
model is transcribed with (`OcpMethod.reformulation`) and whether the result
is an MPCC, solved by the relaxation homotopy and finished by a branch NLP
(`OcpMethod.complementarity`), or a smooth NLP solved once per value of a
continuation parameter (`OcpMethod.continuation`). `Ocp(..., method=...)` and
`OcpOptions(method=...)` take an object or its name (`METHODS`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import ClassVar

from fesd._validate import check_positive
from fesd.discretization import ProblemBuilder
from fesd.model import FilippovModel
from fesd.reformulation import (
    Reformulation,
    ReformulationFactory,
    SmoothedReformulation,
    reformulation_of,
)

__all__ = [
    "METHODS",
    "SMOOTHING_SIGMA",
    "Fesd",
    "OcpMethod",
    "Smoothing",
    "TimeStepping",
    "as_method",
]

#: Name of the transcription's parameter that holds the smoothing parameter sigma.
SMOOTHING_SIGMA = "smoothing_sigma"

#: The default continuation of `Smoothing`: three decades down from 0.1.
DEFAULT_SIGMAS = (1e-1, 1e-2, 1e-3)


class OcpMethod:
    """The interface of an OCP method (base of `Fesd`, `TimeStepping`, `Smoothing`).

    Attributes
    ----------
    name : str
        The name that selects it (an entry of `METHODS`).
    uses_fesd : bool
        Free step sizes with switch detection [FESD §3]: the
        ``fesd`` field of the `DiscretizationOptions` it is transcribed with.
    complementarity : bool
        The transcription is an MPCC (solved by the relaxation homotopy and
        finished by a branch NLP; its result has switch times). False: a smooth
        NLP, solved once per value of `continuation`.
    accepts_reformulation : bool
        A user's ``reformulation=`` is transcribed (else the method builds its own).
    """

    name: ClassVar[str]
    uses_fesd: ClassVar[bool]
    complementarity: ClassVar[bool] = True
    accepts_reformulation: ClassVar[bool] = True

    @property
    def continuation(self) -> tuple[float, ...]:
        """The values of the transcription's smoothing parameter, solved in turn
        (each from the last one's solution); empty for an MPCC."""
        return ()

    def reformulation(
        self, model: FilippovModel, factory: ReformulationFactory, builder: ProblemBuilder
    ) -> Reformulation:
        """The reformulation ``model`` is transcribed with (``factory``: the user's or
        the default); a method may add parameters to ``builder``."""
        return reformulation_of(factory, model)


@dataclass(frozen=True)
class Fesd(OcpMethod):
    """Finite elements with switch detection [FESD §5]: every control interval is one
    FESD interval, with free step sizes, cross complementarity and step
    equilibration [FESD §3], so that element boundaries land on the switches.

    The default method (name ``"fesd"``).
    """

    name: ClassVar[str] = "fesd"
    uses_fesd: ClassVar[bool] = True


@dataclass(frozen=True)
class TimeStepping(OcpMethod):
    """Standard time stepping [FESD §5, the baseline of its experiments]: the same
    complementarity formulation on a fixed grid ``h = T / (N n_elements)``,
    without switch detection (order 1 at best, spurious local minima).

    Name ``"time_stepping"``.
    """

    name: ClassVar[str] = "time_stepping"
    uses_fesd: ClassVar[bool] = False


@dataclass(frozen=True)
class Smoothing(OcpMethod):
    """The smoothing baseline (`SmoothedReformulation`): the Filippov weights
    replaced by ``tanh`` smoothings of the step functions [HEAV], an ordinary
    smooth ODE on a fixed grid; the NLP is solved for each ``sigma`` of
    ``sigmas`` in turn, each from the previous solution. For comparison with
    FESD, not as a method.

    Name ``"smoothing"``.

    Parameters
    ----------
    sigmas : sequence of float
        The continuation of the smoothing parameter, in the order solved
        (each > 0; at least one). Default ``(0.1, 0.01, 0.001)``.
    """

    name: ClassVar[str] = "smoothing"
    uses_fesd: ClassVar[bool] = False
    complementarity: ClassVar[bool] = False
    accepts_reformulation: ClassVar[bool] = False

    sigmas: tuple[float, ...] = DEFAULT_SIGMAS

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigmas", _checked_sigmas("sigmas", self.sigmas))

    @property
    def continuation(self) -> tuple[float, ...]:
        """`sigmas`."""
        return self.sigmas

    def reformulation(
        self, model: FilippovModel, factory: ReformulationFactory, builder: ProblemBuilder
    ) -> Reformulation:
        """The `SmoothedReformulation` of ``model`` with sigma a parameter of
        ``builder`` (`SMOOTHING_SIGMA`, first value ``sigmas[0]``), so one NLP
        serves the whole continuation; ``factory`` is not used."""
        sigma = builder.parameters.add(SMOOTHING_SIGMA, 1, self.sigmas[0])
        return SmoothedReformulation(model, sigma)


def _checked_sigmas(name: str, sigmas: object) -> tuple[float, ...]:
    if isinstance(sigmas, (str, bytes)) or not isinstance(sigmas, Iterable):
        raise ValueError(f"{name}: expected a sequence of positive numbers, got {sigmas!r}")
    values = tuple(sigmas)
    if not values:
        raise ValueError(f"{name}: expected positive numbers, got ()")
    return tuple(check_positive(f"{name}[{i}]", s) for i, s in enumerate(values))


#: Method name -> class; the single source of the valid names.
_BY_NAME: dict[str, type[OcpMethod]] = {m.name: m for m in (Fesd, TimeStepping, Smoothing)}

#: ``"fesd"``, ``"time_stepping"`` (standard, fixed h) or ``"smoothing"`` (tanh baseline).
METHODS = tuple(_BY_NAME)


def as_method(method: object, smoothing_sigmas: Sequence[float] | None = None) -> OcpMethod:
    """The `OcpMethod` ``method`` is or names (one of `METHODS`).

    ``smoothing_sigmas`` is the continuation of the name ``"smoothing"``
    (default: `Smoothing`'s); a ``Smoothing`` object carries its own.
    """
    if isinstance(method, OcpMethod):
        return method
    if isinstance(method, str) and method in _BY_NAME:
        if method == Smoothing.name and smoothing_sigmas is not None:
            return Smoothing(sigmas=_checked_sigmas("smoothing_sigmas", smoothing_sigmas))
        return _BY_NAME[method]()
    raise ValueError(
        f"method: expected one of {list(METHODS)} or an OcpMethod (Fesd(), TimeStepping(), "
        f"Smoothing(sigmas=...)), got {method!r}"
    )
