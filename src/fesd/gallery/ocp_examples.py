"""Two benchmark optimal control problems, ready to solve and compare.

* **Stewart–Anitescu** [FESD §6.1]: ``xdot = 2 - sign(x)`` on ``[0, 2]``,
  minimise ``int_0^2 x^2 dt + (x(2) - 5/3)^2`` over the initial state
  ``-6 <= x(0) <= 0``. Its exact optimum is known in closed form, so the
  point each method converges to can be judged exactly.
  `compare_stewart_anitescu` solves it from several initial guesses.
* **Sliding-mode OCP** (the sliding-mode example of nosnoc_py): ``x = (q, v)``,
  ``qdot = -sign(c(q)) + v``, ``vdot = u`` with two switching functions; the
  optimal trajectory reaches and leaves sliding modes. `compare_sliding_mode`
  solves it with FESD and standard time stepping on the same grid and
  applies both optimal controls to the independent event-driven reference
  integrator `fesd.reference` (`reference_resimulate`), which shares no
  discretisation with fesd: its terminal error is the referee. fesd's own
  simulation is never used to certify fesd's optimal controls.

Two contact problems in physical time (`fesd.contact.ContactOcp`), judged
by the event-driven contact referee (`fesd.contact.reference`):

* **Pushing a box** (`push_box_ocp`): a box resting on the ground
  (``e = 0``, ``mu = 0.3``) pushed by a horizontal force to ``x = 1`` at rest
  at ``T = 2``, minimising ``int u^2 dt``: it sticks, slides and sticks again
  inside a control interval.
* **A ball with thrust** (`ball_thrust_ocp`): from rest at 1 m to rest at
  0.8 m at ``T = 1.2`` through bounces (``e = 0.8``, switched elastic
  impacts), minimising ``int u^2 dt``.

Only the public API of fesd is used; the command line (``fesd ocp ...``),
the examples, the benchmarks and the tests share these functions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from fesd.contact import (
    ContactModel,
    ContactOcp,
    ContactOcpResult,
    TimeFreezingOptions,
)
from fesd.contact.reference import ContactReference, contact_reference
from fesd.model import FilippovModel
from fesd.optimal_control import METHODS, Ocp
from fesd.progress import Progress, ProgressArg, reporter
from fesd.reference import ReferenceSolution, reference_solution
from fesd.results import OcpResult
from fesd.rk import EXPLICIT_SCHEMES, tableau
from fesd.status import Status

__all__ = [
    "BALL_THRUST",
    "ERROR_COLUMN",
    "EVENT_CONTROLS",
    "GRAVITY",
    "METHOD_NAMES",
    "PUSH_BOX",
    "Q_TARGET",
    "REFERENCE_TOLERANCES",
    "ROUNDING_LEVEL",
    "SA_GUESSES",
    "SA_T_FINAL",
    "SA_X_TARGET",
    "SLIDING_MODE_DEFAULTS",
    "STEWART_ANITESCU_DEFAULTS",
    "T_FINAL",
    "U_MAX",
    "V_MAX",
    "V_STAR",
    "X0",
    "X0_STAR",
    "ball_thrust_model",
    "ball_thrust_ocp",
    "compare_sliding_mode",
    "compare_stewart_anitescu",
    "contact_referee",
    "format_guess_table",
    "format_table",
    "format_verdicts",
    "push_box_model",
    "push_box_ocp",
    "reference_resimulate",
    "sliding_mode_model",
    "sliding_mode_ocp",
    "sliding_mode_plot_data",
    "stewart_anitescu_model",
    "stewart_anitescu_ocp",
    "stewart_anitescu_plot_data",
    "stewart_anitescu_value",
    "with_defaults",
    "terminal_error",
]

#: Display names of the transcription methods.
METHOD_NAMES = {"fesd": "FESD", "time_stepping": "time stepping", "smoothing": "smoothing"}

# -- Stewart–Anitescu ----------------------------------------------------------

#: Horizon and terminal target of the Stewart–Anitescu problem.
SA_T_FINAL = 2.0
SA_X_TARGET = 5.0 / 3.0
#: Its exact optimal initial state and optimal value.
X0_STAR = (9.0 - math.sqrt(417.0)) / 8.0
V_STAR = 1385.0 / 288.0 - 139.0 * math.sqrt(417.0) / 864.0
#: The initial guesses (constant state trajectories) of the comparison.
SA_GUESSES = tuple(float(g) for g in np.linspace(-2.0, -0.8, 7))

#: A method "finds" the optimum when it ends this close to ``X0_STAR``.
SA_FOUND_TOL = 1e-6

#: Default discretisation of the Stewart–Anitescu problem.
STEWART_ANITESCU_DEFAULTS = {
    "n_intervals": 1,
    "scheme": "gauss_legendre",
    "n_stages": 2,
    "n_elements": 25,
}


def with_defaults(defaults: Mapping[str, Any], options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` over ``defaults``; a default ``n_stages`` gives way to the fixed
    stage count of an explicit scheme (which accepts no other)."""
    out = {**defaults, **options}
    if "n_stages" not in options and out.get("scheme") in EXPLICIT_SCHEMES:
        out["n_stages"] = tableau(str(out["scheme"])).n_stages
    return out


