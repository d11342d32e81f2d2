"""Event-driven reference solutions of contact models, independent of time-freezing and FESD.

A referee for `fesd.contact`: it shares nothing with the time-freezing
reformulation or FESD but the `ContactModel` (its CasADi expressions). It
integrates the physical dynamics in physical time between events with
`scipy.integrate.solve_ivp` (DOP853, dense output) and locates the events
as roots of their event functions:

* a free contact's gap ``f_c,i(q)`` reaches zero while closing: an impact;
* in persistent contact, the normal force ``lambda_n,i`` reaches zero:
  lift-off;
* a sliding contact's tangential velocity ``v_t,i`` reaches zero: it sticks
  or slides back (Coulomb's law decides);
* a sticking contact's friction force reaches the cone, ``|lambda_t,i| =
  mu_i lambda_n,i``: it starts to slide.

In a mode (the set ``K`` of contacts in persistent contact, and for each of
them sliding with direction ``sigma_k = sign(v_t,k)`` or sticking) the
contact forces are the *equivalent control*: the forces that keep the
constraints, ``d/dt (J_n,k^T v) = 0`` for ``k in K`` and ``d/dt (J_t,k^T v) = 0``
for sticking ``k``, from

    M v' = f_v + sum_K (J_n,k lambda_n,k + J_t,k lambda_t,k),
    lambda_t,k = -mu_k sigma_k lambda_n,k   (sliding),

a linear system in the unknown forces. After an event the new mode is the
first consistent one (forces ``lambda_n >= 0``, closing accelerations of
released contacts ``>= 0``, sticking forces inside the friction cone, a
sliding direction that the tangential acceleration keeps).

The impact law at an impact of contact ``i`` (velocity ``v^-``, normal
velocity ``v_n^- < 0``) is the Darboux–Keller impulse process with
Coulomb friction, ``dv/dP = M^{-1} (J_n - mu sigma J_t)`` in the normal
impulse ``P`` (sticking, when ``v_t`` reaches zero, if the impulse ratio
that keeps ``v_t = 0`` is inside the cone). The configuration is fixed
during an impact, so the process is piecewise linear in ``P`` and is solved
exactly. It ends at ``v_n = 0`` when ``e_i = 0``; when ``e_i > 0`` the total
impulse is ``(1 + e_i)`` times that of the compression (for contacts whose
normal and tangent are decoupled by ``M``, ``J_n^T M^{-1} J_t = 0``, this is
Newton's law ``v_n^+ = -e v_n^-``; elastic contacts with friction must be
decoupled). An inelastic contact then is in persistent contact if its
normal force is positive. Impacts at several contacts at once are not
supported.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from fesd._validate import as_vector, check_int, check_positive
from fesd.contact.model import ContactModel
from fesd.numeric import NumericFunction

__all__ = [
    "REFERENCE_EVENT_KINDS",
    "ContactReference",
    "ContactReferenceEvent",
    "contact_reference",
]

#: Kinds of `ContactReferenceEvent`.
REFERENCE_EVENT_KINDS = ("impact", "contact", "lift_off", "stick", "slip")
#: More events than this are reported as Zeno behaviour (ever shorter bounces).
MAX_EVENTS = 2000

# |v_n| and |v_t| below this (relative to the velocity scale) count as zero
# at an event, and forces below it (relative to the force scale) as zero.
_ZERO = 1e-9
# DOP853 cannot honour a relative tolerance below this.
_MIN_RTOL = 100 * np.finfo(float).eps

FREE, CONTACT = 0, 1
STICK = 0


@dataclass(frozen=True, eq=False)
class ContactReferenceEvent:
    """One event of the reference solution.

    Attributes
    ----------
    t : float
        Physical time.
    contact : int
    kind : str
        One of `REFERENCE_EVENT_KINDS`: ``"impact"`` (the velocity jumps),
        ``"contact"`` (persistent contact begins, right after an inelastic
        impact), ``"lift_off"``, ``"stick"`` (a tangent direction comes to
        rest and stays), ``"slip"`` (a sticking direction starts to slide,
        or a sliding one reverses).
    v_before, v_after : ndarray, shape (n_q,)
        Velocities just before and after (equal except at impacts).
    direction : int
        For ``"stick"`` and ``"slip"``: the tangent direction (0, or 0 and 1
        for a contact in space); 0 otherwise.
    """

    t: float
    contact: int
    kind: str
    v_before: np.ndarray
    v_after: np.ndarray
    direction: int = 0


@dataclass(frozen=True, eq=False)
class ContactReference:
    """The result of `contact_reference`.

    Attributes
    ----------
    t_final : float
    q_final, v_final : ndarray, shape (n_q,)
    events : tuple of ContactReferenceEvent
        In time order.
    """

    t_final: float
    q_final: np.ndarray
    v_final: np.ndarray
    events: tuple[ContactReferenceEvent, ...]
    _segments: tuple[tuple[float, float, Callable[[float], np.ndarray]], ...]
    n_q: int

    def event_times(self, kind: str | None = None, contact: int | None = None) -> np.ndarray:
        """Times of the events of one kind and/or one contact (all by default)."""
        if kind is not None and kind not in REFERENCE_EVENT_KINDS:
            raise ValueError(f"kind: expected one of {list(REFERENCE_EVENT_KINDS)}, got {kind!r}")
        return np.array(
            [
                ev.t
                for ev in self.events
                if (kind is None or ev.kind == kind) and (contact is None or ev.contact == contact)
            ],
            dtype=float,
        )

    def impacts(self) -> tuple[ContactReferenceEvent, ...]:
        return tuple(ev for ev in self.events if ev.kind == "impact")

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(q, v)`` at physical time ``t``; at an impact time, the state after it."""
        if not 0.0 <= t <= self.t_final:
            raise ValueError(f"t: expected a time in [0, {self.t_final}], got {t!r}")
        for t0, t1, sol in reversed(self._segments):
            if t0 <= t <= t1:
                y = sol(t)
                return y[: self.n_q].copy(), y[self.n_q :].copy()
        raise ValueError(f"t: no segment covers {t}")  # pragma: no cover - segments tile [0, T]


