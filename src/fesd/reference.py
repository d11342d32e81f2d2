"""Event-driven reference solutions of Filippov systems, independent of FESD.

A referee for fesd's own discretisation: it shares nothing with it but the
model definition (`fesd.model`). It handles models written with step
functions (`FilippovModel` with ``alpha`` and ``f``),

    xdot = f(x, u, p, alpha),   alpha_j = 1 where c_j > 0, 0 where c_j < 0,

with ``f`` affine in every ``alpha_j`` separately (products of different
steps allowed), and models that are sums of *scalar* Filippov subsystems,
each with one switching function ``c_k(x)`` and two fields, plus a smooth
part. Those are the special case

    f = f0 + sum_k ( alpha_k f_k^+ + (1 - alpha_k) f_k^- )

and are integrated as exactly that step form (one implementation for both);
event index ``k`` is the subsystem's, which is its switching function's.
While sliding on ``c_j = 0``, ``alpha_j`` is the equivalent control that
keeps ``c_j`` at zero.

Each switching function is in one of three modes: ``+1`` (``c_j > 0``),
``-1`` (``c_j < 0``) or ``0`` (sliding). Between mode changes the smooth
dynamics are integrated with `scipy.integrate.solve_ivp` (DOP853, dense
output) and the next mode change is located by a terminal event:

* a non-sliding ``c_j`` reaches zero. The new mode follows from the
  directional derivatives ``d_pm = grad c_j . xdot(alpha_j = 1 or 0)``:
  both of one sign means a crossing into that side, ``d_- > 0 > d_+``
  (both fields point at the surface) means sliding;
* a sliding switching function's equivalent control reaches ``alpha_j = 0``
  or ``1``. Such exits are tangential (``c_j`` leaves zero at second order
  in time), so they are located by ``alpha_j``, never by ``c_j``.

The equivalent controls of all sliding switching functions ``K`` are solved
together from ``grad c_K . f(alpha) = 0``, so sliding on several surfaces
at once is handled. Where ``f`` has no product of two sliding steps this is
a ``|K| x |K|`` linear system; otherwise it is a small polynomial system,
solved by Newton's method from the centre of ``[0, 1]^K`` (and from its
corners if that root lies outside the box). If no solution exists (the
step-form sliding mode ceases to exist without an exit) a RuntimeError says
so. No projection or stabilisation is added to the sliding dynamics: they
keep ``c_K`` constant exactly, and the integrator's tolerance bounds the
drift.

A time-dependent model (``FilippovModel(..., t=t)``) is integrated with the
time as one more state, ``tdot = 1``: the gradients of the switching
functions then include ``dc/dt``, so a moving surface's crossings, sliding
modes and their equivalent controls come out of the same rules.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from fesd._validate import as_vector, check_int, check_positive
from fesd.model import FilippovModel

__all__ = ["EVENT_KINDS", "MAX_EVENTS", "ReferenceEvent", "ReferenceSolution", "reference_solution"]

#: The kinds of `ReferenceEvent`.
EVENT_KINDS = ("crossing", "slide_start", "slide_end")
#: A trajectory with more mode changes than this is reported as a failure
#: (Zeno behaviour or an event loop) instead of running forever.
MAX_EVENTS = 10_000

# DOP853 cannot honour a relative tolerance below this; scipy would silently
# raise it, which would make the requested accuracy a lie.
_MIN_RTOL = 100 * np.finfo(float).eps
# Events that make no progress in time, in a row, before giving up: a
# legitimate restart changes each subsystem's mode at most a few times.
_STALL_FACTOR = 3
# Newton iterations for an equivalent control with products of sliding steps.
_NEWTON_ITERATIONS = 50
# Beyond this many surfaces sliding at once with products, only the centre of
# the box starts Newton (2^|K| corners would be too many).
_CORNER_SEARCH_MAX = 6
# Most monomials (products of steps) the expansion of f may have.
_MAX_MONOMIALS = 4096


@dataclass(frozen=True)
class ReferenceEvent:
    """One mode change of one switching function.

    Attributes
    ----------
    t : float
        Time of the event, in the model's time unit.
    subsystem : int
        Index ``k`` of the subsystem in ``model.subsystems`` (a sum of scalar
        subsystems) or of the switching function in ``model.c`` (a step-form
        model); for scalar subsystems the two are the same.
    kind : str
        ``"crossing"`` (from one side of ``c_k = 0`` to the other),
        ``"slide_start"`` or ``"slide_end"``.
    """

    t: float
    subsystem: int
    kind: str


@dataclass(frozen=True, eq=False)
class ReferenceSolution:
    """The result of `reference_solution`.

    Attributes
    ----------
    t_final : float
        End of the horizon.
    x_final : ndarray, shape (n_x,)
        State at ``t_final``.
    events : tuple of ReferenceEvent
        All mode changes in time order. The modes chosen at ``t = 0`` are
        not events (there is no mode before them).
    """

    t_final: float
    x_final: np.ndarray
    events: tuple[ReferenceEvent, ...]
    # (t_start, t_end, dense output) of each integrated segment, in order.
    _segments: tuple[tuple[float, float, Callable], ...] = field(default=(), repr=False)

    def event_times(self, kind: str | None = None, subsystem: int | None = None) -> np.ndarray:
        """Times of the events of one kind and/or one subsystem.

        Parameters
        ----------
        kind : {"crossing", "slide_start", "slide_end"}, optional
            Keep only events of this kind (default: all kinds).
        subsystem : int, optional
            Keep only events of this subsystem index (default: all).

        Returns
        -------
        ndarray, shape (n_events,)
            Event times in increasing order.
        """
        if kind is not None and kind not in EVENT_KINDS:
            raise ValueError(f"kind: expected None or one of {EVENT_KINDS}, got {kind!r}")
        if subsystem is not None:
            check_int("subsystem", subsystem, context=" or None")
        return np.array(
            [
                e.t
                for e in self.events
                if (kind is None or e.kind == kind)
                and (subsystem is None or e.subsystem == subsystem)
            ],
            dtype=float,
        )

    def state_at(self, t: float) -> np.ndarray:
        """The state at time ``t`` from the integrator's dense output.

        Parameters
        ----------
        t : float
            A time in ``[0, t_final]``.

        Returns
        -------
        ndarray, shape (n_x,)
            The state, as accurate as the integration (order-7 interpolant of
            DOP853 within each segment).
        """
        t = float(t)
        if not math.isfinite(t) or not 0.0 <= t <= self.t_final:
            raise ValueError(f"t: expected a time in [0, {self.t_final}], got {t!r}")
        starts = [s[0] for s in self._segments]
        i = max(bisect.bisect_right(starts, t) - 1, 0)
        # A time-dependent model's integrated state ends with the time: drop it.
        x = np.asarray(self._segments[i][2](t), dtype=float).reshape(-1)
        return x[: self.x_final.size]


# -- the model as numbers ---------------------------------------------------------


class _StepField:
    """``xdot = f(x, alpha)``, ``c(x)`` and ``grad c(x)`` of a model in step form.

    ``f`` is affine in every ``alpha_j`` separately, so it is a polynomial
    ``sum_M g_M(x) prod_{j in M} alpha_j`` over a few monomials ``M`` (sets of
    switching functions). The coefficients ``g_M`` are computed once
    symbolically; at a state only they are evaluated, and ``f`` and its
    derivatives in ``alpha`` for any ``alpha`` are then cheap NumPy products.
    A scalar-subsystem model has the monomials ``{}`` and ``{k}``, with
    ``g_{} = f0 + sum_k f_k^-`` and ``g_{k} = f_k^+ - f_k^-``.
    """

    def __init__(self, model: FilippovModel) -> None:
        alpha, f, self.label = _step_form(model)
        x = model.x
        if model.time_dependent:
            # The time becomes a last state with tdot = 1: grad c then holds dc/dt,
            # so the rates of c and the equivalent controls of a moving surface
            # need nothing else; DOP853 integrates the clock exactly.
            x, f = ca.vertcat(model.x, model.t), ca.vertcat(f, 1)
        self.n_x, self.n_c = int(x.numel()), int(alpha.numel())
        monomials, coefficients = _monomials(f, alpha)
        # P[i, j]: alpha_j is a factor of monomial i.
        self._P = np.zeros((len(monomials), self.n_c), dtype=bool)
        for i, mono in enumerate(monomials):
            self._P[i, list(mono)] = True
        self._n_mono = len(monomials)
        c = model.c
        jac = ca.jacobian(c, x)
        G = ca.horzcat(*coefficients)
        z = ca.vertcat(x, model.u, model.p)
        # One flat output: a CasADi call costs tens of microseconds, most of
        # it per output, and the integrator calls this thousands of times.
        self._fn = ca.Function("reference_pieces", [z], [ca.vertcat(c, ca.vec(jac), ca.vec(G))])
        self._up = np.zeros(model.n_u + model.n_p)
        self._key: bytes | None = None
        self._val: tuple[np.ndarray, ...] = ()
        self._alpha_key: tuple[bytes, bytes] | None = None
        self._alpha_val = np.zeros(self.n_c)
        self._linear: dict[bytes, bool] = {}

    def set_inputs(self, u: np.ndarray, p: np.ndarray) -> None:
        self._up = np.concatenate([u, p])
        self._key = None
        self._alpha_key = None

    def pieces(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``c`` (n_c,), ``grad c`` (n_c, n_x), ``G`` (n_x, n_mono) at ``x``."""
        key = x.tobytes()
        if key != self._key:
            # The step's right-hand side and all event functions are evaluated
            # at the same points: cache the last one.
            out = self._fn(np.concatenate([x, self._up])).full().ravel()
            n, m = self.n_x, self.n_c
            c = out[:m]
            jac = out[m : m + m * n].reshape((m, n), order="F")
            G = out[m + m * n :].reshape((n, self._n_mono), order="F")
            self._key, self._val = key, (c, jac, G)
        return self._val  # type: ignore[return-value]

    def _monomial_values(self, alpha: np.ndarray) -> np.ndarray:
        """``prod_{j in M} alpha_j`` for every monomial ``M``, shape (n_mono,)."""
        return np.prod(np.where(self._P, alpha, 1.0), axis=1)

    def _monomial_derivatives(self, alpha: np.ndarray, K: np.ndarray) -> np.ndarray:
        """``d prod_{j in M} alpha_j / d alpha_k`` for ``k`` in ``K``, shape (n_mono, |K|)."""
        factors = np.where(self._P, alpha, 1.0)
        out = np.empty((self._n_mono, K.size))
        for i, k in enumerate(K):
            others = factors.copy()
            others[:, k] = 1.0
            out[:, i] = np.where(self._P[:, k], np.prod(others, axis=1), 0.0)
        return out

    def _is_linear(self, K: np.ndarray) -> bool:
        """Whether ``f`` is affine in ``alpha_K`` jointly (no monomial has two of them)."""
        key = K.tobytes()
        if key not in self._linear:
            self._linear[key] = bool(np.all(self._P[:, K].sum(axis=1) <= 1))
        return self._linear[key]

    def alpha(self, x: np.ndarray, modes: np.ndarray) -> np.ndarray:
        """Steps ``alpha`` (n_c,): 1 / 0 off the surface, equivalent control when sliding.

        The result is read-only (it is cached: the right-hand side and every
        event function of a step ask for it at the same state).
        """
        key = (x.tobytes(), modes.tobytes())
        if key == self._alpha_key:
            return self._alpha_val
        _, jac, G = self.pieces(x)
        alpha = (modes > 0).astype(float)
        K = np.flatnonzero(modes == 0)
        if K.size and self._is_linear(K):
            # grad c_K . f(alpha) = 0 is linear in alpha_K (alpha_K = 0 in `alpha`).
            M = jac[K] @ (G @ self._monomial_derivatives(alpha, K))
            rhs = -jac[K] @ (G @ self._monomial_values(alpha))
            if not np.all(np.isfinite(M)) or np.linalg.cond(M) > 1e12:
                raise RuntimeError(
                    f"equivalent control undefined at x = {x}: the fields of the sliding "
                    f"{self.label}s {K.tolist()} do not span the normals of their surfaces"
                )
            alpha[K] = np.linalg.solve(M, rhs)
        elif K.size:
            alpha[K] = self._nonlinear_control(x, jac[K], G, alpha, K)
        alpha.setflags(write=False)
        self._alpha_key, self._alpha_val = key, alpha
        return alpha

    def _nonlinear_control(
        self, x: np.ndarray, jac_K: np.ndarray, G: np.ndarray, base: np.ndarray, K: np.ndarray
    ) -> np.ndarray:
        """The equivalent control ``alpha_K`` where ``f`` has products of sliding steps.

        ``grad c_K . f(alpha) = 0`` is then a small polynomial system. Newton
        starts at the centre of ``[0, 1]^K``; a root outside the box is kept
        (exits are located by ``alpha_K`` leaving it, and `_release_infeasible`
        decides with it) unless Newton from a corner of the box finds one inside.
        """

        def residual(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            trial = base.copy()
            trial[K] = z
            r = jac_K @ (G @ self._monomial_values(trial))
            return r, jac_K @ (G @ self._monomial_derivatives(trial, K))

        outside = None
        centre = np.full(K.size, 0.5)
        corners = [np.array(c, dtype=float) for c in np.ndindex(*(2,) * K.size)]
        for start in [centre, *corners]:
            z = _newton(residual, start)
            if z is None:
                continue
            if np.all((z >= 0.0) & (z <= 1.0)):
                return z
            if outside is None:
                outside = z
            if start is centre and K.size > _CORNER_SEARCH_MAX:
                break
        if outside is not None:
            return outside
        raise RuntimeError(
            f"equivalent control undefined at x = {x}: the sliding conditions "
            f"grad c_K . f(alpha) = 0 of the {self.label}s K = {K.tolist()} have no "
            f"solution alpha_K (Newton from the centre and the corners of [0, 1]^{K.size} "
            "did not converge); the model's sliding mode on these surfaces ends here "
            "without an exit"
        )

    def xdot(self, x: np.ndarray, modes: np.ndarray) -> np.ndarray:
        G = self.pieces(x)[2]
        return G @ self._monomial_values(self.alpha(x, modes))

    def normal_rates(self, k: int, x: np.ndarray, modes: np.ndarray) -> tuple[float, float]:
        """``(d_plus, d_minus)``: rate of ``c_k`` with ``alpha_k = 1`` and ``alpha_k = 0``.

        The other sliding switching functions keep sliding, with their
        equivalent control re-solved for each choice of ``alpha_k``.
        """
        jac = self.pieces(x)[1]
        rates = []
        for side in (1, -1):
            trial = modes.copy()
            trial[k] = side
            rates.append(float(jac[k] @ self.xdot(x, trial)))
        return rates[0], rates[1]


def _newton(residual: Callable, z: np.ndarray) -> np.ndarray | None:
    """Newton's method on ``residual(z) -> (r, dr/dz)``; None if it does not converge."""
    z = z.copy()
    for _ in range(_NEWTON_ITERATIONS):
        r, J = residual(z)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))) or np.linalg.cond(J) > 1e12:
            return None
        step = np.linalg.solve(J, r)
        z -= step
        if np.max(np.abs(step)) <= 1e-9 * (1.0 + np.max(np.abs(z))):
            # Quadratic convergence: one more step takes the error from
            # ~|step|^2 to rounding.
            r, J = residual(z)
            if np.linalg.cond(J) > 1e12:
                return None
            return z - np.linalg.solve(J, r)
        if np.max(np.abs(z)) > 1e6:
            return None
    return None