def stewart_anitescu_model() -> FilippovModel:
    """``xdot = 2 - sign(x)``: field 1 for ``x > 0``, field 3 for ``x < 0``."""
    x = ca.SX.sym("x")
    return FilippovModel(x, c=x, fields=[1.0, 3.0], name="stewart_anitescu")


def stewart_anitescu_value(x0: float) -> float:
    """The exact cost of starting at ``x0`` in ``[-6, 0)``.

    The trajectory rises with slope 3 until it crosses ``x = 0`` at
    ``t = -x0/3``, then with slope 1 up to ``x(2) = 2 + x0/3``.
    """
    if not -6.0 <= x0 < 0.0:
        raise ValueError(f"x0: expected a value in [-6, 0), got {x0!r}")
    return -(x0**3) / 9.0 + (2.0 + x0 / 3.0) ** 3 / 3.0 + (1.0 + x0) ** 2 / 9.0


def stewart_anitescu_ocp(method: str = "fesd", **options) -> Ocp:
    """The Stewart–Anitescu OCP with the initial state free in ``[-6, 0]``.

    Parameters
    ----------
    method : str
        One of `fesd.optimal_control.METHODS`.
    **options
        ``n_intervals`` (default 1) and any `Ocp` option; defaults
        ``scheme="gauss_legendre"``, ``n_stages=2``, ``n_elements=25``.
    """
    opts = with_defaults(STEWART_ANITESCU_DEFAULTS, options)
    n_intervals = opts.pop("n_intervals")
    model = stewart_anitescu_model()
    x = model.x
    ocp = Ocp(model, t_final=SA_T_FINAL, n_intervals=n_intervals, method=method, **opts)
    ocp.minimize(ocp.integral(x**2) + ocp.at_tf((x - SA_X_TARGET) ** 2))
    ocp.subject_to(ocp.bounded(-6.0, ocp.at_t0(x), 0.0))
    return ocp


