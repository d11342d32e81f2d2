"""Certified local infeasibility of the active-set method, against independent references.

The references are LPs and a MILP written here from the problem data with
`scipy.optimize` (``linprog``, ``milp``), never by fesd: every branch of the
infeasible MPCC as an LP, and the global minimum of its l1 violation over all
branches as a MILP.
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest
import scipy.optimize as so

from fesd.mpcc import Mpcc, solve
from fesd.mpcc.infeasibility import l1_violation, minimise_violation

K = 3  # copies of the two-variable core


def _cores(*, closed: bool, w0: float | tuple[float, float] = 0.5) -> Mpcc:
    """``K`` copies of ``0 <= x ⟂ y >= 0, x + y >= 1, y - x <= 0.2`` (and, if
    ``closed``, ``x - y <= 0.2``), ``0 <= x, y <= 10``, objective
    ``|x - 0.3|^2 + |y - 0.7|^2``.

    Closed: on ``x = 0``, ``y >= 1`` and ``y <= 0.2``; on ``y = 0`` the same
    for ``x``: no branch is feasible, while every relaxation ``x y <= sigma``
    with ``sigma >= 0.24`` is. Open: the branch ``y = 0`` is feasible
    (``x >= 1``), ``x = 0`` is not, and a start near ``y > x`` heads for it.
    """
    x, y = ca.SX.sym("x", K), ca.SX.sym("y", K)
    rows = [x + y, y - x] + ([x - y] if closed else [])
    lbg = np.r_[np.ones(K), np.full((len(rows) - 1) * K, -np.inf)]
    ubg = np.r_[np.full(K, np.inf), np.full((len(rows) - 1) * K, 0.2)]
    start = np.broadcast_to(np.asarray(w0, float), (2,))
    return Mpcc(
        w=ca.vertcat(x, y),
        p=ca.SX(0, 1),
        f=ca.sumsqr(x - 0.3) + ca.sumsqr(y - 0.7),
        g=ca.vertcat(*rows),
        lbg=lbg,
        ubg=ubg,
        G=x,
        H=y,
        lbw=0.0,
        ubw=10.0,
        w0=np.repeat(start, K),
        p0=[],
    )


def _rows(closed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear constraints ``lo <= A [x; y] <= hi`` of `_cores`, written out."""
    eye = np.eye(K)
    A = [np.hstack([eye, eye]), np.hstack([-eye, eye])]
    lo, hi = [np.ones(K), np.full(K, -np.inf)], [np.full(K, np.inf), np.full(K, 0.2)]
    if closed:
        A.append(np.hstack([eye, -eye]))
        lo.append(np.full(K, -np.inf))
        hi.append(np.full(K, 0.2))
    return np.vstack(A), np.concatenate(lo), np.concatenate(hi)


def _branch_is_feasible(closed: bool, zero_x: tuple[bool, ...]) -> bool:
    """LP feasibility of one branch (``x_i = 0`` where ``zero_x[i]``, else ``y_i = 0``)."""
    A, lo, hi = _rows(closed)
    bounds = [(0.0, 0.0) if z else (0.0, 10.0) for z in zero_x]
    bounds += [(0.0, 10.0) if z else (0.0, 0.0) for z in zero_x]
    rows = np.vstack([A, -A])
    rhs = np.concatenate([hi, -lo])
    keep = np.isfinite(rhs)
    res = so.linprog(np.zeros(2 * K), A_ub=rows[keep], b_ub=rhs[keep], bounds=bounds)
    return res.status == 0  # 2: infeasible


