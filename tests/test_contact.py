"""Contact models by time-freezing: simulation against closed forms and the event-driven referee.

Every reference here is independent of time-freezing and FESD: closed forms
of free flight, Newton's impact law and Coulomb sliding, and
`fesd.contact.reference.contact_reference` (SciPy DOP853 between events,
impact laws applied at each), itself checked against the closed forms first.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fesd.contact import (
    ContactModel,
    ContactOcp,
    TimeFreezing,
    TimeFreezingOptions,
    elastic_constants,
    simulate_contact,
)
from fesd.contact.reference import contact_reference
from fesd.gallery import ocp_examples
from fesd.optimal_control import FreeTime

G = 9.81


# -- models and closed forms ---------------------------------------------------


def bouncing_ball(e: float = 0.8) -> ContactModel:
    q, v = ca.SX.sym("q"), ca.SX.sym("v")
    return ContactModel(q, v, f_c=q, f_v=-G, e=e, name="bouncing ball")


def ball_impacts(h0: float, e: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Impact times and post-impact speeds of a ball dropped from rest at height h0."""
    v = math.sqrt(2 * G * h0)
    times, speeds = [v / G], [e * v]
    for _ in range(n - 1):
        times.append(times[-1] + 2 * speeds[-1] / G)
        speeds.append(e * speeds[-1])
    return np.array(times), np.array(speeds)


def landing_block(mu: float = 0.5, space: bool = False) -> ContactModel:
    """A point mass over the ground, inelastic with Coulomb friction (planar or in space)."""
    n = 3 if space else 2
    q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
    gravity = [0.0] * (n - 1) + [-G]
    J_t = ca.SX(ca.DM([[1, 0], [0, 1], [0, 0]])) if space else None
    return ContactModel(q, v, f_c=q[n - 1], f_v=gravity, e=0.0, mu=mu, J_t=J_t, name="block")


def landing_closed_form(h0: float, vx: float, mu: float) -> dict[str, float]:
    """Thrown horizontally from height h0: landing, the impact's friction impulse
    (Darboux-Keller: the tangential speed drops by mu |v_n^-| unless it sticks),
    sliding at deceleration mu g, rest."""
    t1 = math.sqrt(2 * h0 / G)
    vn = math.sqrt(2 * G * h0)
    vx_plus = max(vx - mu * vn, 0.0)
    t_rest = t1 + vx_plus / (mu * G)
    x_rest = vx * t1 + vx_plus**2 / (2 * mu * G)
    return {"t_land": t1, "vx_plus": vx_plus, "t_rest": t_rest, "x_rest": x_rest}


def floor_and_wall(mu: float = 0.3, e_wall: float = 0.5) -> ContactModel:
    """Two contacts of one point mass: the floor y >= 0 (inelastic, friction) and
    a wall x <= 1 (elastic, frictionless)."""
    q, v = ca.SX.sym("q", 2), ca.SX.sym("v", 2)
    return ContactModel(
        q,
        v,
        f_c=ca.vertcat(q[1], 1 - q[0]),
        f_v=[0.0, -G],
        e=[0.0, e_wall],
        mu=[mu, 0.0],
        name="floor and wall",
    )


# -- the referee against closed forms ----------------------------------------------


def test_referee_bouncing_ball_closed_form() -> None:
    times, speeds = ball_impacts(1.0, 0.8, 6)
    ref = contact_reference(bouncing_ball(), [1.0], [0.0], times[-1] + 0.05)
    impacts = ref.impacts()
    assert len(impacts) == 6
    # DOP853 at rtol = atol = 1e-12 on a parabola, events located by root finding.
    np.testing.assert_allclose(ref.event_times("impact"), times, atol=1e-12, rtol=0)
    np.testing.assert_allclose([ev.v_after[0] for ev in impacts], speeds, atol=1e-12, rtol=0)