def compare_stewart_anitescu(
    methods: Sequence[str] = METHODS,
    guesses: Sequence[float] = SA_GUESSES,
    progress: ProgressArg = False,
    **options,
) -> list[dict]:
    """Solve the Stewart–Anitescu OCP with every method from every initial guess.

    Each guess is a constant state trajectory ``x(t) = guess``. Returns one
    row per (method, guess): ``method, guess, x0, x0_error, cost,
    cost_error, status, message, nlp_solves, solve_time, result``.
    ``progress`` (as for `fesd.simulate`) counts the solves (task
    ``"stewart-anitescu"``, unit ``"solve"``); each solve is short, so the
    count is all it reports.
    """
    report = reporter(progress)
    t_start, total = time.perf_counter(), len(methods) * len(guesses)
    rows: list[dict[str, Any]] = []
    for method in methods:
        ocp = stewart_anitescu_ocp(method, **_for_method(method, options))  # built once
        for guess in guesses:
            res = ocp.solve(x_guess=[float(guess)])
            _report_solve(report, "stewart-anitescu", len(rows) + 1, total, t_start, method)
            x0 = float(res.x0[0])
            rows.append(
                {
                    "method": method,
                    "guess": float(guess),
                    "x0": x0,
                    "x0_error": abs(x0 - X0_STAR),
                    "cost": res.cost,
                    "cost_error": abs(res.cost - V_STAR),
                    "status": res.status,
                    "message": res.message,
                    "nlp_solves": res.nlp_solves,
                    "solve_time": res.solve_time,
                    "result": res,
                }
            )
    _report_solve(report, "stewart-anitescu", len(rows), total, t_start, None)
    return rows


def _for_method(method: str, options: dict) -> dict:
    """``options`` for one method of a comparison: smoothing builds its own
    reformulation (its sigma is a parameter), so a chosen one applies to the others."""
    if method == "smoothing":
        return {k: v for k, v in options.items() if k != "reformulation"}
    return options


def _report_solve(report, task: str, done: int, total: int, t_start: float, method) -> None:
    if report is not None:
        elapsed = time.perf_counter() - t_start
        detail = "" if method is None else METHOD_NAMES.get(method, method)
        report(Progress(task, "solve", done, total, elapsed, detail=detail, finished=not detail))


def format_guess_table(rows: Sequence[dict]) -> str:
    """The rows of `compare_stewart_anitescu` as a table, one block per method."""
    head = (
        f"{'method':<15}{'x0 guess':>9}  {'x0 found':>15}  {'|x0 - x0*|':>10}  "
        f"{'cost V':>15}  {'|V - V*|':>9}  status"
    )
    lines = [head, "-" * len(head)]
    previous = None
    for r in rows:
        if previous is not None and r["method"] != previous:
            lines.append("")
        name = METHOD_NAMES.get(r["method"], r["method"]) if r["method"] != previous else ""
        previous = r["method"]
        lines.append(
            f"{name:<15}{r['guess']:>9.2f}  {r['x0']:>15.11f}  {r['x0_error']:>10.1e}  "
            f"{r['cost']:>15.11f}  {r['cost_error']:>9.1e}  {r['status']}"
        )
    return "\n".join(lines)


def _distinct(values: Sequence[float], tol: float = 1e-6) -> list[float]:
    out: list[float] = []
    for v in sorted(values):
        if not out or v - out[-1] > tol:
            out.append(v)
    return out


def format_verdicts(rows: Sequence[dict]) -> str:
    """One line per method: how many guesses reach the optimum, where the others end."""
    lines = []
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        ok = [r for r in mine if r["status"] == Status.SOLVED]
        found = [r for r in ok if r["x0_error"] <= SA_FOUND_TOL]
        wrong = [r for r in ok if r["x0_error"] > SA_FOUND_TOL]
        text = f"{len(found)}/{len(mine)} reach x0*"
        if found:
            text += f" (|x0 - x0*| <= {max(r['x0_error'] for r in found):.1e})"
        if wrong:
            points = _distinct([r["x0"] for r in wrong])
            shown = ", ".join(f"{p:.4f}" for p in points[:4]) + (", ..." if len(points) > 4 else "")
            noun = "point" if len(points) == 1 else "points"
            text += (
                f"; {len(wrong)} stop at spurious {noun} x0 = {shown}"
                f" (|x0 - x0*| >= {min(r['x0_error'] for r in wrong):.1e})"
            )
        if len(ok) < len(mine):
            text += f"; {len(mine) - len(ok)} failed"
        lines.append(f"{METHOD_NAMES.get(method, method) + ':':<15}{text}")
    return "\n".join(lines)


