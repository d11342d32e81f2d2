"""Simulation of contact models by time-freezing, read back in physical time (an application).

`simulate_contact` reformulates a `ContactModel` (`TimeFreezing`), runs
`fesd.simulate` on the Filippov model in numerical time ``tau`` and maps the
result back (`physical_result`): the trajectory against the clock ``t``
(physical time) as well as against ``tau``, the impacts (where the clock
stood still) with their velocity jumps, and the contact phases of every
contact (free, sliding, sticking) with their start and end times.

Everything is read from the FESD solution's element boundaries and
switching-function steps, so the times are those FESD located: an impact,
a landing, the start of sticking are element boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesd.contact.model import ContactModel
from fesd.contact.time_freezing import TimeFreezing, TimeFreezingOptions
from fesd.results import ACTIVE_THRESHOLD, COLLAPSED_RELATIVE, OcpResult, SimResult
from fesd.simulation import simulate
from fesd.status import Status

__all__ = [
    "PHASE_KINDS",
    "ContactPhase",
    "ContactSimResult",
    "ContactTrajectory",
    "Impact",
    "contact_events",
    "physical_result",
    "simulate_contact",
]

#: The kinds of `ContactPhase`. A frictionless contact in persistent contact is ``"sliding"``.
PHASE_KINDS = ("free", "sliding", "sticking")


@dataclass(frozen=True, eq=False)
class Impact:
    """One impact: a run of elements in which the clock stood still.

    Attributes
    ----------
    t : float
        Physical time of the impact (the clock at its start).
    contacts : tuple of int
        Contacts whose auxiliary dynamics acted.
    tau_start, tau_end : float
        Numerical times at which the impact began and ended.
    v_before, v_after : ndarray, shape (n_q,)
        Velocities before and after: the jump is ``v_after - v_before``.
    q : ndarray, shape (n_q,)
        Configuration during the impact (frozen).
    clock_drift : float
        Largest change of the clock over the impact's boundaries and stage
        points (zero up to rounding: the clock is frozen).
    """

    t: float
    contacts: tuple[int, ...]
    tau_start: float
    tau_end: float
    v_before: np.ndarray
    v_after: np.ndarray
    q: np.ndarray
    clock_drift: float

    @property
    def velocity_jump(self) -> np.ndarray:
        return self.v_after - self.v_before


@dataclass(frozen=True)
class ContactPhase:
    """A maximal time interval in which one contact is in one mode.

    ``kind`` is one of `PHASE_KINDS`; times are physical (``t_*``) and
    numerical (``tau_*``). Phases of a contact are separated by its impacts.
    """

    contact: int
    kind: str
    t_start: float
    t_end: float
    tau_start: float
    tau_end: float


class ContactTrajectory:
    """What a contact simulation and a contact OCP solution read alike.

    A base of `ContactSimResult` and `fesd.contact.ContactOcpResult`, which
    have the fields ``q``, ``v`` (per element boundary), ``impacts`` and
    ``phases``.
    """

    q: np.ndarray
    v: np.ndarray
    impacts: tuple[Impact, ...]
    phases: tuple[ContactPhase, ...]

    @property
    def q_final(self) -> np.ndarray:
        return self.q[-1]

    @property
    def v_final(self) -> np.ndarray:
        return self.v[-1]

    @property
    def impact_times(self) -> np.ndarray:
        return np.array([imp.t for imp in self.impacts], dtype=float)

    def phases_of(self, contact: int, kind: str | None = None) -> tuple[ContactPhase, ...]:
        """The phases of one contact, optionally of one kind."""
        return phases_of(self.phases, contact, kind)


@dataclass(frozen=True, eq=False)
class ContactSimResult(ContactTrajectory):
    """A time-freezing simulation read in physical time.

    Attributes
    ----------
    sim : SimResult
        The FESD simulation of the reformulated model (numerical time).
    time_freezing : TimeFreezing
        The reformulation simulated.
    tau : ndarray, shape (n_el + 1,)
        Numerical time of every element boundary.
    t : ndarray, shape (n_el + 1,)
        Physical time (the clock) there; constant over impacts.
    q, v : ndarray, shape (n_el + 1, n_q)
        Configuration and velocity there.
    impacts : tuple of Impact
    phases : tuple of ContactPhase
        All contacts' phases, ordered by contact, then time.
    """

    sim: SimResult
    time_freezing: TimeFreezing
    tau: np.ndarray
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    impacts: tuple[Impact, ...]
    phases: tuple[ContactPhase, ...]

    @property
    def status(self) -> Status:
        return self.sim.status

    @property
    def message(self) -> str:
        return self.sim.message

    @property
    def t_final(self) -> float:
        """Physical time reached."""
        return float(self.t[-1])

    def summary(self) -> str:
        """Impacts and phases, one line each."""
        lines = [f"status   {self.status}: {self.message}", f"t_final  {self.t_final:.12g}"]
        for imp in self.impacts:
            lines.append(
                f"impact   t = {imp.t:.12g}, contacts {list(imp.contacts)}, "
                f"dv = {np.array2string(imp.velocity_jump, precision=10, separator=', ')}"
            )
        for ph in self.phases:
            lines.append(
                f"contact {ph.contact}  {ph.kind:<9} t = [{ph.t_start:.12g}, {ph.t_end:.12g}]"
            )
        return "\n".join(lines)


def phases_of(
    phases: tuple[ContactPhase, ...], contact: int, kind: str | None = None
) -> tuple[ContactPhase, ...]:
    """The phases of one contact, optionally of one kind (one of `PHASE_KINDS`)."""
    if kind is not None and kind not in PHASE_KINDS:
        raise ValueError(f"kind: expected one of {list(PHASE_KINDS)}, got {kind!r}")
    return tuple(ph for ph in phases if ph.contact == contact and (kind is None or ph.kind == kind))


def simulate_contact(
    model: ContactModel | TimeFreezing,
    q0,
    v0,
    tau_final: float,
    n_steps: int,
    *,
    u=None,
    p=None,
    t0: float = 0.0,
    time_freezing: TimeFreezingOptions | None = None,
    reformulation: str = "heaviside",
    **options,
) -> ContactSimResult:
    """Simulate a contact model over the numerical horizon ``[0, tau_final]``.

    Parameters
    ----------
    model : ContactModel or TimeFreezing
        A contact model (reformulated with ``time_freezing`` options) or its
        reformulation.
    q0, v0 : array_like, shape (n_q,)
        Initial configuration (not inside an obstacle) and velocity.
    tau_final : float
        Numerical horizon (> 0). The physical time reached, `ContactSimResult.t_final`,
        is ``tau_final`` minus the numerical time spent in impacts (and
        less in contact phases, where the clock runs slower).
    n_steps : int
        Integration steps, each with ``n_elements`` finite elements.
    u : array_like, shape (n_u,) or (n_steps, n_u), optional
        Controls of the contact model, constant per step (steps are
        equidistant in numerical time).
    p : array_like, shape (n_p,), optional
    t0 : float
        Physical time at the start.
    time_freezing : TimeFreezingOptions, optional
        Only with a `ContactModel`.
    reformulation : str
        ``"heaviside"`` (default) or ``"stewart"``.
    **options
        Options of `fesd.simulate` by name (``n_stages``, ``n_elements``,
        ``scheme``, ``comp_tol``, ...).

    Returns
    -------
    ContactSimResult

    Raises
    ------
    ValueError
        As `ContactModel.check_state` (an initial state inside an
        obstacle, ``M(q0)`` not positive definite) and `fesd.simulate`.
    """
    if isinstance(model, TimeFreezing):
        if time_freezing is not None:
            raise ValueError(
                "time_freezing: options belong to the reformulation; pass a ContactModel "
                "with time_freezing=..., or a TimeFreezing built with them"
            )
        tf = model
    elif isinstance(model, ContactModel):
        tf = TimeFreezing(model, time_freezing)
    else:
        raise ValueError(
            f"model: expected a ContactModel or TimeFreezing, got {type(model).__name__}"
        )
    if tf.options.speed_of_time:
        raise ValueError(
            "model: a reformulation with speed_of_time=True is for optimal control; "
            "simulate one without it"
        )
    x0 = tf.x0(q0, v0, t0=t0, p=p)
    sim = simulate(
        tf.filippov, x0, tau_final, n_steps, u=u, p=p, reformulation=reformulation, **options
    )
    return physical_result(tf, sim)


def _steps(sim: SimResult | OcpResult, S: np.ndarray) -> np.ndarray:
    """Steps ``alpha_j`` of every switching function at every stage, shape (n_el, n_s, m).

    The weight of the regions where ``c_j > 0``: for the Heaviside
    reformulation exactly ``alpha_j``, for Stewart's the same marginal.
    """
    return np.einsum("nsr,rj->nsj", sim.theta, (S > 0).astype(float))


def physical_result(tf: TimeFreezing, sim: SimResult) -> ContactSimResult:
    """Map a `fesd.simulate` result of ``tf.filippov`` back to physical time."""
    x = sim.x
    impacts, phases = contact_events(tf, sim)
    return ContactSimResult(
        sim=sim,
        time_freezing=tf,
        tau=np.asarray(sim.t, dtype=float),
        t=x[:, tf.clock_index].copy(),
        q=x[:, tf.q_slice].copy(),
        v=x[:, tf.v_slice].copy(),
        impacts=impacts,
        phases=phases,
    )


def contact_events(
    tf: TimeFreezing, result: SimResult | OcpResult
) -> tuple[tuple[Impact, ...], tuple[ContactPhase, ...]]:
    """The impacts and contact phases of a simulation or optimal control solution.

    ``result`` is a `fesd.SimResult` or `fesd.OcpResult` of ``tf.filippov``:
    read are its element boundaries ``t, x``, lengths ``h``, stage states
    ``x_stages`` and Filippov weights ``theta``.
    """
    x = result.x
    clock = x[:, tf.clock_index]
    tau = np.asarray(result.t, dtype=float)
    steps = _steps(result, tf.region_signs())
    gap = [r.index for r in tf.roles if r.kind == "gap"]
    tangent: dict[int, list[int]] = {}
    for r in tf.roles:
        if r.kind == "tangent":
            tangent.setdefault(r.contact, []).append(r.index)
    touching = 1.0 - steps[:, :, gap]  # (n_el, n_s, n_c): weight of contact i's aux dynamics
    free = np.prod(steps[:, :, gap], axis=2)  # weight of the free dynamics (the clock's rate)
    h = np.asarray(result.h, dtype=float)
    live = h > COLLAPSED_RELATIVE * float(np.max(h, initial=0.0))
    frozen = live & (np.max(free, axis=1, initial=0.0) <= ACTIVE_THRESHOLD)

    impacts: list[Impact] = []
    impact_of = np.full(len(h), -1)
    n = 0
    while n < len(h):
        if not frozen[n]:
            n += 1
            continue
        start = n
        while n < len(h) and (frozen[n] or not live[n]):
            n += 1
        end = n  # boundaries start .. end
        run = slice(start, end)
        contacts = tuple(
            int(i) for i in np.flatnonzero(np.max(touching[run], axis=(0, 1)) > ACTIVE_THRESHOLD)
        )
        stage_clock = result.x_stages[run, :, tf.clock_index]
        drift = max(
            float(np.max(np.abs(clock[start : end + 1] - clock[start]))),
            float(np.max(np.abs(stage_clock - clock[start]), initial=0.0)),
        )
        impact_of[run] = len(impacts)
        impacts.append(
            Impact(
                t=float(clock[start]),
                contacts=contacts,
                tau_start=float(tau[start]),
                tau_end=float(tau[end]),
                v_before=x[start, tf.v_slice].copy(),
                v_after=x[end, tf.v_slice].copy(),
                q=x[start, tf.q_slice].copy(),
                clock_drift=drift,
            )
        )

    phases: list[ContactPhase] = []
    for i in range(tf.contact.n_c):
        kinds: list[str | None] = []  # per element: its kind, None where it says nothing
        for n in range(len(h)):
            if not live[n]:
                kinds.append(None)
            elif frozen[n]:
                # An impact of this contact ends its phase; other contacts' do not.
                kinds.append("impact" if i in impacts[impact_of[n]].contacts else None)
            elif np.max(touching[n, :, i]) <= ACTIVE_THRESHOLD:
                kinds.append("free")
            elif i in tangent:
                # Sticking: every tangent direction in its sliding mode on v_t = 0
                # (both sides of its step active at some stage).
                a_t = steps[n][:, tangent[i]]  # (n_s, directions)
                held = np.max(np.minimum(a_t, 1.0 - a_t), axis=0) > ACTIVE_THRESHOLD
                kinds.append("sticking" if np.all(held) else "sliding")
            else:
                kinds.append("sliding")
        phases.extend(_phases(i, kinds, clock, tau))
    return tuple(impacts), tuple(phases)


def _phases(contact: int, kinds: list, clock: np.ndarray, tau: np.ndarray) -> list[ContactPhase]:
    """Maximal runs of equal kinds (elements of kind None continue a run, impacts end it)."""
    out: list[ContactPhase] = []
    run: list | None = None  # [kind, first element, last element]
    for n, kind in enumerate([*kinds, "impact"]):
        if kind is None:
            continue
        if run is not None and run[0] == kind:
            run[2] = n
            continue
        if run is not None and run[0] != "impact":
            k, a, b = run
            out.append(
                ContactPhase(
                    contact,
                    k,
                    float(clock[a]),
                    float(clock[b + 1]),
                    float(tau[a]),
                    float(tau[b + 1]),
                )
            )
        run = [kind, n, n]
    return out
