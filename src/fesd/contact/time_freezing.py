r"""The time-freezing reformulation of a `ContactModel` (the reformulation layer of `fesd.contact`).

A system with state jumps (impacts) becomes a Filippov system in the
augmented state ``x = (q, v, s, t)``, which FESD integrates without any
special treatment [TF-CSL, TF-CLS]. ``t`` is the *physical* time, a state
(the clock); the integration variable ``tau`` is the *numerical* time.
Outside the obstacles the clock runs, ``t' = 1``, and the body moves as in
the unconstrained dynamics; where an impact has to happen, auxiliary
dynamics take over while the clock stands still, ``t' = 0``, and carry the
velocity from its pre-impact to its post-impact value. Read at equal
physical time, the trajectory jumps; in numerical time it is continuous
and only its derivative switches.

fesd's variant keeps the configuration ``q`` frozen during every auxiliary
phase (so positions are exact whatever the shape of the gap functions or
the coupling of contacts through ``M``) and carries the penetration by one
extra state per contact, the *virtual depth* ``s_i`` (zero outside
impacts). Contact ``i`` is switched by

    c_i = f_c,i(q) + s_i,

and, for an inelastic contact (or an elastic one with ``elastic="switched"``),
also by its normal velocity ``v_n,i = J_n,i^T v``;
a contact with friction also by its tangential velocity ``v_t,i = J_t,i^T v``.
With the set-valued steps ``alpha`` of these switching functions (1 where
positive, 0 where negative) the right-hand side is, written as a
`fesd.FilippovModel` in step form [HEAV],

    x' = prod_i alpha_c,i f_free + sum_i (1 - alpha_c,i) f_aux,i,
    f_free = (v, M^{-1} f_v, 0, 1).

Per contact with ``w_i = J_n,i^T M^{-1} J_n,i`` and ``sigma_i = 2 alpha_t,i - 1``
(the sign of ``v_t,i``; ``0`` without friction):

* **Elastic** (``e_i > 0``): a damped linear oscillator in ``(s_i, v_n,i)``,

      s_i' = v_n,i,
      v' = M^{-1} (J_n,i phi_i - mu_i sigma_i J_t,i kappa_i) / w_i,
      phi_i = -k s_i - d v_n,i,   kappa_i = -k s_i >= 0,

  so that ``v_n,i'' = -k s_i - d v_n,i`` exactly. From ``s_i = 0``,
  ``v_n,i = v^- < 0`` it returns to ``s_i = 0`` after half a damped period,
  ``tau_imp = pi / omega_d``, with ``v_n,i = -e v^-`` (Newton's law), if

      zeta = -ln(e) / sqrt(pi^2 + ln(e)^2),   omega_d = pi / tau_imp,
      omega = omega_d / sqrt(1 - zeta^2),     k = omega^2,   d = 2 zeta omega,

  because the half-period decay of the oscillator is ``exp(-zeta pi / sqrt(1 - zeta^2)) = e``.
  ``tau_imp`` (`TimeFreezingOptions.impact_duration`) is the numerical time
  one impact takes, whatever ``v^-``; it changes nothing in physical time.
  Friction acts with the spring force ``kappa_i >= 0``, whose integral over
  the impact is the whole normal impulse (``int d v_n,i dtau = d [s_i] = 0``),
  so the tangential impulse is ``mu_i`` times the normal one, or less if
  ``v_t,i`` reaches zero (it sticks: a sliding mode on ``v_t,i = 0``).
  That is Newton's law with Coulomb friction where ``J_n,i^T M^{-1} J_t,i = 0``
  (normal and tangent decoupled); otherwise the friction impulse also
  changes ``v_n,i``. An elastic contact cannot rest: a body coming to rest
  by ever smaller bounces (Zeno) needs infinitely many impacts.

* **Elastic, switched** (`TimeFreezingOptions.elastic` ``= "switched"``):
  the normal velocity is one more switching function, ``s_i' = v_n,i`` and

      v' = M^{-1} (J_n,i - mu_i sigma_i J_t,i) a ((1 - alpha_n,i) + e_i^2 alpha_n,i) / w_i,

  compression at the rate ``a``, restitution at ``e_i^2 a``: ``s_i`` is back
  at zero when ``v_n^2 / (2 e^2 a) = (v^-)^2 / (2 a)``, i.e. ``v_n,i = -e_i v^-``,
  after the numerical time ``(1 + 1/e_i) |v^-| / a``. Piecewise polynomial,
  so FESD integrates it exactly; its switches are transversal crossings.

* **Inelastic** (``e_i = 0``): with ``a`` = `TimeFreezingOptions.aux_acceleration`
  and ``rho`` = `TimeFreezingOptions.depth_rate`,

      A (v_n,i < 0):  s_i' = -rho,  v' = M^{-1} (J_n,i - mu_i sigma_i J_t,i) a / w_i,
      B (v_n,i > 0):  s_i' = +rho,  v' = 0,

  i.e. ``(1 - alpha_n,i) A + alpha_n,i B``. An impact with ``v_n,i = v^- < 0``
  pushes ``v_n,i`` up at the rate ``a`` while the virtual depth grows
  (``A``, numerical time ``|v^-| / a``); at ``v_n,i = 0`` the depth returns at
  the same rate (``B``, the same time again), and at ``c_i = 0`` the body is
  on the surface with ``v_n,i = 0``. The velocity jump is the Darboux–Keller
  impulse process with Coulomb friction, ``dv/dP = M^{-1}(J_n - mu sigma J_t)``
  up to ``v_n = 0``; for decoupled contacts
  ``v_t^+ = v_t^- - sign(v_t^-) min(|v_t^-|, mu |v^-|)``. Persistent contact is
  the sliding mode on ``c_i = 0``, ``v_n,i = 0`` with ``alpha_n,i = 1/2``
  (``s_i' = 0``) and ``alpha_c,i`` such that ``v_n,i' = 0``: the clock then
  runs at the rate ``alpha_c,i < 1`` and, read in physical time, the normal
  contact force is ``(1 - alpha_c,i) a / (2 w_i alpha_c,i)``, the friction
  force ``mu_i`` times it: Coulomb's law (sliding, or sticking as the sliding
  mode on ``v_t,i = 0``). Lift-off is the exit from that sliding mode.
  ``a`` and ``rho`` change nothing in physical time, only how much
  numerical time impacts (``2 |v^-| / a``) and contact phases (a factor
  ``1 / alpha_c``) take.

Every mode change (impact start, the end of its compression, landing,
sticking, lift-off) is a change of the active set of a switching function,
so FESD places it on an element boundary; in particular the end of an
impact is not hidden in a degenerate step of ``c_i`` (as it is when the
normal velocity is the only thing that moves while ``f_c = 0``).

References
----------
[TF-CSL] A. Nurkanović, T. Sartor, S. Albrecht, M. Diehl, "A time-freezing
approach for numerical optimal control of nonsmooth differential equations
with state jumps", IEEE Control Systems Letters 5(2):439–444, 2021.

[TF-CLS] A. Nurkanović, S. Albrecht, B. Brogliato, M. Diehl, "The
time-freezing reformulation for numerical optimal control of complementarity
Lagrangian systems with state jumps", Automatica 158:111295, 2023.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd._validate import check_bool, check_positive, check_symbols, symbol_ids
from fesd.contact.model import ContactModel
from fesd.model import FilippovModel, as_column

__all__ = [
    "ELASTIC_MODELS",
    "SwitchRole",
    "TimeFreezing",
    "TimeFreezingOptions",
    "elastic_constants",
]

#: Auxiliary dynamics of elastic impacts (`TimeFreezingOptions.elastic`).
ELASTIC_MODELS = ("oscillator", "switched")


@dataclass(frozen=True)
class TimeFreezingOptions:
    """Constants of the auxiliary dynamics (none of them changes the physical solution).

    Parameters
    ----------
    impact_duration : float
        Numerical time ``tau_imp`` of one elastic impact (> 0), in the model's
        time unit; the oscillator's stiffness and damping follow from it and
        from ``e`` (see `elastic_constants`).
    aux_acceleration : float
        ``a`` (> 0): normal acceleration of an inelastic impact's auxiliary
        dynamics, in the model's units of ``v`` per time unit. An impact with
        normal velocity ``v^-`` takes the numerical time ``2 |v^-| / a``; in
        persistent contact the clock runs at ``alpha_c = a / (a + 2 |b|)``
        for a free normal acceleration ``b``.
    depth_rate : float
        ``rho`` (> 0): rate of the virtual depth ``s`` during an inelastic
        impact, in the units of the gap per time unit.
    speed_of_time : bool
        Add a control ``s_time > 0`` (the last entry of ``u``) that
        multiplies the whole right-hand side: the speed of numerical time,
        with which optimal control keeps its control grid equidistant in
        physical time.
    elastic : str
        Auxiliary dynamics of elastic contacts: ``"oscillator"`` (default, the
        damped oscillator above) or ``"switched"``: ``s_i' = v_n,i`` with the
        normal acceleration ``a`` while ``v_n,i < 0`` and ``e_i^2 a`` while
        ``v_n,i > 0`` (one more switching function per elastic contact, its
        normal velocity). The switched impact is piecewise polynomial, so FESD
        integrates it exactly, and every switch in it is a transversal
        crossing; it takes the numerical time ``(1 + 1/e) |v^-| / a``.
    """

    impact_duration: float = 1.0
    aux_acceleration: float = 10.0
    depth_rate: float = 1.0
    speed_of_time: bool = False
    elastic: str = "oscillator"

    def __post_init__(self) -> None:
        for name in ("impact_duration", "aux_acceleration", "depth_rate"):
            check_positive(name, getattr(self, name))
        check_bool("speed_of_time", self.speed_of_time)
        if self.elastic not in ELASTIC_MODELS:
            raise ValueError(
                f"elastic: expected one of {list(ELASTIC_MODELS)}, got {self.elastic!r}"
            )


def elastic_constants(e: float, impact_duration: float) -> tuple[float, float]:
    """Stiffness ``k`` and damping ``d`` of the elastic auxiliary oscillator.

    ``s'' + d s' + k s = 0`` from ``s = 0``, ``s' = v^- < 0`` returns to
    ``s = 0`` after ``impact_duration`` with ``s' = -e v^-``:
    ``zeta = -ln(e) / sqrt(pi^2 + ln(e)^2)``, ``omega_d = pi / impact_duration``,
    ``omega = omega_d / sqrt(1 - zeta^2)``, ``k = omega^2``, ``d = 2 zeta omega``.

    Parameters
    ----------
    e : float
        Coefficient of restitution in ``(0, 1]``.
    impact_duration : float
        Numerical time of one impact (> 0).
    """
    if not 0.0 < e <= 1.0:
        raise ValueError(f"e: the elastic oscillator needs e in (0, 1], got {e!r}")
    check_positive("impact_duration", impact_duration)
    log_e = math.log(e)
    zeta = -log_e / math.hypot(math.pi, log_e)
    omega_d = math.pi / impact_duration
    omega = omega_d / math.sqrt(1.0 - zeta * zeta)
    return omega * omega, 2.0 * zeta * omega


@dataclass(frozen=True)
class SwitchRole:
    """What switching function ``index`` of the reformulated model is.

    ``kind`` is ``"gap"`` (``c_i = f_c,i + s_i``), ``"normal"`` (``v_n,i``)
    or ``"tangent"`` (``v_t,i``, tangent direction ``direction`` of a
    contact in space) of contact ``contact``.
    """

    index: int
    contact: int
    kind: str
    direction: int = 0


def _options(options: TimeFreezingOptions | None, kwargs: dict) -> TimeFreezingOptions:
    """``options`` (default ones if None) with the fields in ``kwargs`` replaced."""
    if options is not None and not isinstance(options, TimeFreezingOptions):
        raise ValueError(f"options: expected TimeFreezingOptions, got {type(options).__name__}")
    opts = options or TimeFreezingOptions()
    if kwargs:
        known = set(TimeFreezingOptions.__dataclass_fields__)
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ValueError(
                f"{unknown[0]}: not an option of the time-freezing reformulation "
                f"(expected one of {sorted(known)})"
            )
        opts = TimeFreezingOptions(**{**opts.__dict__, **kwargs})
    return opts


def _running_costs(quadrature: ca.SX, model: ContactModel) -> ca.SX:
    """``quadrature`` as a column of at least one expression in ``q, v, u, p``."""
    lagrange = as_column(quadrature, "quadrature")
    if lagrange.numel() == 0:
        raise ValueError("quadrature: expected at least one running cost, got none")
    allowed = symbol_ids(ca.vertcat(model.q, model.v, model.u, model.p))
    check_symbols("quadrature", lagrange, allowed, "q, v, u or p")
    return lagrange


class TimeFreezing:
    """The time-freezing reformulation of a `ContactModel` into a `fesd.FilippovModel`.

    Parameters
    ----------
    model : ContactModel
    options : TimeFreezingOptions, optional
    quadrature : SX, shape (n_ell,), optional
        Running costs ``L(q, v, u, p)`` integrated over *physical* time as more
        states ``ell`` (``ell' = L`` in free motion and in contact, ``0``
        during impacts), for optimal control.
    numerical_time : bool
        Add the numerical time ``tau`` as the last state, ``tau' = 1`` in
        every mode and whatever the speed of time: optimal control compares
        it with the clock at control-interval boundaries.
    **kwargs
        Fields of `TimeFreezingOptions` by name.

    Attributes
    ----------
    filippov : FilippovModel
        The reformulated model, state ``x = (q, v, s, t[, ell][, tau])``, controls
        ``(u[, s_time])``, parameters ``p``; written with steps, so both
        ``"heaviside"`` and ``"stewart"`` (which enumerates its ``2^m``
        regions, ``m = len(roles)``) can step it.
    roles : tuple of SwitchRole
        The meaning of every switching function, in order.
    """

    def __init__(
        self,
        model: ContactModel,
        options: TimeFreezingOptions | None = None,
        *,
        quadrature: ca.SX | None = None,
        numerical_time: bool = False,
        **kwargs,
    ) -> None:
        if not isinstance(model, ContactModel):
            raise ValueError(f"model: expected a ContactModel, got {type(model).__name__}")
        opts = _options(options, kwargs)
        self.contact = model
        self.options = opts
        n_c = model.n_c
        s = ca.SX.sym("s", n_c)
        t = ca.SX.sym("t")
        parts = [model.q, model.v, s, t]
        self._has_quadrature = quadrature is not None
        lagrange = None if quadrature is None else _running_costs(quadrature, model)
        self._n_quadrature = 0 if lagrange is None else int(lagrange.numel())
        if lagrange is not None:
            parts.append(ca.SX.sym("ell", self._n_quadrature))
        self._has_tau = check_bool("numerical_time", numerical_time)
        self.tau = ca.SX.sym("tau") if self._has_tau else None
        if self.tau is not None:
            parts.append(self.tau)
        x = ca.vertcat(*parts)
        self.s, self.t = s, t
        u = model.u
        self.speed = None
        if opts.speed_of_time:
            self.speed = ca.SX.sym("s_time")
            u = ca.vertcat(u, self.speed)

        f_free = ca.vertcat(model.v, ca.solve(model.M, model.f_v), ca.SX.zeros(n_c), ca.SX(1))
        if lagrange is not None:
            f_free = ca.vertcat(f_free, lagrange)
        if self.tau is not None:
            f_free = ca.vertcat(f_free, ca.SX(0))
        n_x = int(x.numel())

        c_list: list[ca.SX] = []
        roles: list[SwitchRole] = []
        alphas: list[ca.SX] = []
        free_weight, aux_sum = self._contact_fields(c_list, roles, alphas, s, n_x)
        f = free_weight * f_free + aux_sum
        if self.speed is not None:
            f = self.speed * f
        if self.tau is not None:
            # tau' = 1: the free field and the auxiliary ones above have zeros there.
            f = f + ca.vertcat(ca.SX.zeros(n_x - 1), ca.SX(1))
        self.roles = tuple(roles)
        self.filippov = FilippovModel(
            x,
            c=ca.vertcat(*c_list),
            alpha=ca.vertcat(*alphas),
            f=f,
            u=u,
            p=model.p,
            name=f"{model.name} (time-freezing)",
        )

    # -- construction -----------------------------------------------------------

    def _contact_fields(
        self, c_list: list, roles: list, alphas: list, s: ca.SX, n_x: int
    ) -> tuple[ca.SX, ca.SX]:
        """Switching functions of every contact (appended to ``c_list``, ``roles``,
        ``alphas``); returns the weight of the free field (the product of the
        gap steps) and the sum of the auxiliary fields, each weighted by its
        contact's gap step."""
        model, opts = self.contact, self.options
        v_n = model.normal_velocity()
        v_t = model.tangent_velocity()
        free_weight = ca.SX(1)
        aux_sum = ca.SX.zeros(n_x)
        self._impact_constants: list[tuple[float, float]] = []
        for i in range(model.n_c):
            alpha_c = self._switch(c_list, roles, alphas, model.f_c[i] + s[i], i, "gap")
            alpha_n = None
            if not model.elastic[i] or opts.elastic == "switched":
                alpha_n = self._switch(c_list, roles, alphas, v_n[i], i, "normal")
            # sum_j sigma_j J_t,j: the friction direction, sigma_j = 2 alpha_t,j - 1
            # the set-valued sign of the tangential velocity v_t,j (per direction).
            slip = ca.SX.zeros(model.n_q)
            if model.friction[i] and model.J_t is not None:
                for j, col in enumerate(model.tangent_columns(i)):
                    alpha_t = self._switch(c_list, roles, alphas, v_t[col], i, "tangent", j)
                    slip = slip + (2 * alpha_t - 1) * model.J_t[:, col]
            aux = self._aux_field(i, s, v_n[i], slip, alpha_n, n_x)
            free_weight = free_weight * alpha_c
            aux_sum = aux_sum + (1 - alpha_c) * aux
        return free_weight, aux_sum

    @staticmethod
    def _switch(c_list, roles, alphas, expr, contact: int, kind: str, direction: int = 0) -> ca.SX:
        suffix = f"{contact}" if kind != "tangent" else f"{contact}_{direction}"
        alpha = ca.SX.sym(f"alpha_{kind}{suffix}")
        roles.append(SwitchRole(len(c_list), contact, kind, direction))
        c_list.append(expr)
        alphas.append(alpha)
        return alpha

    def _aux_field(self, i: int, s: ca.SX, v_n: ca.SX, slip: ca.SX, alpha_n, n_x: int) -> ca.SX:
        model, opts = self.contact, self.options
        n_q, n_c = model.n_q, model.n_c
        J_n = model.J_n[:, i]
        w = ca.mtimes(J_n.T, ca.solve(model.M, J_n))
        s_rate = ca.SX.zeros(n_c)
        if model.elastic[i] and opts.elastic == "switched":
            # Compression at the rate a, restitution at e^2 a: s returns to 0
            # with v_n^2 / (2 e^2 a) = (v^-)^2 / (2 a), i.e. v_n = -e v^-.
            self._impact_constants.append((math.nan, math.nan))
            a, e2 = opts.aux_acceleration, float(model.e[i]) ** 2
            rate = a * ((1 - alpha_n) + e2 * alpha_n)
            dv = ca.solve(model.M, (J_n - model.mu[i] * slip) * rate) / w
            s_rate[i] = v_n
        elif model.elastic[i]:
            k, d = elastic_constants(float(model.e[i]), opts.impact_duration)
            self._impact_constants.append((k, d))
            spring = -k * s[i]
            force = J_n * (spring - d * v_n) - model.mu[i] * slip * spring
            dv = ca.solve(model.M, force) / w
            s_rate[i] = v_n
        else:
            self._impact_constants.append((math.nan, math.nan))
            a, rho = opts.aux_acceleration, opts.depth_rate
            force = (J_n - model.mu[i] * slip) * a
            dv = (1 - alpha_n) * ca.solve(model.M, force) / w
            s_rate[i] = rho * (2 * alpha_n - 1)
        parts = [ca.SX.zeros(n_q), dv, s_rate, ca.SX(0)]
        if self._has_quadrature:
            parts.append(ca.SX.zeros(self._n_quadrature))
        if self._has_tau:
            parts.append(ca.SX(0))
        out = ca.vertcat(*parts)
        assert out.numel() == n_x
        return out

    # -- the augmented state ----------------------------------------------------

    @property
    def n_x(self) -> int:
        return self.filippov.n_x

    @property
    def q_slice(self) -> slice:
        return slice(0, self.contact.n_q)

    @property
    def v_slice(self) -> slice:
        n = self.contact.n_q
        return slice(n, 2 * n)

    @property
    def s_slice(self) -> slice:
        n = 2 * self.contact.n_q
        return slice(n, n + self.contact.n_c)

    @property
    def clock_index(self) -> int:
        """Index of the physical time ``t`` in the augmented state."""
        return 2 * self.contact.n_q + self.contact.n_c

    @property
    def quadrature_slice(self) -> slice | None:
        """Indices of ``ell`` (the physical-time integrals of ``quadrature``), or None."""
        if not self._has_quadrature:
            return None
        return slice(self.clock_index + 1, self.clock_index + 1 + self._n_quadrature)

    @property
    def tau_index(self) -> int | None:
        """Index of the numerical time ``tau`` (the last state), or None."""
        return self.n_x - 1 if self._has_tau else None

    def x0(self, q0, v0, *, t0: float = 0.0, p=None) -> np.ndarray:
        """The augmented initial state ``(q0, v0, 0, t0[, 0][, 0])`` (checked by
        `ContactModel.check_state`)."""
        q0, v0 = self.contact.check_state(q0, v0, p)
        parts = [q0, v0, np.zeros(self.contact.n_c), [float(t0)]]
        if self._has_quadrature:
            parts.append(np.zeros(self._n_quadrature))
        if self._has_tau:
            parts.append([0.0])
        return np.concatenate(parts)

    def impact_constants(self, contact: int) -> tuple[float, float]:
        """``(k, d)`` of an elastic contact's oscillator (NaN for an inelastic or switched one)."""
        return self._impact_constants[contact]

    def region_signs(self) -> np.ndarray:
        """Sign pattern of every basic region of `filippov`, shape (2^m, m).

        Row ``r`` is the sign of every switching function in region ``r`` (the
        order in which the step-form model enumerates them and `fesd.SimResult.theta`
        reports their weights).
        """
        return np.asarray(self.filippov.subsystems[0].S)

    def __repr__(self) -> str:
        return (
            f"TimeFreezing({self.contact.name!r}, n_x={self.n_x}, "
            f"switching functions={len(self.roles)})"
        )