@pytest.mark.parametrize("vy", [0.0, 1.5, 2.5], ids=["planar-like", "y sticks", "y slides"])
def test_referee_landing_closed_form(vy: float) -> None:
    """In space with the friction pyramid every tangent direction follows
    Coulomb's law on its own: closed forms per direction."""
    cf_x = landing_closed_form(1.0, 3.0, 0.5)
    cf_y = landing_closed_form(1.0, vy, 0.5) if vy > 0 else None
    ref = contact_reference(landing_block(space=True), [0, 0, 1.0], [3.0, vy, 0], 1.0)
    assert ref.event_times("impact") == pytest.approx([cf_x["t_land"]], abs=1e-12)
    stick_x = ref.events[
        [ev.kind == "stick" and ev.direction == 0 for ev in ref.events].index(True)
    ]
    assert stick_x.t == pytest.approx(cf_x["t_rest"], abs=1e-11)
    assert ref.q_final[0] == pytest.approx(cf_x["x_rest"], abs=1e-11)
    if cf_y is not None:
        assert ref.q_final[1] == pytest.approx(cf_y["x_rest"], abs=1e-11)
    np.testing.assert_allclose(ref.v_final, 0.0, atol=1e-12)


# -- bouncing ball -----------------------------------------------------------------


def _ball_run(n_stages: int, n_steps: int):
    """Five impacts (e = 0.8 from 1 m) and a little flight after the last."""
    times, speeds = ball_impacts(1.0, 0.8, 5)
    # Numerical horizon: the physical time of five impacts plus five impacts'
    # numerical duration (1 each, TimeFreezingOptions.impact_duration), and 0.1.
    tau_final = times[-1] + 5 * 1.0 + 0.1
    res = simulate_contact(
        bouncing_ball(), [1.0], [0.0], tau_final, n_steps, n_stages=n_stages, n_elements=2
    )
    assert res.success if hasattr(res, "success") else res.status == "solved", res.message
    assert len(res.impacts) == 5
    dt = res.t_final - times[-1]
    exact = np.array([speeds[-1] * dt - G * dt**2 / 2, speeds[-1] - G * dt])
    error = max(
        float(np.max(np.abs(res.impact_times - times))),
        float(np.max(np.abs(np.r_[res.q_final, res.v_final] - exact))),
    )
    return res, error


def test_bouncing_ball_five_impacts_radau3() -> None:
    res, error = _ball_run(3, 320)
    # Free flight is a parabola, which Radau IIA with 3 stages integrates
    # exactly; what is left is the elastic oscillator (order 5 at element
    # boundaries): measured 1.7e-10 in the impact times and 1.9e-9 in the
    # final velocity; 1e-8 is the bound.
    assert error <= 1e-8
    times, speeds = ball_impacts(1.0, 0.8, 5)
    for imp, v_plus in zip(res.impacts, speeds, strict=True):
        assert imp.contacts == (0,)
        # The clock is a state with t' = 0 in the auxiliary dynamics: it stands
        # still exactly (the bound is 1e-10).
        assert imp.clock_drift <= 1e-10
        assert imp.tau_end - imp.tau_start == pytest.approx(1.0, abs=1e-6)
        # Newton's law, to the oscillator's accuracy at this resolution.
        assert imp.v_after[0] == pytest.approx(v_plus, abs=1e-8)
        assert imp.v_before[0] == pytest.approx(-v_plus / 0.8, abs=1e-8)
    assert [ph.kind for ph in res.phases] == ["free"] * 6


@pytest.mark.parametrize(
    ("n_stages", "steps"), [(2, (80, 160, 320)), (3, (40, 80, 160))], ids=["ns2", "ns3"]
)
def test_bouncing_ball_order(n_stages: int, steps: tuple[int, ...]) -> None:
    """Radau IIA's order 2 n_s - 1 over a step sweep (judged by the closed form)."""
    errors = [_ball_run(n_stages, n)[1] for n in steps]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # The bound: within 0.5 of 2 n_s - 1 (measured 2.98, 3.10 and 5.24, 4.99).
    np.testing.assert_allclose(orders, 2 * n_stages - 1, atol=0.5)


def test_elastic_constants_give_newton_law() -> None:
    """The oscillator s'' + d s' + k s = 0 from (0, -1) is back at s = 0 after
    impact_duration with s' = e (closed form of the damped oscillator)."""
    for e in (0.05, 0.5, 0.8, 1.0):
        k, d = elastic_constants(e, 0.7)
        zeta, omega = d / (2 * math.sqrt(k)), math.sqrt(k)
        omega_d = omega * math.sqrt(1 - zeta**2)
        assert math.pi / omega_d == pytest.approx(0.7, rel=1e-14)
        # s(t) = -exp(-zeta omega t) sin(omega_d t) / omega_d; s' at the half period:
        assert math.exp(-zeta * omega * 0.7) == pytest.approx(e, rel=1e-13)