# -- sliding-mode OCP ------------------------------------------------------------

#: Initial state ``(q1, q2, v1, v2)``, terminal position and horizon.
X0 = np.array([2.0 * math.pi / 3.0, math.pi / 3.0, 0.0, 0.0])
Q_TARGET = np.array([-math.pi / 6.0, -math.pi / 4.0])
T_FINAL = 4.0
#: Bounds of the sliding-mode OCP: ``|v_i| <= V_MAX``, ``|u_i| <= U_MAX``.
V_MAX = 2.0
U_MAX = 10.0
#: Coefficients of the switching functions ``c1 = q1 + C_A q2^2``, ``c2 = C_B q1^3 + q2``.
C_A = 0.15
C_B = 0.05

#: Fixed controls of the sliding-mode system (one pair per ``T / 6``) whose
#: trajectory passes all four kinds of events: a slide starts on c2, then on
#: c1 (both surfaces), the slide on c2 ends when ``v2`` reaches -1, then c1's.
EVENT_CONTROLS = np.array(
    [
        (-0.1463, -0.2065),
        (-0.2165, -0.3056),
        (-0.3907, -0.5514),
        (-0.7523, -0.8719),
        (-0.7092, -0.4792),
        (-0.2038, -0.1377),
    ]
)
EVENT_CONTROLS.setflags(write=False)

#: Default discretisation of the sliding-mode OCP.
SLIDING_MODE_DEFAULTS = {"n_intervals": 6, "scheme": "radau_iia", "n_stages": 3, "n_elements": 2}
#: Tolerances of DOP853 in `reference_resimulate` (those of `fesd.reference`).
REFERENCE_TOLERANCES = {"rtol": 1e-13, "atol": 1e-13}
#: Below this, a terminal error measured by the reference is integration and
#: rounding noise (DOP853 at 1e-13 over a dozen restarts), not a ratio to quote.
ROUNDING_LEVEL = 1e-12
#: Header of the terminal-error column of `format_table`.
ERROR_COLUMN = "terminal error (reference)"


def sliding_mode_model() -> FilippovModel:
    """``qdot = -sign(c(q)) + v``, ``vdot = u``, with ``c(q) = (q1 + 0.15 q2^2, 0.05 q1^3 + q2)``.

    A sum of two Filippov subsystems, one per switching function, plus the
    smooth part ``(v, u)``.
    """
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    q1, q2, v = x[0], x[1], x[2:]
    c1 = q1 + C_A * q2**2
    c2 = C_B * q1**3 + q2
    e1, e2 = ca.DM([1, 0, 0, 0]), ca.DM([0, 1, 0, 0])
    return FilippovModel(
        x,
        u=u,
        subsystems=[(c1, [-e1, e1]), (c2, [-e2, e2])],
        f0=ca.vertcat(v, u),
        name="sliding_mode",
    )


def sliding_mode_ocp(method: str = "fesd", **options) -> Ocp:
    """``min int_0^4 u'u + v'v dt`` from `X0` to ``q(4) = Q_TARGET``, ``|v| <= 2``, ``|u| <= 10``.

    Parameters
    ----------
    method : str
        One of `fesd.optimal_control.METHODS`.
    **options
        ``n_intervals`` and any `Ocp` option; defaults ``n_intervals=6``,
        ``scheme="radau_iia"``, ``n_stages=3``, ``n_elements=2``.
    """
    opts = with_defaults(SLIDING_MODE_DEFAULTS, options)
    n_intervals = opts.pop("n_intervals")
    model = sliding_mode_model()
    x, u = model.x, model.u
    q, v = x[:2], x[2:]
    ocp = Ocp(model, t_final=T_FINAL, n_intervals=n_intervals, method=method, **opts)
    ocp.minimize(ocp.integral(ca.sumsqr(u) + ca.sumsqr(v)))
    ocp.subject_to(ocp.at_t0(x) == X0)
    ocp.subject_to(ocp.bounded(-V_MAX, v, V_MAX))
    ocp.subject_to(ocp.bounded(-U_MAX, u, U_MAX))
    ocp.subject_to(ocp.at_tf(q) == Q_TARGET)
    return ocp