def _step_form(model: FilippovModel) -> tuple[ca.SX, ca.SX, str]:
    """``(alpha, f, label)``: the model's steps and right-hand side, and what ``k`` indexes.

    A sum of scalar subsystems becomes
    ``f = f0 + sum_k (alpha_k f_k^+ + (1 - alpha_k) f_k^-)``.
    """
    if not isinstance(model, FilippovModel):
        raise ValueError(f"model: expected a FilippovModel, got {type(model).__name__}")
    if model.step_form is not None:
        return model.step_form.alpha, model.step_form.f, "switching function"
    for k, sub in enumerate(model.subsystems):
        if sub.n_c != 1 or sub.n_f != 2:
            raise ValueError(
                f"model: subsystem {k} has {sub.n_c} switching functions and {sub.n_f} "
                "fields; the reference integrator handles scalar subsystems (one "
                "switching function, two fields) or models written with step "
                "functions (alpha, f)"
            )
        if np.asarray(sub.S).tolist() not in ([[1], [-1]], [[-1], [1]]):
            raise ValueError(
                f"model: subsystem {k} has sign matrix {np.asarray(sub.S).tolist()}; "
                "expected [[1], [-1]] or [[-1], [1]]"
            )
    alpha = ca.SX.sym("alpha", len(model.subsystems))
    f = model.f0
    for k, sub in enumerate(model.subsystems):
        i_plus = 0 if int(sub.S[0, 0]) == 1 else 1
        f = f + alpha[k] * sub.fields[i_plus] + (1 - alpha[k]) * sub.fields[1 - i_plus]
    return alpha, f, "subsystem"


