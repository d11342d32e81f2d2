"""Butcher tableaus for Runge--Kutta methods.

A Runge--Kutta method with ``n_s`` stages applied to ``y' = f(t, y)`` reads

.. math::

    K_i = f\\Big(t_n + c_i h,\\; y_n + h \\sum_j a_{ij} K_j\\Big), \\qquad
    y_{n+1} = y_n + h \\sum_i b_i K_i,

and is fully described by its Butcher tableau ``(A, b, c)``.

The implicit families (Gauss--Legendre, Radau IIA, Lobatto IIIA, Lobatto IIIC) are
*computed* from their nodes rather than typed in, so that any number of stages is
available and the coefficients are accurate to double precision. Only the three tiny
explicit methods are typed in.

References
----------
.. [HW2] E. Hairer and G. Wanner, *Solving Ordinary Differential Equations II: Stiff and
   Differential-Algebraic Problems*, 2nd ed., Springer, 1996, Sec. IV.5.
.. [HNW1] E. Hairer, S. P. Norsett and G. Wanner, *Solving Ordinary Differential
   Equations I: Nonstiff Problems*, 2nd ed., Springer, 1993, Sec. II.1 and II.7.

Examples
--------
>>> from fesd.rk import tableau
>>> tab = tableau("radau_iia", 2)
>>> tab.order, tab.is_stiffly_accurate, tab.c_end_is_one
(3, True, True)
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fesd._validate import check_int

if TYPE_CHECKING:
    from numpy.polynomial import legendre as npleg

__all__ = [
    "SCHEMES",
    "ButcherTableau",
    "explicit_euler",
    "gauss_legendre",
    "heun",
    "lobatto_iiia",
    "lobatto_iiic",
    "radau_iia",
    "rk4",
    "tableau",
]

# Tolerance used by the structural properties. Coefficients are O(1), so 1e-14 is a
# few ulps above double precision round-off of the node/weight computations.
_PROPERTY_TOL = 1e-14


@dataclass(frozen=True, eq=False)
class ButcherTableau:
    """Immutable Butcher tableau ``(A, b, c)`` of a Runge--Kutta method.

    Parameters
    ----------
    name : str
        Human-readable name, e.g. ``"radau_iia(3)"``.
    A : numpy.ndarray
        Runge--Kutta matrix, shape ``(n_s, n_s)``.
    b : numpy.ndarray
        Quadrature weights, shape ``(n_s,)``.
    c : numpy.ndarray
        Stage nodes, shape ``(n_s,)``.
    order : int
        Classical (nonstiff) order of convergence of the method.

    Notes
    -----
    The arrays are copied to ``float64`` and made read-only, so a tableau can be shared
    (and cached) safely. Equality is identity (``eq=False``): element-wise comparison of
    arrays has no single truth value, and the cached constructors return the same
    object for the same arguments anyway.

    Raises
    ------
    ValueError
        If a field has the wrong shape, contains non-finite values, or ``order < 1``.
    """

    name: str
    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    order: int

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty str, got {self.name!r}")
        # Copy so that later mutation of the caller's arrays cannot leak in.
        arrays = {}
        for field in ("A", "b", "c"):
            try:
                arr = np.array(getattr(self, field), dtype=np.float64, copy=True)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{field} must be convertible to a float array") from exc
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{field} must contain only finite values")
            arrays[field] = arr
        A, b, c = arrays["A"], arrays["b"], arrays["c"]
        if b.ndim != 1 or b.size < 1:
            raise ValueError(f"b must be a non-empty 1-D array, got shape {b.shape}")
        n_s = b.size
        if A.shape != (n_s, n_s):
            raise ValueError(f"A must have shape ({n_s}, {n_s}) to match b, got {A.shape}")
        if c.shape != (n_s,):
            raise ValueError(f"c must have shape ({n_s},) to match b, got {c.shape}")
        check_int("order", self.order, 1)
        for field, arr in arrays.items():
            arr.setflags(write=False)
            # Frozen dataclass: bypass __setattr__ once, during construction only.
            object.__setattr__(self, field, arr)
        object.__setattr__(self, "order", int(self.order))

    @property
    def n_stages(self) -> int:
        """Number of stages ``n_s``."""
        return int(self.b.size)

    @property
    def is_explicit(self) -> bool:
        """Whether ``A`` is strictly lower triangular (stages computable one by one)."""
        return bool(np.all(np.triu(self.A) == 0.0))

    @property
    def is_stiffly_accurate(self) -> bool:
        """Whether the last row of ``A`` equals ``b`` (to 1e-14 relative).

        Then ``y_{n+1}`` equals the last stage value, which matters for stiff problems
        and DAEs [HW2]_ (Sec. IV.6).
        """
        scale = max(1.0, float(np.max(np.abs(self.b))))
        return bool(np.all(np.abs(self.A[-1] - self.b) <= _PROPERTY_TOL * scale))

    @property
    def c_end_is_one(self) -> bool:
        """Whether the last node is the right end point, ``c[-1] == 1`` (within 1e-14)."""
        return bool(abs(float(self.c[-1]) - 1.0) <= _PROPERTY_TOL)

    @property
    def is_collocation(self) -> bool:
        """Whether the method is a collocation method (to 1e-12).

        That is, the nodes are distinct and the simplifying assumption
        ``C(s)`` holds, ``sum_j a_ij c_j^(k-1) = c_i^k / k`` for ``k = 1..s``
        [HW2]_ (Sec. IV.5). Then the stage values and both end values of an
        element lie on one polynomial of degree ``n_s`` (the collocation
        polynomial), which is the method's continuous solution in the element:
        Gauss--Legendre, Radau IIA, Lobatto IIIA and explicit Euler (``c = 0``)
        are collocation methods; Lobatto IIIC (only ``C(s - 1)``), Heun and RK4
        are not.
        """
        if np.unique(self.c).size != self.n_stages:
            return False
        k = np.arange(1, self.n_stages + 1)
        lhs = self.A @ self.c[:, None] ** (k - 1)[None, :]
        rhs = self.c[:, None] ** k[None, :] / k[None, :]
        # Looser than _PROPERTY_TOL: the powers c^k add rounding for many stages.
        return bool(np.all(np.abs(lhs - rhs) <= 1e-12))

    @property
    def end_weights(self) -> np.ndarray:
        """Weights ``w`` with ``z(1) = sum_i w_i z_i`` for stage values ``z_i``, shape ``(n_s,)``.

        The right end value of a quantity known at the stages: the last stage
        itself when ``c[-1] == 1``, else the interpolating polynomial through
        the stage nodes evaluated at 1 (Gauss--Legendre). Used for the Filippov
        weights at an element's right end.
        """
        if self.c_end_is_one:
            return np.eye(self.n_stages)[-1]
        if np.unique(self.c).size != self.n_stages:
            raise ValueError(f"{self.name}: stage nodes must be distinct to interpolate")
        return _lagrange_matrix(self.c, np.ones(1))[0]

    @property
    def start_slope_weights(self) -> np.ndarray:
        """Weights ``d`` with ``z'(0) = sum_i d_i z_i`` (per unit ``tau``), shape ``(n_s + 1,)``.

        ``z_0`` is the value at the element's left end, ``z_1..z_ns`` the stage
        values; the slope is that of their interpolating polynomial through
        the distinct nodes (a node that repeats, like ``c[0] == 0`` or RK4's
        two 1/2, is used at its first occurrence). Used to see where a
        multiplier heads after a boundary.
        """
        # Values at 0 and every distinct node (a repeated node, as in RK4, is
        # used once; the left end value too where the first stage sits there).
        points = np.concatenate([[0.0], self.c])
        _, first = np.unique(np.round(points / _PROPERTY_TOL) * _PROPERTY_TOL, return_index=True)
        used = np.sort(first)
        nodes = points[used]
        # l_j'(0) from the product formula of the Lagrange basis.
        n = nodes.size
        d = np.zeros(points.size)
        for j in range(n):
            others = [m for m in range(n) if m != j]
            denom = np.prod([nodes[j] - nodes[m] for m in others])
            total = 0.0
            for k in others:
                total += np.prod([0.0 - nodes[m] for m in others if m != k])
            d[used[j]] = total / denom
        return d

    def __repr__(self) -> str:
        return f"ButcherTableau(name={self.name!r}, n_stages={self.n_stages}, order={self.order})"


# ---------------------------------------------------------------------------
# Helpers: nodes and Lagrange integrals
# ---------------------------------------------------------------------------


def _check_n_s(n_s: object, family: str, minimum: int, argname: str = "n_s") -> int:
    """Validate a stage count and return it as a plain ``int``."""
    return check_int(argname, n_s, minimum, context=f" for {family}")


def _polished_roots(series: npleg.Legendre, n_newton: int = 2) -> np.ndarray:
    """Real roots on [-1, 1] of a Legendre series, sorted and Newton-polished.

    ``numpy.polynomial`` computes roots as companion-matrix eigenvalues (backward
    stable, ~1e-15 already); a couple of Newton steps remove the remaining few-ulp
    error and are cheap. Roots are simple here, so Newton converges quadratically.
    """
    if series.degree() < 1:
        return np.empty(0)
    roots = series.roots()
    if np.iscomplexobj(roots):
        # Legendre-type polynomials have real simple roots; drop round-off imaginary parts.
        if np.max(np.abs(roots.imag)) > 1e-8:
            raise RuntimeError("unexpected complex roots")  # pragma: no cover
        roots = roots.real
    deriv = series.deriv()
    x = np.sort(np.asarray(roots, dtype=np.float64))
    for _ in range(n_newton):
        x = x - series(x) / deriv(x)
    return np.sort(x)


def _legendre_roots_01(series: npleg.Legendre) -> np.ndarray:
    """Roots of a Legendre series mapped from [-1, 1] to [0, 1], ascending."""
    x = _polished_roots(series)
    # The affine map adds at most one rounding; clip guards against a root at +-1
    # being polished a few ulps outside [-1, 1].
    return np.clip(0.5 * (x + 1.0), 0.0, 1.0)


def _lagrange_matrix(nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``L[q, j] = l_j(x_q)`` for the Lagrange basis on ``nodes``.

    The product formula avoids the ill-conditioned monomial (Vandermonde) basis.
    """
    n = nodes.size
    L = np.ones((x.size, n))
    for j in range(n):
        for m in range(n):
            if m != j:
                L[:, j] *= (x - nodes[m]) / (nodes[j] - nodes[m])
    return L