# -- inelastic landing with friction -------------------------------------------------


def test_landing_with_friction_closed_form_and_referee(reformulation: str) -> None:
    model = landing_block()
    cf = landing_closed_form(1.0, 3.0, 0.5)
    res = simulate_contact(
        model, [0, 1.0], [3.0, 0], 3.0, 20, n_stages=3, n_elements=2, reformulation=reformulation
    )
    assert res.status == "solved", res.message
    ref = contact_reference(model, [0, 1.0], [3.0, 0], res.t_final)
    # Every piece is polynomial (free flight, the constant auxiliary fields of
    # an inelastic impact, sliding at constant deceleration), so FESD is exact
    # up to the Newton tolerance; 1e-8 is the bound.
    assert len(res.impacts) == 1
    imp = res.impacts[0]
    assert imp.t == pytest.approx(cf["t_land"], abs=1e-8)
    np.testing.assert_allclose(imp.v_after, [cf["vx_plus"], 0.0], atol=1e-8)
    assert imp.clock_drift <= 1e-10
    sliding = res.phases_of(0, "sliding")
    sticking = res.phases_of(0, "sticking")
    assert len(sliding) == 1 and len(sticking) == 1
    # The contact phase begins at the referee's landing and sticking at its
    # stick event (the exit from the auxiliary dynamics' sliding mode).
    assert sliding[0].t_start == pytest.approx(ref.event_times("contact")[0], abs=1e-8)
    assert sliding[0].t_end == pytest.approx(ref.event_times("stick")[0], abs=1e-8)
    assert sticking[0].t_start == pytest.approx(cf["t_rest"], abs=1e-8)
    assert res.q_final[0] == pytest.approx(cf["x_rest"], abs=1e-8)
    np.testing.assert_allclose(res.q_final, ref.q_final, atol=1e-8)
    np.testing.assert_allclose(res.v_final, 0.0, atol=1e-8)


def test_landing_in_space_friction_pyramid() -> None:
    """Friction in space: y comes to rest during sliding, x later (each
    direction by Coulomb's law, the pyramid of ContactModel's docs)."""
    model = landing_block(space=True)
    res = simulate_contact(model, [0, 0, 1.0], [3.0, 2.5, 0], 3.0, 20, n_elements=2)
    assert res.status == "solved", res.message
    ref = contact_reference(model, [0, 0, 1.0], [3.0, 2.5, 0], res.t_final)
    cf = landing_closed_form(1.0, 3.0, 0.5)
    assert res.impact_times == pytest.approx([cf["t_land"]], abs=1e-8)
    np.testing.assert_allclose(res.q_final, ref.q_final, atol=1e-8)
    assert res.phases_of(0, "sticking")[0].t_start == pytest.approx(cf["t_rest"], abs=1e-8)


# -- two contacts --------------------------------------------------------------------


def test_floor_and_wall_two_contacts(reformulation: str) -> None:
    model = floor_and_wall()
    res = simulate_contact(
        model, [0, 0], [3.0, 0], 4.0, 40, n_stages=3, n_elements=2, reformulation=reformulation
    )
    assert res.status == "solved", res.message
    ref = contact_reference(model, [0, 0], [3.0, 0], res.t_final)
    t_wall = ref.event_times("impact", contact=1)
    assert len(t_wall) == 1 and len(res.impacts) == 1
    assert res.impacts[0].contacts == (1,)
    # The wall impact is elastic: its oscillator is integrated to order 5
    # (about 1e-9 at this resolution); the floor's sliding is exact.
    assert res.impacts[0].t == pytest.approx(t_wall[0], abs=1e-8)
    np.testing.assert_allclose(res.impacts[0].v_after, ref.impacts()[0].v_after, atol=1e-8)
    floor_stick = res.phases_of(0, "sticking")
    assert floor_stick[0].t_start == pytest.approx(ref.event_times("stick", contact=0)[0], abs=1e-7)
    np.testing.assert_allclose(res.q_final, ref.q_final, atol=1e-7)
    # The floor stays in contact through the wall's impact: one sliding phase.
    assert len(res.phases_of(0, "sliding")) == 1