def reference_resimulate(
    model: FilippovModel,
    x0,
    t_final: float,
    u,
    *,
    rtol: float = REFERENCE_TOLERANCES["rtol"],
    atol: float = REFERENCE_TOLERANCES["atol"],
) -> ReferenceSolution:
    """Apply piecewise-constant OCP controls to the independent reference integrator.

    The referee of an optimal control: `fesd.reference.reference_solution`
    (SciPy DOP853 between events, exact event location, sliding by
    equivalent control). It shares nothing with fesd's discretisation but
    the model, so it can judge FESD's (and any other method's) controls.

    Parameters
    ----------
    model : FilippovModel
        A step-form model or a sum of scalar Filippov subsystems (see
        `fesd.reference`).
    x0 : array_like, shape (n_x,)
    t_final : float
    u : array_like, shape (N, n_u)
        One control per control interval (`OcpResult.u`), applied on ``N``
        equal intervals of ``[0, t_final]``.
    rtol, atol : float
        Tolerances of DOP853; default `REFERENCE_TOLERANCES` (1e-13).

    Returns
    -------
    ReferenceSolution
        With ``x_final``, ``events`` and ``state_at(t)``.

    Raises
    ------
    ValueError
        Bad ``u`` shape, or a model `fesd.reference` does not handle.
    RuntimeError
        The reference integration failed (see `reference_solution`).
    """
    u_arr = np.asarray(u, dtype=float)
    if u_arr.ndim != 2 or u_arr.shape[1] != model.n_u:
        raise ValueError(f"u: expected shape (N, {model.n_u}), got {u_arr.shape}")
    return reference_solution(model, x0, t_final, u=u_arr, rtol=rtol, atol=atol)


def terminal_error(result: ReferenceSolution | OcpResult) -> float:
    """``max |q(T) - Q_TARGET|`` of a sliding-mode trajectory.

    Pass the `ReferenceSolution` of `reference_resimulate` for the true
    terminal error of a control; an `OcpResult` gives the discrete
    solution's own value (zero up to the NLP tolerance, by its constraint).
    """
    return float(np.max(np.abs(np.asarray(result.x_final)[:2] - Q_TARGET)))


def compare_sliding_mode(
    methods: Sequence[str] = ("fesd", "time_stepping"), progress: ProgressArg = False, **options
) -> list[dict]:
    """Solve the sliding-mode OCP with each method on the same grid and judge the controls.

    Each method's optimal controls are applied to the independent reference
    integrator (`reference_resimulate`); the ``terminal_error`` of a row is
    measured there, never by fesd's own simulation.

    Parameters
    ----------
    methods : sequence of str
    progress : bool or callable, optional
        As for `fesd.simulate`: counts the solves (task ``"sliding-mode"``,
        unit ``"solve"``) and is passed on to each solve (its NLPs: a fine
        grid takes long per solve).
    **options
        Options of `sliding_mode_ocp` (``n_intervals``, ``n_elements``,
        ``n_stages``, ``scheme``, ...).

    Returns
    -------
    list of dict
        One row per method: ``method, cost, terminal_error`` (``max |q(4) -
        Q_TARGET|`` of the reference solution; NaN if the OCP or the
        reference integration failed), ``cpu_time`` (the OCP's
        `OcpResult.solve_time`), ``switch_times``, ``status`` (``"failed"``
        if the OCP or the reference integration failed), ``message``,
        ``nlp_solves``, ``polished``, ``branch_solves``, ``result`` (the
        `OcpResult`), ``reference`` (the `ReferenceSolution`, or None) and
        ``options`` (the effective discretisation).
    """
    effective = with_defaults(SLIDING_MODE_DEFAULTS, options)
    # Invalid options fail here, before any solve.
    ocps = [sliding_mode_ocp(m, **_for_method(m, options)) for m in methods]
    report = reporter(progress)
    t_start = time.perf_counter()
    rows = []
    for method, ocp in zip(methods, ocps, strict=True):
        res = ocp.solve(progress=report)
        ref = None
        err = math.nan
        status, message = res.status, res.message
        if res.success:
            try:
                ref = reference_resimulate(ocp.model, X0, T_FINAL, res.u)
            except RuntimeError as exc:
                status, message = Status.FAILED, f"reference integration failed: {exc}"
            else:
                err = terminal_error(ref)
        rows.append(
            {
                "method": method,
                "cost": res.cost,
                "terminal_error": err,
                "cpu_time": res.solve_time,
                "switch_times": np.asarray(res.switch_times, dtype=float),
                "status": status,
                "message": message,
                "nlp_solves": res.nlp_solves,
                "polished": res.polished,
                "branch_solves": res.branch_solves,
                "result": res,
                "reference": ref,
                "options": effective,
            }
        )
        _report_solve(report, "sliding-mode", len(rows), len(ocps), t_start, method)
    _report_solve(report, "sliding-mode", len(rows), len(ocps), t_start, None)
    return rows