def _global_l1_violation(closed: bool) -> float:
    """``min psi`` over the box, all branches at once: a MILP with one binary per pair.

    Columns ``x, y (K each), s (rows), t_x, t_y (K each), z (K)``: ``s`` the
    rows' violations, ``t`` the pair's cost on its branch (``x, y >= 0`` by the
    bounds, so a pair's cost is its zero side's value): ``t_x >= x - 10 z``,
    ``t_y >= y - 10 (1 - z)``.
    """
    A, lo, hi = _rows(closed)
    m = A.shape[0]
    n = 2 * K + m + 3 * K
    eye = np.eye(K)
    cons = []
    # lo <= A w + s (lower rows), A w - s <= hi (upper rows).
    lower, upper = np.isfinite(lo), np.isfinite(hi)
    S = np.eye(m)
    block = np.zeros((m, n))
    block[:, : 2 * K] = A
    block[:, 2 * K : 2 * K + m] = S
    cons.append(so.LinearConstraint(block[lower], lo[lower], np.inf))
    block = block.copy()
    block[:, 2 * K : 2 * K + m] = -S
    cons.append(so.LinearConstraint(block[upper], -np.inf, hi[upper]))
    c0 = 2 * K + m
    tx = np.zeros((K, n))
    tx[:, c0 : c0 + K], tx[:, :K], tx[:, c0 + 2 * K :] = eye, -eye, 10 * eye
    cons.append(so.LinearConstraint(tx, 0.0, np.inf))
    ty = np.zeros((K, n))
    ty[:, c0 + K : c0 + 2 * K], ty[:, K : 2 * K], ty[:, c0 + 2 * K :] = eye, -eye, -10 * eye
    cons.append(so.LinearConstraint(ty, -10.0, np.inf))
    c = np.r_[np.zeros(2 * K), np.ones(m + 2 * K), np.zeros(K)]
    ub = np.r_[np.full(2 * K, 10.0), np.full(m + 2 * K, np.inf), np.ones(K)]
    integrality = np.r_[np.zeros(n - K), np.ones(K)]
    res = so.milp(c, constraints=cons, integrality=integrality, bounds=so.Bounds(0, ub))
    assert res.status == 0
    return float(res.fun)


def _psi(closed: bool, w: np.ndarray) -> float:
    """The l1 measure at ``w`` from the rows written out (not fesd's evaluation)."""
    A, lo, hi = _rows(closed)
    v = A @ w
    rows = np.maximum(lo - v, 0) + np.maximum(v - hi, 0)
    x, y = w[:K], w[K:]
    return float(
        rows.sum() + np.minimum(np.abs(x) + np.maximum(-y, 0), np.abs(y) + np.maximum(-x, 0)).sum()
    )


def test_the_references_see_the_closed_cores_infeasible_and_the_open_ones_not() -> None:
    branches = list(itertools.product((True, False), repeat=K))
    assert not any(_branch_is_feasible(True, b) for b in branches)
    assert [_branch_is_feasible(False, b) for b in branches] == [
        not any(b) for b in branches
    ]  # only y = 0 everywhere
    # The MILP: each closed core costs at least 0.4 (e.g. x = 0.4, y = 0.6: the
    # rows hold, the pair is 0.4 off), the open ones nothing.
    assert _global_l1_violation(True) == pytest.approx(0.4 * K, abs=1e-9)
    assert _global_l1_violation(False) == pytest.approx(0.0, abs=1e-9)


def test_an_mpcc_infeasible_by_construction_is_certified_infeasible() -> None:
    result = solve(_cores(closed=True), time_limit=30.0)
    assert result.status == "infeasible", result.message
    assert not result.success
    cert = result.infeasibility
    assert cert is not None and cert.stationary
    # The point is a minimiser of the measure: fesd's value, the value at the
    # returned point from the rows written out, and the MILP's global minimum
    # agree (IPOPT's tol 1e-10 on the slacks of six pairs and nine rows).
    assert cert.violation == pytest.approx(_psi(True, result.w), abs=1e-9)
    assert cert.violation == pytest.approx(_global_l1_violation(True), abs=1e-7)
    assert cert.lpec_bound >= cert.violation * (1 - cert.descent_tol)
    assert "locally infeasible" in result.message
    (phase,) = [ph for ph in result.phases if ph.name == "infeasibility"]
    assert phase.nlps >= 1 and phase.lpecs >= 1


def test_the_measure_descends_from_a_tied_start_to_its_minimum() -> None:
    # At the origin both branch costs of every pair are 0: the pairs are tied.
    # The measure (K rows x + y >= 1 violated by 1) must come down to 0.4 K.
    mpcc = _cores(closed=True)
    p = np.zeros(0)
    start = np.zeros(2 * K)
    assert l1_violation(mpcc, start, p)[0] == pytest.approx(K)
    assert bool(np.all(l1_violation(mpcc, start, p)[2]))
    out = minimise_violation(mpcc, start, p)
    assert out.certificate is not None
    assert out.violation == pytest.approx(0.4 * K, abs=1e-7)