# -- the reformulation ---------------------------------------------------------------


def test_time_freezing_structure() -> None:
    tf = TimeFreezing(floor_and_wall())
    kinds = [(r.contact, r.kind) for r in tf.roles]
    # Floor: gap, normal velocity (inelastic), tangential velocity (friction);
    # wall: its gap only (elastic, frictionless).
    assert kinds == [(0, "gap"), (0, "normal"), (0, "tangent"), (1, "gap")]
    assert tf.n_x == 2 + 2 + 2 + 1
    assert tf.clock_index == 6
    np.testing.assert_allclose(tf.x0([0.5, 0.0], [1.0, 0.0]), [0.5, 0, 1, 0, 0, 0, 0])
    assert math.isnan(tf.impact_constants(0)[0])
    assert tf.impact_constants(1) == pytest.approx(elastic_constants(0.5, 1.0))


# -- bad input -----------------------------------------------------------------------


def _qv(n: int = 2):
    return ca.SX.sym("q", n), ca.SX.sym("v", n)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"e": 1.5}, r"^e: .*\[0, 1\].*1\.5"),
        ({"e": -0.1}, r"^e: "),
        ({"e": float("nan")}, r"^e: "),
        ({"e": 0.5, "mu": -0.2}, r"^mu: .*>= 0.*-0\.2"),
        ({"e": [0.5, 0.5]}, r"^e: "),
        ({"e": 0.5, "f_v": [0, 0, -G]}, r"^f_v: expected 2 entries"),
        ({"e": 0.5, "M": [[1, 0], [0, -1]]}, r"^M: .*positive definite"),
        ({"e": 0.5, "M": [[1, 2], [0, 1]]}, r"^M: .*symmetric"),
        ({"e": 0.5, "J_t": ca.SX.zeros(2, 3)}, r"^J_t: expected shape"),
    ],
)
def test_model_bad_input(kwargs: dict, match: str) -> None:
    q, v = _qv()
    with pytest.raises(ValueError, match=match):
        ContactModel(q, v, f_c=q[1], **kwargs)


def test_gap_must_depend_on_q() -> None:
    q, v = _qv()
    with pytest.raises(ValueError, match=r"^f_c: gap function 0 .*does not depend on q"):
        ContactModel(q, v, f_c=ca.SX(1.0) + 0 * q[0], e=0.5)
    with pytest.raises(
        ValueError, match=r"^f_c: may depend only on q, p, but depends on \['v_1'\]"
    ):
        ContactModel(q, v, f_c=q[1] + v[1], e=0.5)


def test_friction_in_space_needs_tangents() -> None:
    q, v = _qv(3)
    with pytest.raises(ValueError, match=r"^J_t: contact 0 has friction"):
        ContactModel(q, v, f_c=q[2], e=0.0, mu=0.5)


def test_initial_state_inside_obstacle() -> None:
    model = landing_block()
    with pytest.raises(ValueError, match=r"^q0: the initial state is inside an obstacle"):
        simulate_contact(model, [0, -0.1], [0, 0], 1.0, 5)
    with pytest.raises(ValueError, match=r"^q0: "):
        contact_reference(model, [0, -0.1], [0, 0], 1.0)
    with pytest.raises(ValueError, match=r"^v0: "):
        simulate_contact(model, [0, 0.1], [0, 0, 0], 1.0, 5)


def test_state_dependent_mass_checked_at_initial_state() -> None:
    q, v = _qv()
    model = ContactModel(q, v, f_c=q[1], e=0.5, M=ca.diag(ca.vertcat(1.0, q[0])))
    model.check_state([1.0, 0.5], [0, 0])
    with pytest.raises(ValueError, match=r"^M: at q0 = \[-1.0, 0.5\]: .*positive definite"):
        model.check_state([-1.0, 0.5], [0, 0])


# -- optimal control in physical time ------------------------------------------------