def format_table(rows: Sequence[dict]) -> str:
    """The rows of `compare_sliding_mode` as a table, with a header explaining the columns."""
    if not rows:
        return "(no results)"
    tol = REFERENCE_TOLERANCES
    legend = [
        ("cost", "objective of the discrete OCP solution"),
        (ERROR_COLUMN, "max |q(4) - q_target| when the optimal controls are applied to"),
        ("", "the independent reference integrator fesd.reference (event-driven"),
        ("", f"DOP853, rtol = {tol['rtol']:.0e}, atol = {tol['atol']:.0e}, exact event location),"),
        ("", "not to fesd's own simulation"),
        ("solve time", "wall clock of Ocp.solve (homotopy and branch NLP)"),
        ("NLPs", "relaxed NLPs of the homotopy + branch NLP attempts (exact, final)"),
        ("switch times", "of the discrete solution: where its active set changes"),
    ]
    cols = ("method", "status", "cost", ERROR_COLUMN, "solve time", "NLPs", "switch times")
    cells = []
    for row in rows:
        err = row["terminal_error"]
        cells.append(
            (
                METHOD_NAMES.get(row["method"], row["method"]),
                row["status"],
                f"{row['cost']:.8f}",
                "-" if math.isnan(err) else f"{err:.2e}",
                f"{row['cpu_time']:.2f} s",
                f"{row['nlp_solves']}+{row['branch_solves']}",
                " ".join(f"{t:.4f}" for t in row["switch_times"]) or "-",
            )
        )
    widths = [max(len(c), *(len(cell[k]) for cell in cells)) for k, c in enumerate(cols)]
    right = (False, False, True, True, True, True, False)

    def line(values) -> str:
        parts = [
            v.rjust(w) if r else v.ljust(w) for v, w, r in zip(values, widths, right, strict=True)
        ]
        return "  " + "  ".join(parts).rstrip()

    key = max(len(k) for k, _ in legend) + 2
    out = [f"  {k:<{key}}{v}" for k, v in legend]
    out += ["", line(cols), line(["-" * w for w in widths])]
    out += [line(cell) for cell in cells]
    ok = {row["method"]: row["terminal_error"] for row in rows if row["status"] == Status.SOLVED}
    e_fesd, e_ts = ok.get("fesd", math.nan), ok.get("time_stepping", math.nan)
    if e_fesd >= ROUNDING_LEVEL and e_ts > 0:
        out += [
            "",
            f"  By the reference, the FESD controls reach the target {e_ts / e_fesd:.1e} times",
            "  more accurately than the time-stepping ones.",
        ]
    elif e_fesd < ROUNDING_LEVEL and e_ts > 0:
        out += [
            "",
            f"  By the reference, the FESD controls reach the target to rounding level "
            f"({e_fesd:.1e});",
            f"  the time-stepping ones miss it by {e_ts:.1e}.",
        ]
    return "\n".join(out)