@pytest.mark.parametrize("w0", [(0.4, 0.6), (0.0, 1.0), 0.5])
def test_a_feasible_mpcc_started_on_its_infeasible_branch_is_solved(w0) -> None:
    # The start's own branch (x = 0, y > x) is infeasible, as the LPs say; the
    # solver must find the branch y = 0, where the objective's minimiser is
    # x = 1 (the bound x >= 1 from x + y >= 1), f = K (0.7^2 + 0.7^2).
    mpcc = _cores(closed=False, w0=w0)
    result = solve(mpcc, time_limit=30.0)
    assert result.status == "solved", result.message
    assert result.infeasibility is None
    np.testing.assert_allclose(result.w, np.r_[np.ones(K), np.zeros(K)], atol=1e-8)
    assert result.f == pytest.approx(K * 0.98, rel=1e-9)


def test_a_feasible_mpcc_is_not_called_infeasible_when_phase_one_stops_short() -> None:
    # One relaxed NLP only and no fallback: Phase I ends far from any branch
    # (residual ~0.4); what follows must find the feasible branch, not certify.
    mpcc = _cores(closed=False, w0=(0.4, 0.6))
    result = solve(mpcc, time_limit=30.0, max_homotopy_iter=1, fallback_relaxations=())
    assert result.status != "infeasible", result.message
    assert result.status == "solved", result.message
    np.testing.assert_allclose(result.w, np.r_[np.ones(K), np.zeros(K)], atol=1e-8)


def test_the_measure_finds_zero_on_a_feasible_mpcc() -> None:
    # From (0.6, 0.4) the cheaper branch is y = 0, feasible: no certificate.
    mpcc = _cores(closed=False)
    out = minimise_violation(mpcc, np.repeat([0.6, 0.4], K), np.zeros(0))
    assert out.certificate is None
    assert out.violation <= 1e-9
    assert _psi(False, out.w) <= 1e-9


def test_no_time_for_the_infeasibility_search_ends_at_the_time_limit() -> None:
    # The violation measure's NLP is not built with less than twice the build time
    # left; taken as 1e6 s here, the search cannot start after Phase I: the
    # unsolved, uncertified end is a time limit, never a bare failure.
    from fesd.mpcc import ActiveSetOptions, ActiveSetSolver, HomotopyOptions

    solver = ActiveSetSolver(_cores(closed=True), ActiveSetOptions(), HomotopyOptions())
    solver._build_time = 1e6
    result = solver.solve(time_limit=30.0)
    assert result.status == "time_limit", result.message
    assert result.infeasibility is None
    assert "no time left for the infeasibility search" in result.message


def test_infeasibility_lpecs_zero_turns_the_certificate_off() -> None:
    result = solve(_cores(closed=True), time_limit=30.0, infeasibility_lpecs=0)
    assert result.status != "infeasible" and result.infeasibility is None
    with pytest.raises(ValueError, match="infeasibility_lpecs"):
        solve(_cores(closed=True), infeasibility_lpecs=-1)


def test_the_branch_search_finds_the_feasible_branch_or_exhausts_them() -> None:
    # Open cores: the branch y = 0 of every pair is feasible (the LPs above),
    # found from the origin; closed cores: every branch is pruned.
    from fesd.mpcc.infeasibility import ViolationNlp, dive

    p = np.zeros(0)
    mpcc = _cores(closed=False, w0=(0.4, 0.6))
    outcome, w, mask, nodes = dive(mpcc, mpcc.w0, p, nlp=ViolationNlp(mpcc))
    assert outcome == "feasible" and nodes <= 4 * K + 8
    np.testing.assert_array_equal(mask, np.zeros(K))  # y = 0: H is the zero side
    assert _psi(False, w) <= 1e-8 and np.all(np.abs(w[K:]) <= 1e-9)
    mpcc = _cores(closed=True)
    outcome, w, _, nodes = dive(mpcc, mpcc.w0, p, nlp=ViolationNlp(mpcc))
    assert (outcome, w) == ("exhausted", None)
    # Certified with the search exhausted.
    result = solve(mpcc, time_limit=30.0)
    assert result.infeasibility.search == "exhausted"
    assert "branch search: exhausted" in result.message


# -- feasible within the bound tolerance (NOSBENCH RFB1S) ------------------------