def _monomials(f: ca.SX, alpha: ca.SX) -> tuple[list[tuple[int, ...]], list[ca.SX]]:
    """The monomials ``M`` of the multi-affine ``f`` and their coefficients ``g_M``.

    ``g_M`` is the mixed derivative ``d^|M| f / d alpha_M`` at ``alpha = 0``;
    a monomial is kept where that derivative is not structurally zero.
    """
    m = int(alpha.numel())
    found: list[tuple[int, ...]] = []
    derivatives: list[ca.SX] = []
    todo: list[tuple[tuple[int, ...], ca.SX]] = [((), f)]
    while todo:
        mono, expr = todo.pop()
        found.append(mono)
        derivatives.append(expr)
        if len(found) > _MAX_MONOMIALS:
            raise ValueError(
                f"model: f has more than {_MAX_MONOMIALS} products of steps; the reference "
                "integrator expands f into them"
            )
        for j in range(mono[-1] + 1 if mono else 0, m):
            d = ca.jacobian(expr, alpha[j])
            if not d.is_zero():
                todo.append(((*mono, j), d))
    order = sorted(range(len(found)), key=lambda i: (len(found[i]), found[i]))
    zero = ca.DM.zeros(m)
    return (
        [found[i] for i in order],
        [ca.substitute(derivatives[i], alpha, zero) for i in order],
    )