# -- plot data ---------------------------------------------------------------------


def sliding_mode_plot_data(rows: Sequence[dict]) -> dict:
    """Keyword arguments of `fesd.plot.plot_ocp` for the rows of `compare_sliding_mode`.

    The solved methods under their display names (`METHOD_NAMES`), each with
    the reference re-simulation of its optimal controls (where that
    succeeded), the model (for switch labels), the terminal target of ``q``,
    the bounds on ``v`` and ``u``, positions and velocities on separate axes.
    Methods whose OCP failed are left out.

    Examples
    --------
    >>> from fesd.plot import plot_ocp
    >>> rows = compare_sliding_mode()  # doctest: +SKIP
    >>> plot_ocp(**sliding_mode_plot_data(rows), path="sliding_mode.png")  # doctest: +SKIP
    """
    solved = [r for r in rows if r["result"].success]
    return {
        "results": {METHOD_NAMES.get(r["method"], r["method"]): r["result"] for r in solved},
        "references": {
            METHOD_NAMES.get(r["method"], r["method"]): r["reference"]
            for r in solved
            if r["reference"] is not None
        },
        "model": sliding_mode_model(),
        "targets": {i: float(q) for i, q in enumerate(Q_TARGET)},
        "state_bounds": {i: (-V_MAX, V_MAX) for i in (2, 3)},
        "control_bounds": {j: (-U_MAX, U_MAX) for j in (0, 1)},
        "state_groups": (("position $q$", (0, 1)), ("velocity $v$", (2, 3))),
        "state_labels": ("$q_1$", "$q_2$", "$v_1$", "$v_2$"),
        "control_labels": ("$u_1$", "$u_2$"),
        "switch_labels": ("$c_1$", "$c_2$"),
    }


def stewart_anitescu_plot_data(rows: Sequence[dict]) -> dict:
    """Keyword arguments of `fesd.plot.plot_ocp` for the rows of `compare_stewart_anitescu`.

    For each method, its solution of lowest cost over the initial guesses
    (methods without a successful solve are left out), each with the
    reference trajectory (`reference_resimulate`) from the initial state it
    found, so that a method's discrete solution can be compared with what
    the system really does from there.
    """
    model = stewart_anitescu_model()
    best: dict[str, OcpResult] = {}
    for r in rows:
        name = METHOD_NAMES.get(r["method"], r["method"])
        res = r["result"]
        if res.success and (name not in best or res.cost < best[name].cost):
            best[name] = res
    return {
        "results": best,
        "references": {
            name: reference_resimulate(model, res.x0, SA_T_FINAL, res.u)
            for name, res in best.items()
        },
        "model": model,
        "state_labels": ("$x$",),
    }


# -- contact OCPs ------------------------------------------------------------------

#: Gravity of the contact examples [m/s^2].
GRAVITY = 9.81

#: The box-pushing problem: horizon, friction coefficient, target position.
PUSH_BOX = {"t_final": 2.0, "mu": 0.3, "target": 1.0}

#: The ball with thrust: horizon, restitution, initial and final height.
BALL_THRUST = {"t_final": 1.2, "e": 0.8, "y0": 1.0, "y_final": 0.8}


def push_box_model() -> ContactModel:
    """A box on the ground: ``q = (x, y)``, ``f_c = y``, horizontal force ``u``."""
    q, v, u = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("u")
    return ContactModel(
        q, v, f_c=q[1], f_v=ca.vertcat(u, -GRAVITY), e=0.0, mu=PUSH_BOX["mu"], u=u, name="box"
    )