def _push_box_ocp(method: str):
    """Push a box resting on the ground (e = 0, mu = 0.3) by a horizontal force
    to x = 1 at rest at T = 2, minimising int u^2 dt (physical time)."""
    model = ocp_examples.push_box_model()
    ocp, guess = ocp_examples.push_box_ocp(method, n_intervals=8, model=model)
    res = ocp.solve(**guess)
    assert res.status == "solved", res.message
    ref, error = ocp_examples.contact_referee(model, res, [0, 0], [0, 0], 2.0)
    return res, ref, error


def test_contact_ocp_physical_time_against_referee() -> None:
    res, ref, error = _push_box_ocp("fesd")
    # The box sticks (|u| <= mu g) in the first interval, slides, and sticks
    # again inside an interval: every piece is polynomial in numerical time
    # and FESD places the stick on an element boundary, so the referee's
    # terminal state is matched to rounding (2.7e-14 measured; bound 1e-8).
    assert error <= 1e-8
    # The clock constraints: control intervals equidistant in physical time
    # (4e-19 measured), while the speed of time in persistent contact is the
    # inverse clock rate (a + 2 g) / a.
    assert res.grid_error <= 1e-9
    np.testing.assert_allclose(res.speed, (100 + 2 * G) / 100, rtol=1e-8)
    stick = ref.event_times("stick")
    assert len(stick) == 2 and 1.5 < stick[1] < 1.75  # inside an interval
    fesd_stick = res.phases_of(0, "sticking")[-1].t_start
    assert fesd_stick == pytest.approx(stick[1], abs=1e-8)
    # Time stepping on the same grid cannot place the stick inside an element:
    # measured error 1.4e-6, 5e7 times FESD's.
    ts, _, ts_error = _push_box_ocp("time_stepping")
    assert ts_error >= 1e3 * max(error, 1e-12)
    assert ts.grid_error <= 1e-9


def test_contact_ocp_bad_input() -> None:
    model = landing_block()
    with pytest.raises(ValueError, match=r"^speed_bounds: expected lb <= 1 <= ub"):
        ContactOcp(model, t_final=1.0, n_intervals=4, speed_bounds=(2.0, 5.0))
    with pytest.raises(ValueError, match=r"^constraints_everywhere: "):
        ContactOcp(model, t_final=1.0, n_intervals=4, constraints_everywhere=True)
    with pytest.raises(ValueError, match=r"^model: expected a ContactModel"):
        ContactOcp(TimeFreezing(model), t_final=1.0, n_intervals=4)


# -- plot ------------------------------------------------------------------------------


def test_plot_contact_draws_impacts_phases_and_clock(tmp_path) -> None:
    from fesd.contact.plot import plot_contact

    model = landing_block()
    res = simulate_contact(model, [0, 1.0], [3.0, 0], 3.0, 20, n_elements=2)
    path = tmp_path / "landing.png"
    fig = plot_contact(res, path)
    assert path.stat().st_size > 0
    axes = [*fig.axes, *(child for ax in fig.axes for child in ax.child_axes)]
    lines = {ln.get_gid(): ln for ax in axes for ln in ax.get_lines()}
    np.testing.assert_array_equal(lines["q1"].get_xdata(), res.t)
    np.testing.assert_array_equal(lines["v0"].get_ydata(), res.v[:, 0])
    np.testing.assert_array_equal(lines["clock"].get_ydata(), res.t)
    impacts = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == "impact"]
    assert len(impacts) == 2 * len(res.impacts)  # one per impact in each of two axes
    bands = [p.get_gid() for ax in fig.axes for p in ax.patches]
    assert bands.count("phase-sliding") == 1 and bands.count("phase-sticking") == 1
    with pytest.raises(ValueError, match=r"^result: expected a ContactSimResult"):
        plot_contact(res.sim)


