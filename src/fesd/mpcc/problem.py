"""Programs with complementarity constraints (MPCCs): data and NOSBENCH I/O.

min f(w, p)  s.t.  lbw <= w <= ubw,  lbg <= g(w, p) <= ubg,
                   0 <= G(w, p)  ⟂  H(w, p) >= 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

import casadi as ca
import numpy as np

from fesd._validate import as_vector
from fesd.numeric import NumericFunction

_T = TypeVar("_T")

if TYPE_CHECKING:
    from pathlib import Path

__all__ = ["Mpcc", "example_mpcc", "load_nosbench", "save_nosbench"]


def _vector(value: np.ndarray | list | float, n: int, name: str, *, allow_inf: bool) -> np.ndarray:
    # One number stands for all entries; read-only, as the Mpcc is frozen.
    arr = as_vector(value, n, name, broadcast=True, finite=not allow_inf)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Mpcc:
    """An MPCC in CasADi SX form with numeric bounds.

    Parameters
    ----------
    w, p : SX column vectors
        Decision variables and parameters.
    f : SX scalar
        Objective.
    g : SX, with bounds ``lbg <= g <= ubg`` (equalities where equal).
    G, H : SX of equal length
        Complementarity pairs ``0 <= G ⟂ H >= 0``.
    lbw, ubw, w0 : arrays of ``len(w)``; p0 : array of ``len(p)``.
    """

    w: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbg: np.ndarray
    ubg: np.ndarray
    G: ca.SX
    H: ca.SX
    lbw: np.ndarray
    ubw: np.ndarray
    w0: np.ndarray
    p0: np.ndarray
    name: str = "mpcc"
    _functions: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n_w, n_g = int(self.w.numel()), int(self.g.numel())
        set_ = object.__setattr__
        set_(self, "lbw", _vector(self.lbw, n_w, "lbw", allow_inf=True))
        set_(self, "ubw", _vector(self.ubw, n_w, "ubw", allow_inf=True))
        set_(self, "w0", _vector(self.w0, n_w, "w0", allow_inf=False))
        set_(self, "p0", _vector(self.p0, int(self.p.numel()), "p0", allow_inf=False))
        set_(self, "lbg", _vector(self.lbg, n_g, "lbg", allow_inf=True))
        set_(self, "ubg", _vector(self.ubg, n_g, "ubg", allow_inf=True))
        if self.G.numel() != self.H.numel():
            raise ValueError(f"G, H: sizes differ ({self.G.numel()} vs {self.H.numel()})")
        if np.any(self.lbw > self.ubw):
            raise ValueError(f"lbw: exceeds ubw at index {int(np.argmax(self.lbw > self.ubw))}")
        if np.any(self.lbg > self.ubg):
            raise ValueError(f"lbg: exceeds ubg at index {int(np.argmax(self.lbg > self.ubg))}")

    @property
    def n_w(self) -> int:
        return int(self.w.numel())

    @property
    def n_p(self) -> int:
        return int(self.p.numel())

    @property
    def n_comp(self) -> int:
        return int(self.G.numel())

    def cached(self, key: str, build: Callable[[], _T]) -> _T:
        """What ``build()`` returns, built on the first call with ``key`` and kept with
        this MPCC (its functions and structure, asked for by many solvers)."""
        if key not in self._functions:
            self._functions[key] = build()
        return self._functions[key]

    def _function(self, key: str, outputs: list[ca.SX]) -> NumericFunction:
        # Built on first use and cached: evaluation helpers are called every step.
        return self.cached(
            key, lambda: NumericFunction(ca.Function(key, [self.w, self.p], outputs))
        )

    def complementarity_values(self, w: np.ndarray, p: np.ndarray | None = None):
        """``(G(w, p), H(w, p))`` as arrays."""
        G, H = self._function("GH", [self.G, self.H])(w, self.p0 if p is None else p)
        return G, H

    def complementarity_residual(self, w: np.ndarray, p: np.ndarray | None = None) -> float:
        """``max_i min(|G_i|, |H_i|)`` (0 for an MPCC without pairs)."""
        G, H = self.complementarity_values(w, p)
        if G.size == 0:
            return 0.0
        return float(np.max(np.minimum(np.abs(G), np.abs(H))))

    def constraint_values(self, w: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """``g(w, p)`` as an array."""
        return self._function("g", [self.g])(w, self.p0 if p is None else p)[0]

    def constraint_violation(self, w: np.ndarray, p: np.ndarray | None = None) -> float:
        """Largest violation of the bounds on ``w``, ``g``, and of ``G, H >= 0``."""
        w = np.asarray(w, dtype=float).ravel()
        viol = [np.max(np.maximum(self.lbw - w, 0.0), initial=0.0)]
        viol.append(np.max(np.maximum(w - self.ubw, 0.0), initial=0.0))
        g = self.constraint_values(w, p)
        viol.append(np.max(np.maximum(self.lbg - g, 0.0), initial=0.0))
        viol.append(np.max(np.maximum(g - self.ubg, 0.0), initial=0.0))
        G, H = self.complementarity_values(w, p)
        viol.append(np.max(np.maximum(-G, 0.0), initial=0.0))
        viol.append(np.max(np.maximum(-H, 0.0), initial=0.0))
        return float(max(viol))

    def objective_value(self, w: np.ndarray, p: np.ndarray | None = None) -> float:
        return float(self._function("f", [self.f])(w, self.p0 if p is None else p)[0][0])


def load_nosbench(path: str | Path) -> Mpcc:
    """Read one NOSBENCH problem (``.json`` or ``.json.gz``) as an `Mpcc`.

    Uses ``augmented_objective_fun`` as the objective, as the suite prescribes.
    """
    # On first use: `import fesd` need not load them.
    import gzip
    import json
    from pathlib import Path

    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        data = json.load(fh)
    w = ca.SX.deserialize(data["w"])
    p = ca.SX.deserialize(data["p"])

    def call(key: str) -> ca.SX:
        return ca.Function.deserialize(data[key])(w, p)

    name = path.name.removesuffix(".gz").removesuffix(".json")
    return Mpcc(
        w=w,
        p=p,
        f=call("augmented_objective_fun"),
        g=call("g_fun"),
        lbg=np.asarray(data["lbg"], dtype=float),
        ubg=np.asarray(data["ubg"], dtype=float),
        G=call("G_fun"),
        H=call("H_fun"),
        lbw=np.asarray(data["lbw"], dtype=float),
        ubw=np.asarray(data["ubw"], dtype=float),
        w0=np.asarray(data["w0"], dtype=float),
        p0=np.asarray(data["p0"], dtype=float),
        name=name,
    )


def save_nosbench(mpcc: Mpcc, path: str | Path) -> Path:
    """Write ``mpcc`` as a NOSBENCH problem that `load_nosbench` reads back.

    Parameters
    ----------
    mpcc : Mpcc
        The problem; its ``f`` is written as both ``augmented_objective_fun``
        and ``objective_fun`` (an `Mpcc` has no separate penalty terms).
    path : str or Path
        ``.json`` or ``.json.gz`` (gzip-compressed, as the suite ships).

    Returns
    -------
    Path
        ``path``. The problem's name on loading is the file name without
        its suffixes.

    Raises
    ------
    ValueError
        If ``mpcc`` is not an `Mpcc` or ``path`` does not end in ``.json``
        or ``.json.gz``.
    """
    import gzip
    import json
    from pathlib import Path

    if not isinstance(mpcc, Mpcc):
        raise ValueError(f"mpcc: expected an Mpcc, got {type(mpcc).__name__}")
    path = Path(path)
    if not path.name.endswith((".json", ".json.gz")):
        raise ValueError(f"path: expected a file name ending in .json or .json.gz, got '{path}'")
    w, p = mpcc.w, mpcc.p

    def fun(name: str, expr: ca.SX) -> str:
        return ca.Function(name, [w, p], [expr]).serialize()

    data = {
        "w": w.serialize(),
        "w0": mpcc.w0.tolist(),
        "lbw": mpcc.lbw.tolist(),
        "ubw": mpcc.ubw.tolist(),
        "p": p.serialize(),
        "p0": mpcc.p0.tolist(),
        "g_fun": fun("g_fun", mpcc.g),
        "lbg": mpcc.lbg.tolist(),
        "ubg": mpcc.ubg.tolist(),
        "G_fun": fun("G_fun", mpcc.G),
        "H_fun": fun("H_fun", mpcc.H),
        "augmented_objective_fun": fun("augmented_objective_fun", mpcc.f),
        "objective_fun": fun("objective_fun", mpcc.f),
    }
    opener = gzip.open if path.suffix == ".gz" else open
    # Infinite bounds as JSON's usual extension ``Infinity``, as the suite's files have.
    with opener(path, "wt") as fh:
        json.dump(data, fh)
    return path


def example_mpcc() -> Mpcc:
    """A small MPCC with known solutions, to try `fesd.mpcc.solve` and ``fesd mpcc --example``.

    ::

        min (x - 1)^2 + (y - a)^2  s.t.  x + y <= 3,  0 <= x  ⟂  y >= 0,  0 <= x, y <= 10,

    with the parameter ``a = 2`` (``p0``), from ``w0 = (0.5, 0.5)``. On the
    branch ``x = 0`` the minimum is ``(0, 2)``, ``f = 1``, the global one;
    on ``y = 0`` it is ``(1, 0)``, ``f = 4``. Both are S-stationary, with no
    biactive pair. Every method of `fesd.mpcc.METHODS` finds ``(0, 2)``.
    `save_nosbench` writes it in the format ``fesd mpcc FILE`` reads.
    """
    w = ca.SX.sym("w", 2)
    a = ca.SX.sym("a")
    x, y = w[0], w[1]
    return Mpcc(
        w=w,
        p=a,
        f=(x - 1) ** 2 + (y - a) ** 2,
        g=x + y,
        lbg=np.array([-np.inf]),
        ubg=np.array([3.0]),
        G=x,
        H=y,
        lbw=np.zeros(2),
        ubw=np.full(2, 10.0),
        w0=np.array([0.5, 0.5]),
        p0=np.array([2.0]),
        name="example",
    )