def push_box_ocp(
    method: str = "fesd", n_intervals: int = 8, model: ContactModel | None = None
) -> tuple[ContactOcp, dict]:
    """The box-pushing OCP (`PUSH_BOX`) and the keywords of its ``solve`` (guesses).

    Radau IIA ``n_s = 3``, 2 elements per interval, auxiliary acceleration 100.
    ``model``: `push_box_model` unless given.
    """
    model = push_box_model() if model is None else model
    q, v = model.q, model.v
    T, target = PUSH_BOX["t_final"], PUSH_BOX["target"]
    options = TimeFreezingOptions(aux_acceleration=100.0)
    ocp = _least_effort(model, T, n_intervals, 2, method, options)
    ocp.subject_to(ocp.at_t0(ca.vertcat(q, v)) == [0, 0, 0, 0])
    ocp.subject_to(ocp.at_tf(q[0]) == target)
    ocp.subject_to(ocp.at_tf(v[0]) == 0.0)
    guess = {"q_guess": lambda t: [target * t / T, 0.0], "u_guess": [3.0]}
    return ocp, guess


def _least_effort(
    model: ContactModel,
    t_final: float,
    n_intervals: int,
    n_elements: int,
    method: str,
    options: TimeFreezingOptions,
) -> ContactOcp:
    """A `ContactOcp` minimising ``int_0^T u^2 dt``, Radau IIA ``n_s = 3``."""
    ocp = ContactOcp(
        model,
        t_final=t_final,
        n_intervals=n_intervals,
        n_elements=n_elements,
        n_stages=3,
        method=method,
        time_freezing=options,
    )
    ocp.minimize(ocp.integral(model.u**2))
    return ocp


def ball_thrust_model() -> ContactModel:
    """A ball over the ground: height ``y``, ``f_c = y``, vertical thrust ``u``."""
    y, v, u = ca.SX.sym("y"), ca.SX.sym("v"), ca.SX.sym("u")
    return ContactModel(
        y, v, f_c=y, f_v=-GRAVITY + u, e=BALL_THRUST["e"], u=u, name="ball with thrust"
    )


def ball_thrust_ocp(
    method: str = "fesd", model: ContactModel | None = None
) -> tuple[ContactOcp, dict]:
    """The ball-with-thrust OCP (`BALL_THRUST`) and the keywords of its ``solve``.

    6 control intervals, Radau IIA ``n_s = 3``, 3 elements each, switched
    elastic impacts with auxiliary acceleration 10. The guess is the
    uncontrolled motion (free fall and bounces) by the referee.
    """
    model = ball_thrust_model() if model is None else model
    y, v = model.q, model.v
    T, y0 = BALL_THRUST["t_final"], BALL_THRUST["y0"]
    options = TimeFreezingOptions(elastic="switched", aux_acceleration=10.0)
    ocp = _least_effort(model, T, 6, 3, method, options)
    ocp.subject_to(ocp.at_t0(ca.vertcat(y, v)) == [y0, 0.0])
    ocp.subject_to(ocp.at_tf(ca.vertcat(y, v)) == [BALL_THRUST["y_final"], 0.0])
    free = contact_reference(model, [y0], [0.0], T, u=[0.0])
    guess = {
        "q_guess": lambda t: free.state_at(min(t, T))[0],
        "v_guess": lambda t: free.state_at(min(t, T))[1],
        "u_guess": [0.0],
    }
    return ocp, guess


def contact_referee(
    model: ContactModel, result: ContactOcpResult, q0, v0, t_final: float
) -> tuple[ContactReference, float]:
    """The referee's solution under ``result``'s controls from ``(q0, v0)`` over
    ``[0, t_final]``, and the largest difference of ``result``'s final ``q`` and
    ``v`` from it."""
    ref = contact_reference(model, q0, v0, t_final, u=result.u)
    diff = np.r_[result.q_final - ref.q_final, result.v_final - ref.v_final]
    return ref, float(np.max(np.abs(diff)))