def test_contact_ocp_through_impacts_against_referee() -> None:
    """A ball with a vertical thrust u, from rest at 1 m to rest at 0.8 m at
    T = 1.2, minimising int u^2 dt: the optimum found bounces (elastic impacts,
    e = 0.8, in the switched auxiliary dynamics, which are piecewise polynomial)."""
    ball = ocp_examples.ball_thrust_model()
    T = 1.2
    ocp, guess = ocp_examples.ball_thrust_ocp(model=ball)
    res = ocp.solve(**guess)
    assert res.status == "solved", res.message
    assert len(res.impacts) >= 1
    ref, error = ocp_examples.contact_referee(ball, res, [1.0], [0.0], T)
    np.testing.assert_allclose(res.impact_times, ref.event_times("impact"), atol=1e-8)
    # Free flight under constant thrust and the switched impact are polynomial:
    # measured 7e-14 (bound 1e-8). The clock is equidistant at the control
    # boundaries to 7e-16 (bound 1e-9); in the intervals with an impact the
    # speed of time is above 1.
    assert error <= 1e-8
    assert res.grid_error <= 1e-9
    assert np.max(res.speed) > 1.5
    np.testing.assert_allclose(res.q_final, [0.8], atol=1e-8)


def test_switched_elastic_impacts_are_exact(reformulation: str) -> None:
    """TimeFreezingOptions(elastic="switched"): compression at the rate a,
    restitution at e^2 a, piecewise polynomial, so the bouncing ball is exact."""
    times, speeds = ball_impacts(1.0, 0.8, 5)
    opts = TimeFreezingOptions(elastic="switched", aux_acceleration=10.0)
    # Numerical time of an impact with speed v^-: (1 + 1/e) |v^-| / a.
    tau_final = times[-1] + sum((1 + 1 / 0.8) * (s / 0.8) / 10.0 for s in speeds) + 0.1
    res = simulate_contact(
        bouncing_ball(),
        [1.0],
        [0.0],
        tau_final,
        40,
        n_elements=2,
        time_freezing=opts,
        reformulation=reformulation,
    )
    assert res.status == "solved", res.message
    dt = res.t_final - times[-1]
    exact = np.array([speeds[-1] * dt - G * dt**2 / 2, speeds[-1] - G * dt])
    # Measured 5e-14 (impact times) and 2e-12 (final state).
    np.testing.assert_allclose(res.impact_times, times, atol=1e-10, rtol=0)
    np.testing.assert_allclose(np.r_[res.q_final, res.v_final], exact, atol=1e-10, rtol=0)
    assert all(imp.clock_drift <= 1e-10 for imp in res.impacts)
    with pytest.raises(ValueError, match=r"^elastic: expected one of"):
        TimeFreezingOptions(elastic="spring")


def test_contact_ocp_free_physical_horizon() -> None:
    """Time-optimal push of the box to rest at x = 1 with |u| <= 10: T is the
    physical horizon. The continuous optimum is bang-bang (accelerate at
    10 - mu g, brake at 10 + mu g); piecewise-constant controls on an
    equidistant physical grid cannot beat it and come close."""
    q, v, u = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("u")
    box = ContactModel(q, v, f_c=q[1], f_v=ca.vertcat(u, -G), e=0.0, mu=0.3, u=u)
    ocp = ContactOcp(
        box,
        t_final=FreeTime(guess=2.0, lb=0.5, ub=5.0),
        n_intervals=6,
        n_elements=2,
        n_stages=3,
        time_freezing=TimeFreezingOptions(aux_acceleration=100.0),
    )
    ocp.minimize(ocp.T)
    ocp.subject_to(ocp.at_t0(ca.vertcat(q, v)) == [0, 0, 0, 0])
    ocp.subject_to(ocp.at_tf(q[0]) == 1.0)
    ocp.subject_to(ocp.at_tf(v[0]) == 0.0)
    ocp.subject_to(ocp.bounded(-10.0, u, 10.0))
    res = ocp.solve(q_guess=lambda t: [t / 2, 0.0], u_guess=[3.0])
    assert res.status == "solved", res.message
    a1, a2 = 10 - 0.3 * G, 10 + 0.3 * G
    v_max = math.sqrt(2 / (1 / a1 + 1 / a2))
    T_min = v_max / a1 + v_max / a2
    assert T_min - 1e-9 <= res.T <= 1.02 * T_min
    ref = contact_reference(box, [0, 0], [0, 0], res.T, u=res.u)
    error = float(np.max(np.abs(np.r_[res.q_final - ref.q_final, res.v_final - ref.v_final])))
    assert error <= 1e-8  # measured 1e-14 (N = 8)
    assert res.grid_error <= 1e-9
