"""The OCP method objects (`Fesd`, `TimeStepping`, `Smoothing`) against their names, and
the public `Transcription` (`Ocp.transcribe`, its readout and initial guess)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.optimal_control import (
    METHODS,
    Fesd,
    OcpMethod,
    OcpOptions,
    OcpReadout,
    Smoothing,
    TimeStepping,
    Transcription,
)

# A block pushed against Coulomb friction of size MU to q(T) = Q from rest: small (4
# intervals x 2 elements, Radau IIA n_s = 2) so every method solves in well under a second.
MU, T, Q, N = 0.5, 2.0, 1.0, 4


def _block(**kwargs) -> fesd.Ocp:
    q, v, u = ca.SX.sym("q"), ca.SX.sym("v"), ca.SX.sym("u")
    x = ca.vertcat(q, v)
    model = fesd.FilippovModel(
        x, u=u, c=v, fields=[ca.vertcat(v, u - MU), ca.vertcat(v, u + MU)], name="block"
    )
    ocp = fesd.Ocp(model, t_final=T, n_intervals=N, n_elements=2, n_stages=2, **kwargs)
    ocp.minimize(ocp.integral(u**2))
    ocp.subject_to(ocp.at_t0(x) == [0.0, 0.0])
    ocp.subject_to(ocp.bounded(-5, u, 5))
    ocp.subject_to(ocp.at_tf(q) == Q)
    return ocp


@pytest.mark.parametrize(
    ("name", "method", "extra"),
    [
        ("fesd", Fesd(), {}),
        ("time_stepping", TimeStepping(), {}),
        ("smoothing", Smoothing(), {}),
        ("smoothing", Smoothing(sigmas=(0.1, 0.02)), {"smoothing_sigmas": (0.1, 0.02)}),
    ],
)
def test_a_method_object_solves_as_its_name(name: str, method: OcpMethod, extra: dict) -> None:
    by_name = _block(method=name, **extra)
    by_object = _block(method=method)
    assert by_name.options.method == by_object.options.method == method
    a, b = by_name.solve(), by_object.solve()
    assert a.success and b.success, (a.message, b.message)
    # The same NLPs from the same guess, solved the same way: equal to rounding.
    assert abs(a.cost - b.cost) <= 1e-12
    assert len(a.nlp_stats) == len(b.nlp_stats)
    # Through OcpOptions as well: the same options, so the same transcription.
    assert _block(options=OcpOptions(method=method)).options == by_object.options


def test_a_smoothing_schedule_is_one_nlp_per_sigma() -> None:
    sigmas = (0.2, 0.05, 0.01, 0.002)
    result = _block(method=Smoothing(sigmas=np.array(sigmas))).solve()
    assert result.success, result.message
    assert len(result.nlp_stats) == len(sigmas)
    assert result.switch_times.size == 0  # no complementarity, no switch detection
    assert _block(method=Smoothing(sigmas=[0.3])).options.method.sigmas == (0.3,)


def test_methods_set_what_they_transcribe() -> None:
    assert [m.name for m in (Fesd(), TimeStepping(), Smoothing())] == list(METHODS)
    assert _block(method=Fesd()).discretization.fesd
    assert not _block(method=TimeStepping()).discretization.fesd
    assert not _block(method=Smoothing()).discretization.fesd
    assert Fesd().complementarity and TimeStepping().complementarity
    assert not Smoothing().complementarity
    assert Fesd().continuation == () and Smoothing().continuation == (1e-1, 1e-2, 1e-3)
    assert OcpOptions().method == Fesd()
    # Options stay hashable and comparable with a method object inside.
    assert hash(OcpOptions(method="smoothing")) == hash(OcpOptions(method=Smoothing()))
    with pytest.raises(AttributeError):
        Smoothing().sigmas = (1.0,)  # type: ignore[misc]


def test_method_objects_are_exported_lazily_at_the_top() -> None:
    assert fesd.Fesd is Fesd and fesd.TimeStepping is TimeStepping
    assert fesd.Smoothing is Smoothing


def test_bad_method_input_names_the_argument() -> None:
    with pytest.raises(ValueError, match="^method: expected one of"):
        OcpOptions(method="shooting")
    with pytest.raises(ValueError, match="^method: expected one of"):
        _block(method=3)
    with pytest.raises(ValueError, match="^method: expected one of"):
        _block(method=Fesd)  # the class, not a method
    with pytest.raises(ValueError, match=r"^sigmas: expected positive numbers, got \(\)"):
        Smoothing(sigmas=())
    with pytest.raises(ValueError, match=r"^sigmas\[1\]: expected a finite number > 0"):
        Smoothing(sigmas=(0.1, -1.0))
    with pytest.raises(ValueError, match="^sigmas: expected a sequence"):
        Smoothing(sigmas=0.1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^smoothing_sigmas\[0\]: expected"):
        OcpOptions(method="smoothing", smoothing_sigmas=(0.0,))
    with pytest.raises(ValueError, match="^smoothing_sigmas: only with method 'smoothing'"):
        OcpOptions(method=Fesd(), smoothing_sigmas=(0.1,))
    with pytest.raises(ValueError, match="^smoothing_sigmas: .* differs from the method's"):
        OcpOptions(method=Smoothing(sigmas=(0.1,)), smoothing_sigmas=(0.2,))
    with pytest.raises(ValueError, match="^reformulation: method 'smoothing' builds its own"):
        _block(method=Smoothing(), reformulation="stewart")


def test_transcribe_gives_the_transcription_solves_use() -> None:
    ocp = _block()
    tr = ocp.transcribe()
    assert isinstance(tr, Transcription) and ocp.transcribe() is tr
    result = ocp.solve()
    assert result.success, result.message
    assert ocp.transcribe() is tr  # the solve built nothing new
    p = tr.parameters(ocp.parameter_values)
    read = tr.readout(np.asarray(result.w), p)
    assert isinstance(read, OcpReadout)
    n_el = N * 2
    assert read.xb.shape == (n_el + 1, 2) and read.xs.shape == (n_el * 2, 2)
    assert read.h.shape == (n_el,) and read.u.shape == (N, 1)
    assert read.theta.shape[0] == n_el * 2
    # The readout is the result's trajectory, exactly (the same function of w).
    assert read.cost == result.cost and read.T == result.t_final == T
    np.testing.assert_array_equal(read.xb, result.x)
    np.testing.assert_array_equal(read.u, result.u)
    assert len(tr.elements) == n_el
    # FESD: exact step equilibration at every interior element boundary.
    assert [(b.before, b.after) for b in tr.step_equilibration] == [
        (2 * k, 2 * k + 1) for k in range(N)
    ]
    assert tr.step_equilibration_residual(np.asarray(result.w), p).shape == (N,)
    ocp.subject_to(ocp.bounded(-4, ocp.u, 4))
    assert ocp.transcribe() is not tr  # a changed problem is built again


def test_the_initial_guess_holds_the_given_guesses() -> None:
    ocp = _block()
    tr = ocp.transcribe()
    p = tr.parameters(ocp.parameter_values)
    w = tr.initial_guess([0.25, 0.5], [1.5], p)
    read = tr.readout(w, p)
    np.testing.assert_array_equal(read.xs, np.tile([0.25, 0.5], (N * 4, 1)))
    # The initial state is the guess's value at t = 0 (the fixed x0 holds only as a
    # constraint), every element its nominal length.
    np.testing.assert_array_equal(read.xb, np.tile([0.25, 0.5], (N * 2 + 1, 1)))
    np.testing.assert_array_equal(read.u, np.full((N, 1), 1.5))
    np.testing.assert_allclose(read.h, T / (N * 2), rtol=1e-15)
    # Without guesses: the fixed initial state everywhere, zero controls.
    read = tr.readout(tr.initial_guess(None, None, p), p)
    np.testing.assert_array_equal(read.xs, np.zeros((N * 4, 2)))
    np.testing.assert_array_equal(read.u, np.zeros((N, 1)))
    # A function of time.
    read = tr.readout(tr.initial_guess(lambda t: np.array([t, 1.0]), None, p), p)
    np.testing.assert_allclose(read.xb[:, 0], np.linspace(0.0, T, N * 2 + 1), rtol=1e-15)
    with pytest.raises(ValueError, match=r"^u_guess: expected shape \(1,\) or \(4, 1\)"):
        tr.initial_guess(None, np.zeros((3, 1)), p)