def _lagrange_integrals(nodes: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``M[i, j] = int_0^{upper_i} l_j(t) dt`` for the Lagrange basis on ``nodes``.

    ``l_j`` has degree ``n - 1``, so an ``n``-point Gauss--Legendre rule on each
    interval ``[0, upper_i]`` integrates it exactly (exact up to degree ``2n - 1``).
    """
    from numpy.polynomial import legendre as npleg  # on first use: `import fesd` stays fast

    n = nodes.size
    xg, wg = npleg.leggauss(max(n, 1))
    tau, w = 0.5 * (xg + 1.0), 0.5 * wg  # rule on [0, 1]
    M = np.empty((upper.size, n))
    for i, u in enumerate(upper):
        M[i] = u * (w @ _lagrange_matrix(nodes, u * tau))
    return M


def _collocation(name: str, c: np.ndarray, order: int) -> ButcherTableau:
    """Collocation tableau: ``a_ij = int_0^{c_i} l_j``, ``b_j = int_0^1 l_j`` [HW2]_."""
    A = _lagrange_integrals(c, c)
    b = _lagrange_integrals(c, np.ones(1))[0]
    return ButcherTableau(name=name, A=A, b=b, c=c, order=order)


def _gauss_nodes(n_s: int) -> np.ndarray:
    from numpy.polynomial import legendre as npleg

    # Roots of the shifted Legendre polynomial P_s(2t - 1).
    return _legendre_roots_01(npleg.Legendre.basis(n_s))


def _radau_nodes(n_s: int) -> np.ndarray:
    from numpy.polynomial import legendre as npleg

    # Roots of P_s(2t - 1) - P_{s-1}(2t - 1); t = 1 is always one of them.
    c = _legendre_roots_01(npleg.Legendre.basis(n_s) - npleg.Legendre.basis(n_s - 1))
    c[-1] = 1.0  # exact, so that the method is stiffly accurate to the last bit
    return c


def _lobatto_nodes(n_s: int) -> np.ndarray:
    from numpy.polynomial import legendre as npleg

    # 0, 1 and the roots of P'_{s-1}(2t - 1).
    interior = _legendre_roots_01(npleg.Legendre.basis(n_s - 1).deriv())
    return np.concatenate(([0.0], interior, [1.0]))


# ---------------------------------------------------------------------------
# Implicit families (cached: tableaus are immutable)
# ---------------------------------------------------------------------------


@functools.cache
def _gauss_legendre(n_s: int) -> ButcherTableau:
    return _collocation(f"gauss_legendre({n_s})", _gauss_nodes(n_s), 2 * n_s)


@functools.cache
def _radau_iia(n_s: int) -> ButcherTableau:
    return _collocation(f"radau_iia({n_s})", _radau_nodes(n_s), 2 * n_s - 1)


@functools.cache
def _lobatto_iiia(n_s: int) -> ButcherTableau:
    return _collocation(f"lobatto_iiia({n_s})", _lobatto_nodes(n_s), 2 * n_s - 2)


@functools.cache
def _lobatto_iiic(n_s: int) -> ButcherTableau:
    c = _lobatto_nodes(n_s)
    b = _lagrange_integrals(c, np.ones(1))[0]
    # Columns 2..s must satisfy C(s-1) given a_{i1} = b_1:
    #   b_1 p(0) + sum_{j>=2} a_ij p(c_j) = int_0^{c_i} p   for deg p <= s-2.
    # Taking p = L_m, the Lagrange basis on c_2..c_s (s-1 nodes, degree s-2), gives
    #   a_im = int_0^{c_i} L_m - b_1 L_m(0),
    # which avoids solving an ill-conditioned Vandermonde system.
    rest = c[1:]
    A = np.empty((n_s, n_s))
    A[:, 0] = b[0]
    A[:, 1:] = _lagrange_integrals(rest, c) - b[0] * _lagrange_matrix(rest, np.zeros(1))
    return ButcherTableau(name=f"lobatto_iiic({n_s})", A=A, b=b, c=c, order=2 * n_s - 2)


def _family(
    name: str, minimum: int, order: str, build: Callable[[int], ButcherTableau], summary: str
) -> Callable[[int], ButcherTableau]:
    """The public constructor of a tableau family: checks ``n_s``, then ``build(n_s)``.

    The families differ only in ``summary``; the sections after it are shared,
    so they are written once here.
    """

    def constructor(n_s: int) -> ButcherTableau:
        return build(_check_n_s(n_s, name, minimum))

    constructor.__name__ = constructor.__qualname__ = name
    constructor.__doc__ = (
        inspect.cleandoc(summary)
        + f"""

Parameters
----------
n_s : int
    Number of stages, ``n_s >= {minimum}``.

Returns
-------
ButcherTableau
    Tableau of order ``{order}``.

References
----------
[HW2]_, Sec. IV.5.
"""
    )
    return constructor


gauss_legendre = _family(
    "gauss_legendre",
    1,
    "2 n_s",
    _gauss_legendre,
    """Gauss--Legendre collocation method with ``n_s`` stages.

    Nodes are the roots of the shifted Legendre polynomial ``P_s(2t - 1)``. The method
    has order ``2 n_s`` (the maximum for ``n_s`` stages), is A-stable and symmetric,
    but is not stiffly accurate. ``n_s = 1`` is the implicit midpoint rule.
    """,
)

radau_iia = _family(
    "radau_iia",
    1,
    "2 n_s - 1",
    _radau_iia,
    """Radau IIA collocation method with ``n_s`` stages.

    Nodes are the roots of ``P_s(2t - 1) - P_{s-1}(2t - 1)``, so that ``c_s = 1``. The
    method has order ``2 n_s - 1``, is L-stable and stiffly accurate. ``n_s = 1`` is the
    implicit Euler method.
    """,
)

lobatto_iiia = _family(
    "lobatto_iiia",
    2,
    "2 n_s - 2",
    _lobatto_iiia,
    """Lobatto IIIA collocation method with ``n_s`` stages.

    Nodes are the Lobatto points ``0``, ``1`` and the roots of ``P'_{s-1}(2t - 1)``. The
    method has order ``2 n_s - 2``, is A-stable (not L-stable), symmetric and stiffly
    accurate; its first row of ``A`` is zero. ``n_s = 2`` is the trapezoidal rule.
    """,
)

lobatto_iiic = _family(
    "lobatto_iiic",
    2,
    "2 n_s - 2",
    _lobatto_iiic,
    """Lobatto IIIC method with ``n_s`` stages (Chipman, 1971).

    Same nodes and weights as Lobatto IIIA, but ``A`` is defined by ``a_{i1} = b_1``
    for all ``i`` and the simplifying condition ``C(s-1)`` for the remaining entries;
    it is *not* a collocation method. The method has order ``2 n_s - 2``, is L-stable
    and stiffly accurate. Its first stage has ``c_1 = 0`` but ``a_1j != 0``: the stage
    state differs from the step's start state, which limits it in FESD (see
    `fesd.DiscretizationOptions`, ``scheme``).
    """,
)


# ---------------------------------------------------------------------------
# Explicit methods (typed in: they are tiny)
# ---------------------------------------------------------------------------


@functools.cache
def explicit_euler() -> ButcherTableau:
    """Explicit (forward) Euler method: one stage, order 1.

    References
    ----------
    [HNW1]_, Sec. I.7 and II.1.
    """
    return ButcherTableau(
        name="explicit_euler", A=np.zeros((1, 1)), b=np.ones(1), c=np.zeros(1), order=1
    )


@functools.cache
def heun() -> ButcherTableau:
    """Heun's method (explicit trapezoidal rule): two stages, order 2, ``c = [0, 1]``.

    References
    ----------
    [HNW1]_, Sec. II.1.
    """
    return ButcherTableau(
        name="heun",
        A=np.array([[0.0, 0.0], [1.0, 0.0]]),
        b=np.array([0.5, 0.5]),
        c=np.array([0.0, 1.0]),
        order=2,
    )


@functools.cache
def rk4() -> ButcherTableau:
    """Classical Runge--Kutta method ("RK4"): four stages, order 4.

    References
    ----------
    [HNW1]_, Sec. II.1.
    """
    return ButcherTableau(
        name="rk4",
        A=np.array(
            [
                [0.0, 0.0, 0.0, 0.0],
                [0.5, 0.0, 0.0, 0.0],
                [0.0, 0.5, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ]
        ),
        b=np.array([1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0]),
        c=np.array([0.0, 0.5, 0.5, 1.0]),
        order=4,
    )


# ---------------------------------------------------------------------------
# Lookup by name
# ---------------------------------------------------------------------------

# Registry as tuples rather than dicts so that there is no global mutable state.
# Family name -> (constructor, minimal n_stages).
_FAMILIES: tuple[tuple[str, Callable[[int], ButcherTableau], int], ...] = (
    ("gauss_legendre", gauss_legendre, 1),
    ("radau_iia", radau_iia, 1),
    ("lobatto_iiia", lobatto_iiia, 2),
    ("lobatto_iiic", lobatto_iiic, 2),
)
# Explicit method name -> (constructor, fixed stage count).
_EXPLICIT: tuple[tuple[str, Callable[[], ButcherTableau], int], ...] = (
    ("explicit_euler", explicit_euler, 1),
    ("heun", heun, 2),
    ("rk4", rk4, 4),
)

#: Schemes with a fixed number of stages (``n_stages`` may be omitted).
EXPLICIT_SCHEMES: tuple[str, ...] = tuple(n for n, _, _ in _EXPLICIT)

#: Names accepted by :func:`tableau`.
SCHEMES: tuple[str, ...] = tuple(n for n, _, _ in _FAMILIES) + EXPLICIT_SCHEMES


def tableau(name: str, n_stages: int | None = None) -> ButcherTableau:
    """Look up a Butcher tableau by scheme name.

    Parameters
    ----------
    name : str
        One of :data:`SCHEMES`: ``"gauss_legendre"``, ``"radau_iia"``,
        ``"lobatto_iiia"``, ``"lobatto_iiic"``, ``"explicit_euler"``, ``"heun"``,
        ``"rk4"``.
    n_stages : int or None
        Number of stages. Required for the implicit families (``>= 1`` for Gauss and
        Radau, ``>= 2`` for Lobatto). For the explicit methods it may be omitted; if
        given, it must equal the method's fixed stage count (1, 2 and 4).

    Returns
    -------
    ButcherTableau

    Raises
    ------
    ValueError
        If ``name`` is unknown, or ``n_stages`` is missing, not an integer or invalid for
        the scheme.
    """
    for fam, ctor, minimum in _FAMILIES:
        if name == fam:
            if n_stages is None:
                raise ValueError(f"n_stages is required for {fam} (expected an int >= {minimum})")
            return ctor(_check_n_s(n_stages, fam, minimum, argname="n_stages"))
    for expl, ctor0, fixed in _EXPLICIT:
        if name == expl:
            if (
                n_stages is not None
                and check_int("n_stages", n_stages, context=f" for {expl}") != fixed
            ):
                raise ValueError(
                    f"n_stages for {expl} must be None or {fixed} (its stage count), "
                    f"got {n_stages!r}"
                )
            return ctor0()
    raise ValueError(f"unknown scheme {name!r}; valid names are: {', '.join(SCHEMES)}")