# -- mode logic ---------------------------------------------------------------------


def _side_from_rates(d_plus: float, d_minus: float, tie: int) -> int:
    """The mode a trajectory on ``c_k = 0`` takes, given the normal rates of both fields.

    ``tie`` is returned when the rule is ambiguous: both fields point away
    from the surface (non-unique Filippov solution) or both are tangent.
    """
    if d_minus > 0.0 > d_plus:
        return 0
    if d_plus >= 0.0 and d_minus >= 0.0 and (d_plus > 0.0 or d_minus > 0.0):
        return 1
    if d_plus <= 0.0 and d_minus <= 0.0 and (d_plus < 0.0 or d_minus < 0.0):
        return -1
    return tie


def _release_infeasible(system: _StepField, x: np.ndarray, modes: np.ndarray) -> None:
    """End sliding where the equivalent control leaves ``[0, 1]`` (in place).

    Adding or removing a sliding surface changes the other equivalent
    controls; the worst violator leaves first (to the side its ``alpha``
    points to) and the rest is re-solved. Exactly 0 or 1 is kept: the event
    functions see a departure from there.
    """
    while True:
        K = np.flatnonzero(modes == 0)
        if K.size == 0:
            return
        alpha = system.alpha(x, modes)[K]
        excess = np.maximum(-alpha, alpha - 1.0)
        j = int(np.argmax(excess))
        if excess[j] <= 0.0:
            return
        modes[K[j]] = -1 if alpha[j] < 0.0 else 1