def _floor_pair(c: float) -> Mpcc:
    """``0 <= c + u_1 + u_2 ⟂ y >= 0``, ``y >= 1``, ``u >= 0``, objective
    ``(y - 2)^2 + (u_1 - 1)^2 + (u_2 - 1)^2``: the side's floor ``c`` is data.

    ``y >= 1`` leaves only ``c + u_1 + u_2 = 0``: with exact bounds no point is
    feasible; with the ``u_i`` allowed ``t`` below 0, exactly when ``2 t >= c``.
    Where it is, the optimum is ``u_1 = u_2 = -c/2`` (the objective is
    symmetric and the sum fixed), ``y = 2``, ``f = 2 (1 + c/2)^2``: for
    ``c = 2e-9`` the bounds are violated by 1e-9 (NOSBENCH's strict check allows
    1e-6), for ``c = 2e-3`` by 1e-3 at least.
    """
    u, y = ca.SX.sym("u", 2), ca.SX.sym("y")
    return Mpcc(
        w=ca.vertcat(u, y),
        p=ca.SX(0, 1),
        f=(y - 2) ** 2 + ca.sumsqr(u - 1),
        g=y,
        lbg=[1.0],
        ubg=[np.inf],
        G=c + u[0] + u[1],
        H=y,
        lbw=[0.0, 0.0, 0.0],
        ubw=[10.0, 10.0, 10.0],
        w0=[0.5, 0.5, 1.5],
        p0=[],
    )


def test_an_mpcc_feasible_only_within_the_bound_tolerance_is_solved_not_infeasible() -> None:
    c = 2e-9
    mpcc = _floor_pair(c)
    result = solve(mpcc, time_limit=30.0)
    assert result.status == "solved", result.message
    assert result.infeasibility is None
    w = result.w
    # NOSBENCH's strict check, from the data written out: bounds and rows within
    # 1e-6, complementarity min(|G|, |H|) <= 1e-9.
    bound_violation = max(np.max(-w[:2]), 0.0)
    assert 0.5e-9 <= bound_violation <= 1e-6  # it had to leave the bounds, within tolerance
    assert w[2] >= 1.0 - 1e-6
    assert min(abs(c + w[0] + w[1]), abs(w[2])) <= 1e-9
    # The optimum of the closed form (IPOPT's tol 1e-10 on a problem of size 1).
    np.testing.assert_allclose(w, [-c / 2, -c / 2, 2.0], atol=1e-8)
    assert result.f == pytest.approx(2 * (1 + c / 2) ** 2, abs=1e-8)


def test_an_mpcc_infeasible_beyond_the_bound_tolerance_is_still_certified() -> None:
    # c = 2e-3: the side vanishes only with the u_i 1e-3 below their bounds.
    result = solve(_floor_pair(2e-3), time_limit=30.0)
    assert result.status == "infeasible", result.message
    assert result.infeasibility is not None and result.infeasibility.stationary
    assert result.infeasibility.bound_tol == pytest.approx(0.9e-6)


def _steep(k: float) -> Mpcc:
    """``x = 1e-3 + k u``, ``y >= 1``, ``0 <= x ⟂ y >= 0``, ``u >= 0``: ``x = 0`` needs
    ``u = -1e-3 / k``. Over the exact box the least l1 violation is 1e-3 (``x`` or
    the row), over the box widened by ``t`` it is ``max(1e-3 - k t, 0)``."""
    u, x, y = ca.SX.sym("u"), ca.SX.sym("x"), ca.SX.sym("y")
    return Mpcc(
        w=ca.vertcat(u, x, y),
        p=ca.SX(0, 1),
        f=(y - 2) ** 2 + (u - 1) ** 2,
        g=ca.vertcat(x - k * u, y),
        lbg=[1e-3, 1.0],
        ubg=[1e-3, np.inf],
        G=x,
        H=y,
        lbw=[0.0, 0.0, 0.0],
        ubw=[10.0, 10.0, 10.0],
        w0=[0.0, 1e-3, 1.5],
        p0=[],
    )


@pytest.mark.parametrize(
    ("k", "bound_tol", "least"),
    [(1e6, 0.0, 1e-3), (1e6, 9e-7, 0.0), (1.0, 9e-7, 1e-3 - 9e-7)],
)
def test_the_measure_is_taken_over_the_box_widened_by_the_bound_tolerance(
    k, bound_tol, least
) -> None:
    mpcc = _steep(k)
    out = minimise_violation(mpcc, mpcc.w0, np.zeros(0), bound_tol=bound_tol, feasible_tol=1e-6)
    # The closed form of the docstring; IPOPT's tol 1e-10 on three slacks.
    assert out.violation == pytest.approx(least, abs=1e-9)
    assert (out.certificate is not None) == (least > 1e-6)
    assert np.min(out.w[0]) >= -bound_tol - 1e-15