class _Contacts:
    """Numeric functions of a `ContactModel` and the equivalent control of a mode.

    A mode is ``normal`` (per contact: `FREE` or `CONTACT`) and ``tangent``
    (per tangent direction, i.e. column of ``J_t``: ``+1``/``-1`` sliding
    with that sign of ``v_t``, `STICK`); directions of frictionless contacts
    are ignored.
    """

    def __init__(self, model: ContactModel) -> None:
        self.model = model
        q, v, u, p = model.q, model.v, model.u, model.p
        n_c = model.n_c
        J_t = model.J_t if model.J_t is not None else ca.SX.zeros(model.n_q, n_c)
        v_n = ca.mtimes(model.J_n.T, v)
        v_t = ca.mtimes(J_t.T, v)
        # d/dt (J^T v) = J^T v' + (d(J^T v)/dq) v: the second term, the curvature.
        d_n = ca.mtimes(ca.jacobian(v_n, q), v)
        d_t = ca.mtimes(ca.jacobian(v_t, q), v)
        self._fn = NumericFunction(
            ca.Function(
                "contact_terms",
                [q, v, u, p],
                [model.M, model.f_v, model.f_c, model.J_n, J_t, d_n, d_t],
            ),
            keep_shape=True,
        )
        self.mu = model.mu
        self.e = model.e
        self.n_q, self.n_c = model.n_q, n_c
        self.n_dir = int(J_t.shape[1])
        # Tangent directions (columns of J_t) of every contact with friction.
        self.cols = [model.tangent_columns(i) if model.mu[i] > 0 else [] for i in range(n_c)]
        self.u = np.zeros(model.n_u)
        self.p = np.zeros(model.n_p)

    def terms(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
        M, f_v, g, J_n, J_t, d_n, d_t = self._fn(q, v, self.u, self.p)
        return M, f_v.ravel(), g.ravel(), J_n, J_t, d_n.ravel(), d_t.ravel()

    def solve_mode(self, y: np.ndarray, normal: np.ndarray, tangent: np.ndarray):
        """``(v', lambda_n, lambda_t)`` of the mode (``lambda_t`` per tangent direction)."""
        q, v = y[: self.n_q], y[self.n_q :]
        M, f_v, _, J_n, J_t, d_n, d_t = self.terms(q, v)
        K = np.flatnonzero(normal == CONTACT)
        lam_n = np.zeros(self.n_c)
        lam_t = np.zeros(self.n_dir)
        if K.size == 0:
            return np.linalg.solve(M, f_v), lam_n, lam_t
        stick = [j for k in K for j in self.cols[k] if tangent[j] == STICK]
        columns, rows, rhs_d = [], [], []
        for k in K:
            col = J_n[:, k].copy()
            for j in self.cols[k]:
                if tangent[j] != STICK:
                    col -= self.mu[k] * tangent[j] * J_t[:, j]
            columns.append(col)
            rows.append(J_n[:, k])
            rhs_d.append(d_n[k])
        for j in stick:
            columns.append(J_t[:, j])
            rows.append(J_t[:, j])
            rhs_d.append(d_t[j])
        B = np.column_stack(columns)
        C = np.vstack(rows)
        MinvB = np.linalg.solve(M, B)
        Minvf = np.linalg.solve(M, f_v)
        z = np.linalg.solve(C @ MinvB, -(C @ Minvf + np.array(rhs_d)))
        lam_n[K] = z[: K.size]
        for m, j in enumerate(stick):
            lam_t[j] = z[K.size + m]
        for k in K:
            for j in self.cols[k]:
                if tangent[j] != STICK:
                    lam_t[j] = -self.mu[k] * tangent[j] * lam_n[k]
        return Minvf + MinvB @ z, lam_n, lam_t

    def rhs(self, y: np.ndarray, normal: np.ndarray, tangent: np.ndarray) -> np.ndarray:
        a, _, _ = self.solve_mode(y, normal, tangent)
        return np.concatenate([y[self.n_q :], a])

    def velocities(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gaps, normal velocities (per contact) and tangential ones (per direction) at ``y``."""
        q, v = y[: self.n_q], y[self.n_q :]
        _, _, g, J_n, J_t, _, _ = self.terms(q, v)
        return g, J_n.T @ v, J_t.T @ v

    def accelerations(self, y, normal, tangent) -> tuple[np.ndarray, np.ndarray]:
        """Normal and tangential accelerations of every contact in the mode."""
        q, v = y[: self.n_q], y[self.n_q :]
        a, _, _ = self.solve_mode(y, normal, tangent)
        _, _, _, J_n, J_t, d_n, d_t = self.terms(q, v)
        return J_n.T @ a + d_n, J_t.T @ a + d_t


def _impact(sys: _Contacts, y: np.ndarray, i: int, scale: float) -> np.ndarray:
    """The velocity after an impact of contact ``i`` (Darboux–Keller with Coulomb friction)."""
    q, v = y[: sys.n_q].copy(), y[sys.n_q :].copy()
    M, _, _, J_n, J_t, _, _ = sys.terms(q, v)
    impulse = _ImpulseProcess(M, J_n[:, i], J_t[:, sys.cols[i]], sys.mu[i], i, scale)
    e = sys.e[i]
    w_nn, W_nt, W_tt = impulse.n @ impulse.Minv @ impulse.n, impulse.W_nt, impulse.W_tt
    if (
        e > 0
        and sys.cols[i]
        and np.max(np.abs(W_nt)) > _ZERO * math.sqrt(w_nn * np.max(np.diag(W_tt)))
    ):
        raise ValueError(
            f"model: the referee's Newton law with friction needs contact {i}'s normal and "
            f"tangent decoupled by M (J_n^T M^-1 J_t = {W_nt} != 0)"
        )
    v_c, P_c = impulse.run(v, None)
    if e == 0:
        return v_c
    v_end, _ = impulse.run(v, (1 + e) * P_c)
    return v_end


class _ImpulseProcess:
    """The impulse process of one contact's impact: the velocity as a function of the
    normal impulse ``P``, with sliding and sticking tangent directions.

    ``n``: the contact's normal direction (column of ``J_n``), ``T``: its tangent
    directions (columns of ``J_t``), ``mu``: its friction coefficient; ``scale``
    sets what counts as a zero velocity.
    """

    def __init__(
        self, M: np.ndarray, n: np.ndarray, T: np.ndarray, mu: float, contact: int, scale: float
    ) -> None:
        self.n, self.T, self.mu, self.contact, self.scale = n, T, mu, contact, scale
        self.Minv = np.linalg.inv(M)
        self.W_nt = T.T @ self.Minv @ n
        self.W_tt = T.T @ self.Minv @ T
        self.n_t = T.shape[1]

    def direction_of(self, v: np.ndarray) -> np.ndarray:
        """dv/dP of the impulse process at ``v``: sliding directions slide, the others
        stick as long as the impulse that keeps them at rest is inside the cone."""
        n, T, Minv, mu = self.n, self.T, self.Minv, self.mu
        v_t = T.T @ v
        sigma = np.sign(v_t) * (np.abs(v_t) > _ZERO * self.scale)
        held = [m for m in range(self.n_t) if sigma[m] == 0]
        while True:
            slide = n - mu * (T @ sigma)
            if not held:
                return Minv @ slide
            # Friction impulses r (per unit normal impulse) that keep v_t = 0 on `held`.
            Th = T[:, held]
            r = np.linalg.solve(Th.T @ Minv @ Th, -(Th.T @ Minv @ slide))
            out = [m for m, rm in zip(held, r, strict=True) if abs(rm) > mu * (1 + 1e-12)]
            if not out:
                return Minv @ (slide + Th @ r)
            for m in out:
                sigma[m] = -np.sign(r[held.index(m)])  # it slips the way the impulse drives it
            held = [m for m in held if m not in out]

    def run(self, v: np.ndarray, P_total: float | None) -> tuple[np.ndarray, float]:
        """Run the impulse process to v_n = 0 (P_total None) or to P_total; return v, P."""
        n, T, scale = self.n, self.T, self.scale
        P = 0.0
        for _ in range(4 * self.n_t + 4):  # each piece ends a slip or the process
            v_n, v_t = n @ v, T.T @ v
            if P_total is None and v_n >= -_ZERO * scale:
                return v, P
            if P_total is not None and P >= P_total * (1 - 1e-15):
                return v, P
            direction = self.direction_of(v)
            rate_n, rate_t = n @ direction, T.T @ direction
            if rate_n <= 0:
                raise ValueError(
                    f"model: the impulse at contact {self.contact} does not open it "
                    "(Painleve-type friction); the referee cannot resolve this impact"
                )
            step = -v_n / rate_n if P_total is None else P_total - P
            for m in range(self.n_t):
                if abs(v_t[m]) > _ZERO * scale and rate_t[m] * v_t[m] < 0:
                    step = min(step, -v_t[m] / rate_t[m])  # v_t,m reaches zero first
            v = v + step * direction
            P += step
            snap = [m for m in range(self.n_t) if abs(T[:, m] @ v) <= _ZERO * scale]
            if snap:
                # Exactly zero, within the rounding of the step.
                Ts = T[:, snap]
                v = v - self.Minv @ Ts @ np.linalg.solve(Ts.T @ self.Minv @ Ts, Ts.T @ v)
        return v, P


def contact_reference(
    model: ContactModel,
    q0,
    v0,
    t_final: float,
    *,
    u=None,
    p=None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    max_events: int = MAX_EVENTS,
) -> ContactReference:
    """Event-driven reference solution of a contact model on ``[0, t_final]`` (physical time).

    Parameters
    ----------
    model : ContactModel
    q0, v0 : array_like, shape (n_q,)
        Initial state (not inside an obstacle).
    t_final : float
        Horizon (> 0).
    u : array_like, shape (n_u,) or (N, n_u), optional
        Controls: constant, or piecewise constant on ``N`` equal intervals
        of ``[0, t_final]``.
    p : array_like, shape (n_p,), optional
    rtol, atol : float
        Tolerances of DOP853 (events are located to the same accuracy).
    max_events : int
        More events than this raise ``RuntimeError`` (Zeno behaviour).

    Returns
    -------
    ContactReference

    Raises
    ------
    ValueError
        Bad arguments (naming them), and impacts the referee cannot resolve
        (simultaneous impulses, Painlevé-type friction, elastic impacts with
        friction whose normal and tangent are coupled by ``M``).
    RuntimeError
        More than ``max_events`` events, or no consistent contact mode.
    """
    if not isinstance(model, ContactModel):
        raise ValueError(f"model: expected a ContactModel, got {type(model).__name__}")
    t_final = check_positive("t_final", t_final)
    rtol = max(check_positive("rtol", rtol), _MIN_RTOL)
    atol = check_positive("atol", atol)
    max_events = check_int("max_events", max_events, 1)
    q0, v0 = model.check_state(q0, v0, p)
    sys = _Contacts(model)
    sys.p = as_vector(np.zeros(0) if p is None else p, model.n_p, "p")
    u_rows = _controls(u, model.n_u)
    grid = np.linspace(0.0, t_final, len(u_rows) + 1)
    n_q, n_c = model.n_q, model.n_c

    y = np.concatenate([q0, v0])
    scale = max(1.0, float(np.max(np.abs(v0))))
    normal = np.full(n_c, FREE)
    tangent = np.zeros(sys.n_dir, dtype=int)
    events: list[ContactReferenceEvent] = []
    segments: list[tuple[float, float, Callable]] = []
    t = 0.0
    sys.u = u_rows[0]
    normal, tangent, y = _settle(sys, t, y, normal, tangent, events, scale, first=True)
    k = 0
    while t < t_final:
        if k + 1 < len(u_rows) and t >= grid[k + 1]:
            k += 1
            sys.u = u_rows[k]
            normal, tangent, y = _settle(sys, t, y, normal, tangent, events, scale)
            continue
        t_end = t_final if k + 1 == len(u_rows) else grid[k + 1]
        fns = _event_functions(sys, normal, tangent)
        mode = (normal, tangent)
        sol = solve_ivp(
            lambda _t, yy, mode=mode: sys.rhs(yy, *mode),
            (t, t_end),
            y,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            events=[f for f, _, _ in fns],
            dense_output=True,
        )
        if sol.status == -1:
            raise RuntimeError(f"contact_reference: integration failed at t = {t}: {sol.message}")
        hit = [(float(te[0]), j) for j, te in enumerate(sol.t_events) if len(te)]
        if not hit:
            segments.append((t, t_end, sol.sol))
            t, y = t_end, sol.y[:, -1]
            continue
        t_hit, j = min(hit)
        y = sol.y_events[j][0].copy()
        segments.append((t, t_hit, sol.sol))
        t = t_hit
        _, contact, kind = fns[j]
        normal, tangent, y = _handle(sys, t, y, normal, tangent, contact, kind, events, scale)
        if len(events) > max_events:
            raise RuntimeError(
                f"contact_reference: more than {max_events} events before t = {t:.12g} "
                "(Zeno behaviour: ever shorter bounces accumulate)"
            )
    y_end = segments[-1][2](t_final) if segments else y
    return ContactReference(
        t_final=t_final,
        q_final=np.asarray(y_end[:n_q], dtype=float).copy(),
        v_final=np.asarray(y_end[n_q:], dtype=float).copy(),
        events=tuple(events),
        _segments=tuple(segments),
        n_q=n_q,
    )


def _event_functions(sys: _Contacts, normal, tangent):
    """Terminal event functions of a mode: ``(fun, contact, (kind, direction))``."""
    out = []

    def make(fun, direction):
        fun.terminal = True
        fun.direction = direction
        return fun

    for i in range(sys.n_c):
        if normal[i] == FREE:
            out.append((make(lambda _t, y, i=i: sys.velocities(y)[0][i], -1.0), i, ("impact", -1)))
            continue
        lift = make(lambda _t, y, i=i: sys.solve_mode(y, normal, tangent)[1][i], -1.0)
        out.append((lift, i, ("lift_off", -1)))
        for j in sys.cols[i]:
            if tangent[j] != STICK:
                s = float(tangent[j])
                stick = make(lambda _t, y, j=j, s=s: s * sys.velocities(y)[2][j], -1.0)
                out.append((stick, i, ("stick", j)))
            else:

                def cone(_t, y, i=i, j=j):
                    _, lam_n, lam_t = sys.solve_mode(y, normal, tangent)
                    return sys.mu[i] * lam_n[i] - abs(lam_t[j])

                out.append((make(cone, -1.0), i, ("slip", j)))
    return out


def _handle(sys, t, y, normal, tangent, contact, kind, events, scale):
    """The state and mode after an event (``kind`` = (name, tangent direction)) at ``contact``."""
    n_q = sys.n_q
    normal, tangent = normal.copy(), tangent.copy()
    if kind[0] == "impact":
        g, v_n, _ = sys.velocities(y)
        if v_n[contact] < -_ZERO * scale:  # else grazing: nothing jumps
            v_before = y[n_q:].copy()
            v_after = _impact(sys, y, contact, scale)
            y = np.concatenate([y[:n_q], v_after])
            events.append(ContactReferenceEvent(t, contact, "impact", v_before, v_after.copy()))
            _, v_n_after, _ = sys.velocities(y)
            for k in np.flatnonzero(normal == CONTACT):
                if v_n_after[k] < -_ZERO * scale:
                    raise ValueError(
                        f"model: the impact at contact {contact} closes contact {k} too; "
                        "simultaneous impulses are not supported by the referee"
                    )
        return _settle(sys, t, y, normal, tangent, events, scale)
    return _settle(sys, t, y, normal, tangent, events, scale, trigger=(contact, kind))


def _settle(sys, t, y, normal, tangent, events, scale, *, first=False, trigger=None):
    """The first consistent mode at ``(t, y)``; records the mode changes as events.

    Candidates for persistent contact: contacts with zero gap and normal
    velocity (an inelastic contact after its impact, or one in contact
    already). Each may be in contact or released; in contact, every
    tangent direction of a contact with friction with ``v_t = 0`` may stick
    or slide either way, one with ``v_t != 0`` slides along ``sign(v_t)``.
    Preference: keep contacts, stick.
    """
    g, v_n, v_t = sys.velocities(y)
    candidates = [
        i
        for i in range(sys.n_c)
        if abs(g[i]) <= _ZERO * max(1.0, scale)
        and abs(v_n[i]) <= _ZERO * scale
        and (normal[i] == CONTACT or sys.e[i] == 0 or first)
    ]
    for combo in itertools.product(*_mode_options(sys, candidates, v_t, scale)):
        new_n = np.array([c[0] for c in combo])
        new_t = np.zeros(sys.n_dir, dtype=int)
        for i, (_, modes) in enumerate(combo):
            for j, m in zip(sys.cols[i], modes, strict=False):
                new_t[j] = m
        if _excluded_by(trigger, new_n, new_t):
            continue
        if _consistent(sys, y, candidates, new_n, new_t, v_t, scale):
            _record(sys, t, y, normal, tangent, new_n, new_t, events, first)
            return new_n, new_t, y
    raise RuntimeError(f"contact_reference: no consistent contact mode at t = {t:.12g}")


def _mode_options(sys, candidates: list[int], v_t: np.ndarray, scale: float) -> list[list]:
    """Per contact, its possible ``(normal mode, tangent modes)`` in order of preference:
    free only where it is no candidate; else in contact (each tangent direction at
    rest sticking or sliding either way, a moving one sliding on), then free."""
    options: list[list[tuple[int, tuple[int, ...]]]] = []
    for i in range(sys.n_c):
        if i not in candidates:
            options.append([(FREE, ())])
            continue
        per_dir: list[tuple[int, ...]] = []
        for j in sys.cols[i]:
            if abs(v_t[j]) <= _ZERO * scale:
                per_dir.append((STICK, 1, -1))
            else:
                per_dir.append((int(np.sign(v_t[j])),))
        choices = [(CONTACT, modes) for modes in itertools.product(*per_dir)]
        choices.append((FREE, ()))
        options.append(choices)
    return options


def _excluded_by(trigger, new_n: np.ndarray, new_t: np.ndarray) -> bool:
    """Whether the event ``trigger`` (contact, (kind, direction)) rules the mode out:
    after a slip the direction does not stick, after a lift-off the contact is open."""
    if trigger is None:
        return False
    i, (kind, j) = trigger
    if kind == "slip" and new_n[i] == CONTACT and new_t[j] == STICK:
        return True
    return bool(kind == "lift_off" and new_n[i] == CONTACT)


def _consistent(
    sys, y, candidates: list[int], new_n: np.ndarray, new_t: np.ndarray, v_t, scale: float
) -> bool:
    """Whether the mode is consistent at ``y``: contact forces inside the friction cone
    and pushing, free contacts not accelerating into the obstacle, sliding directions
    at rest accelerating the way they slide."""
    a, lam_n, lam_t = sys.solve_mode(y, new_n, new_t)
    force_scale = max(1.0, float(np.max(np.abs(lam_n))))
    acc_n, acc_t = sys.accelerations(y, new_n, new_t)
    tol = 1e-9 * max(force_scale, float(np.max(np.abs(a), initial=1.0)))
    ok = True
    for i in candidates:
        if new_n[i] == CONTACT:
            ok &= lam_n[i] >= -tol
            for j in sys.cols[i]:
                if new_t[j] == STICK:
                    ok &= abs(lam_t[j]) <= sys.mu[i] * lam_n[i] + tol
                elif abs(v_t[j]) <= _ZERO * scale:
                    ok &= new_t[j] * acc_t[j] >= -tol  # slides the way it accelerates
        else:
            ok &= acc_n[i] >= -tol
    return bool(ok)


def _record(sys, t, y, old_n, old_t, new_n, new_t, events, first):
    v = y[sys.n_q :]
    for i in range(sys.n_c):
        kinds: list[tuple[str, int]] = []
        if old_n[i] == FREE and new_n[i] == CONTACT:
            if not first:
                kinds.append(("contact", 0))
            old_dirs = {j: None for j in sys.cols[i]}
        elif old_n[i] == CONTACT and new_n[i] == FREE:
            kinds.append(("lift_off", 0))
            old_dirs = {}
        elif new_n[i] == CONTACT:
            old_dirs = {j: old_t[j] for j in sys.cols[i]}
        else:
            old_dirs = {}
        for m, j in enumerate(sys.cols[i]):
            if j not in old_dirs or old_dirs[j] == new_t[j]:
                continue
            if new_t[j] == STICK:
                kinds.append(("stick", m))
            elif old_dirs[j] is not None:
                kinds.append(("slip", m))
        for kind, m in kinds:
            events.append(ContactReferenceEvent(t, i, kind, v.copy(), v.copy(), m))


def _controls(u, n_u: int) -> np.ndarray:
    if u is None:
        if n_u:
            raise ValueError(f"u: the model has {n_u} controls; give u")
        return np.zeros((1, 0))
    arr = np.asarray(u, dtype=float)
    if arr.ndim <= 1:
        return as_vector(arr, n_u, "u").reshape(1, n_u)
    if arr.ndim != 2 or arr.shape[1] != n_u or arr.shape[0] == 0:
        raise ValueError(f"u: expected shape ({n_u},) or (N, {n_u}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("u: entries must be finite")
    return arr