def _on_surface(c: float, x: np.ndarray) -> bool:
    # Only for restart points: a state that starts (or a control change that
    # finds it) this close to c_k = 0 is decided by the fields, not by the
    # sign of c_k, whose last digits are noise.
    return abs(c) <= 1e-14 * (1.0 + float(np.max(np.abs(x), initial=0.0)))


def _initial_modes(system: _StepField, x: np.ndarray) -> np.ndarray:
    c = system.pieces(x)[0]
    modes = np.where(c >= 0.0, 1, -1)
    touching = [k for k in range(system.n_c) if _on_surface(c[k], x)]
    # Decisions on several touching surfaces depend on each other: sweep
    # until they agree (bounded, the sweep can cycle in degenerate cases).
    for _ in range(2 * len(touching) + 1):
        changed = False
        for k in touching:
            tie = 1 if c[k] >= 0.0 else -1
            new = _side_from_rates(*system.normal_rates(k, x, modes), tie=tie)
            changed |= new != modes[k]
            modes[k] = new
        if not changed:
            break
    _release_infeasible(system, x, modes)
    return modes


def _restart_modes(system: _StepField, x: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """Modes after a control change: re-decide subsystems that sit on their surface."""
    new = modes.copy()
    c = system.pieces(x)[0]
    for k in range(system.n_c):
        if new[k] != 0 and _on_surface(c[k], x):
            new[k] = _side_from_rates(*system.normal_rates(k, x, new), tie=int(new[k]))
    _release_infeasible(system, x, new)
    return new


def _mode_changes(t: float, old: np.ndarray, new: np.ndarray, first: int) -> list[ReferenceEvent]:
    """Events for every subsystem whose mode changed, the triggering one first."""
    order = [first] + [k for k in range(old.size) if k != first]
    out = []
    for k in order:
        if old[k] == new[k]:
            continue
        kind = "slide_start" if new[k] == 0 else "slide_end" if old[k] == 0 else "crossing"
        out.append(ReferenceEvent(float(t), int(k), kind))
    return out


# -- integration ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Event:
    """A terminal solve_ivp event of subsystem ``subsystem``.

    ``leads_to`` is the mode it ends in, or None when the normal rates of
    the fields decide (``c_k`` reached zero). solve_ivp reads ``terminal``
    and ``direction``.
    """

    fun: Callable[..., float]
    direction: float
    subsystem: int
    leads_to: int | None
    terminal: bool = True

    def __call__(self, t: float, x: np.ndarray) -> float:
        return self.fun(t, x)


def _segment_events(system: _StepField, modes: np.ndarray) -> list[_Event]:
    events = []
    for k in range(system.n_c):
        s = int(modes[k])
        if s != 0:
            # s c_k > 0 in mode s; watching only its decrease keeps an event
            # just handled (c_k ~ 0 at the restart, moving away) from firing again.
            events.append(_Event(lambda t, x, k=k, s=s: s * system.pieces(x)[0][k], -1.0, k, None))
        else:
            # Likewise alpha_k is only watched leaving [0, 1].
            events.append(_Event(lambda t, x, k=k: system.alpha(x, modes)[k], -1.0, k, -1))
            events.append(_Event(lambda t, x, k=k: system.alpha(x, modes)[k] - 1.0, 1.0, k, 1))
    return events


def _modes_after_event(
    system: _StepField, fired: _Event, x: np.ndarray, modes: np.ndarray
) -> np.ndarray:
    k = fired.subsystem
    new = modes.copy()
    if fired.leads_to is None:
        # c_k reached zero. If the fields are tangent or both point away (a
        # non-unique Filippov solution), take the side the trajectory crossed to.
        new[k] = _side_from_rates(*system.normal_rates(k, x, new), tie=-int(modes[k]))
    else:  # alpha_k reached 0 or 1
        new[k] = fired.leads_to
    _release_infeasible(system, x, new)
    return new


def _check_consistent(system: _StepField, t: float, x: np.ndarray, modes: np.ndarray) -> None:
    # A trajectory deep on the wrong side of a surface means an event was
    # missed (e.g. a degenerate tangential start): refuse to return it.
    c = system.pieces(x)[0]
    scale = 1e-9 * (1.0 + float(np.max(np.abs(x), initial=0.0)))
    for k in range(system.n_c):
        if modes[k] != 0 and modes[k] * c[k] < -scale:
            raise RuntimeError(
                f"{system.label} {k}: c_k = {c[k]:.3e} at t = {t} contradicts mode "
                f"{int(modes[k])}; "
                "a switching event was missed"
            )


def reference_solution(
    model: FilippovModel,
    x0,
    t_final: float,
    *,
    u=None,
    p=None,
    rtol: float = 1e-13,
    atol: float = 1e-13,
) -> ReferenceSolution:
    """Integrate a Filippov system with exact event location.

    Parameters
    ----------
    model : FilippovModel
        Written with step functions (``alpha``, ``f``), or a sum of scalar
        subsystems: every subsystem has one switching function and two
        fields, with sign matrix ``[[1], [-1]]`` or ``[[-1], [1]]`` (the
        ``+1`` row acts where ``c_k > 0``).
        It may depend on time (``t = 0`` at the start).
    x0 : array_like, shape (n_x,)
        Initial state.
    t_final : float
        End time (> 0), in the model's time unit.
    u : array_like, shape (n_u,) or (N, n_u), optional
        Controls: constant, or piecewise constant on ``N`` equal intervals
        of ``[0, t_final]`` (the integration restarts at each change).
        Default zero.
    p : array_like, shape (n_p,), optional
        Parameters, default zero.
    rtol, atol : float
        Tolerances of DOP853 (``rtol >= 100 eps``, about 2.2e-14).

    Returns
    -------
    ReferenceSolution

    Raises
    ------
    ValueError
        Naming the argument: a region-form model that is not a sum of
        scalar subsystems, wrong shapes, non-finite values, bad tolerances.
    RuntimeError
        More than `MAX_EVENTS` events, an event loop without progress in
        time, a singular equivalent-control system, an equivalent control
        with no solution (products of sliding steps), or an integrator failure.
    """
    system = _StepField(model)
    x = _vector(x0, model.n_x, "x0")
    if model.time_dependent:
        x = np.append(x, 0.0)  # the clock state of _StepField
    p_arr = np.zeros(model.n_p) if p is None else _vector(p, model.n_p, "p")
    t_final = check_positive("t_final", t_final)
    u_arr = _controls(u, model.n_u)
    for name, tol in (("rtol", rtol), ("atol", atol)):
        check_positive(name, tol)
    if rtol < _MIN_RTOL:
        raise ValueError(f"rtol: expected a value >= {_MIN_RTOL:.2e} (100 eps), got {rtol!r}")

    grid = np.linspace(0.0, t_final, u_arr.shape[0] + 1)
    events: list[ReferenceEvent] = []
    segments: list[tuple[float, float, Callable]] = []
    t = 0.0
    stalled = 0
    modes = np.zeros(system.n_c, dtype=int)
    for i, u_i in enumerate(u_arr):
        system.set_inputs(u_i, p_arr)
        if i == 0:
            modes = _initial_modes(system, x)
        else:
            new = _restart_modes(system, x, modes)
            events += _mode_changes(t, modes, new, first=0)
            modes = new
        t_end = float(grid[i + 1])
        while t < t_end:
            frozen = modes.copy()  # the closures below must not see later changes
            watch = _segment_events(system, frozen)
            sol = solve_ivp(
                lambda t, x, m=frozen: system.xdot(x, m),
                (t, t_end),
                x,
                method="DOP853",
                rtol=rtol,
                atol=atol,
                dense_output=True,
                events=watch,
            )
            if sol.status < 0:
                raise RuntimeError(f"integration failed at t = {t}: {sol.message}")
            t_new, x = float(sol.t[-1]), sol.y[:, -1].copy()
            if t_new > t:
                segments.append((t, t_new, sol.sol))
            _check_consistent(system, t_new, x, frozen)
            if sol.status == 0:
                t = t_end
                break
            # A terminal event: exactly one event function recorded a time.
            fired = next(e for e, te in zip(watch, sol.t_events, strict=True) if len(te))
            new = _modes_after_event(system, fired, x, frozen)
            events += _mode_changes(t_new, frozen, new, first=fired.subsystem)
            if len(events) > MAX_EVENTS:
                raise RuntimeError(
                    f"more than MAX_EVENTS = {MAX_EVENTS} events by t = {t_new}; "
                    "the trajectory may be Zeno"
                )
            stalled = stalled + 1 if t_new <= t else 0
            if stalled > _STALL_FACTOR * system.n_c + 3:
                raise RuntimeError(
                    f"event loop without progress at t = {t_new} (modes {new.tolist()})"
                )
            modes, t = new, t_new
    x = x[: model.n_x].copy()
    x.setflags(write=False)
    return ReferenceSolution(t_final, x, tuple(events), tuple(segments))


# -- input checks ----------------------------------------------------------------------


def _vector(v, n: int, name: str) -> np.ndarray:
    # Exactly (n,): a 2-D array here is a trajectory given where a point was meant.
    return as_vector(v, n, name, flatten=False)


def _controls(u, n_u: int) -> np.ndarray:
    """Controls as an (N, n_u) array, one row per equal interval."""
    if u is None:
        return np.zeros((1, n_u))
    try:
        arr = np.asarray(u, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"u: expected numbers, got {type(u).__name__}") from err
    if arr.ndim <= 1:
        arr = _vector(arr, n_u, "u").reshape(1, n_u)
    if arr.ndim != 2 or arr.shape[1] != n_u or arr.shape[0] < 1:
        raise ValueError(f"u: expected shape ({n_u},) or (N, {n_u}) with N >= 1, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("u: entries must be finite")
    return arr
