"""Rigid bodies with contacts, written as on paper (the model layer of `fesd.contact`).

A complementarity Lagrangian system with ``n_c`` unilateral contacts:

    q' = v,
    M(q) v' = f_v(q, v, u) + sum_i ( J_n,i(q) lambda_n,i + J_t,i(q) lambda_t,i ),
    0 <= f_c,i(q)  ⟂  lambda_n,i >= 0,
    lambda_t,i in -mu_i lambda_n,i sign(J_t,i^T v)          (Coulomb friction),
    J_n,i^T v^+ = -e_i J_n,i^T v^-   when f_c,i(q) = 0 and J_n,i^T v^- < 0   (impacts),

with generalized coordinates ``q``, velocities ``v`` (both of length
``n_q``), controls ``u``, parameters ``p``, the mass matrix ``M(q)``, the
forces ``f_v`` (everything but the contact forces: gravity, springs,
actuators, Coriolis terms), the gap functions ``f_c(q) >= 0``, the normal
Jacobian ``J_n = (d f_c / d q)^T`` (derived by default) and, for contacts
with friction, the tangent Jacobian ``J_t``: one tangent direction per
contact for planar bodies (a 1-D tangent space, the exact Coulomb law), or
two per contact for bodies in space (a 2-D tangent plane). In space the
friction cone is replaced by a polyhedral one, the four-sided pyramid
``|lambda_t,i,1| <= mu_i lambda_n,i``, ``|lambda_t,i,2| <= mu_i lambda_n,i``
(Coulomb's law per tangent direction): it contains the circular cone and
agrees with it for slip along either tangent direction; for slip in
between, the friction force is up to ``sqrt(2)`` times Coulomb's and not
exactly opposite to the slip.

A `ContactModel` is only the description; `fesd.contact.TimeFreezing`
turns it into a `fesd.FilippovModel` that FESD can simulate and optimise.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from fesd._validate import (
    as_vector,
    check_number,
    check_symbols,
    symbol_id,
    symbol_ids,
    symbol_vector,
)
from fesd.model import as_column

__all__ = ["ContactModel"]

#: Smallest eigenvalue of ``M``, relative to its largest, accepted as positive.
SPD_RELATIVE = 1e-12


class ContactModel:
    """Rigid bodies with unilateral contacts, impacts and Coulomb friction.

    Parameters
    ----------
    q, v : SX, shape (n_q,)
        Generalized coordinates and velocities (purely symbolic, distinct).
    f_c : SX, shape (n_c,)
        Gap functions, one per contact: ``f_c(q) >= 0`` is the admissible
        set. Each must depend on ``q`` (and may depend on ``p``), not on
        ``v`` or ``u``.
    e : float or array_like, shape (n_c,)
        Coefficient of restitution per contact, in ``[0, 1]``: ``0`` is an
        inelastic impact (the body stays in contact), ``1`` a fully elastic one.
    mu : float or array_like, shape (n_c,)
        Friction coefficient per contact, ``>= 0`` (default 0: no friction).
    f_v : SX, shape (n_q,), optional
        Forces in ``q, v, u, p`` (default zero).
    M : SX or array_like, shape (n_q, n_q), optional
        Mass matrix in ``q, p`` (default the identity); symmetric positive
        definite. A constant matrix is checked here, one that depends on
        ``q`` at the initial state (`check_state`).
    J_n : SX, shape (n_q, n_c), optional
        Normal Jacobian, column ``i`` the gradient of ``f_c[i]``; default
        ``jacobian(f_c, q)^T``.
    J_t : SX, shape (n_q, n_c) or (n_q, 2 n_c), optional
        Tangent Jacobian. With ``n_c`` columns (planar friction)
        ``J_t[:, i]^T v`` is the tangential velocity of contact ``i``; with
        ``2 n_c`` columns (friction in space, the polyhedral cone above)
        columns ``2 i`` and ``2 i + 1`` are contact ``i``'s two tangent
        directions, which should be orthogonal to each other and to the
        normal. Needed for contacts with ``mu > 0``; with ``n_q = 2`` (a
        point in the plane) the default is the normal turned clockwise by 90
        degrees, ``(J_n[1], -J_n[0])``.
    u, p : SX, optional
        Controls and parameters (purely symbolic).
    name : str
        Used in messages and plots.

    Raises
    ------
    ValueError
        Naming the argument: shapes, symbols that are not ``q, v, u, p``,
        ``e`` outside ``[0, 1]``, negative or non-finite ``mu``, a gap
        function that does not depend on ``q`` or depends on ``v`` or ``u``,
        ``M`` not symmetric, a constant ``M`` not positive definite,
        ``J_t`` missing for a contact with friction.

    Examples
    --------
    A ball of unit mass over the ground, falling under gravity::

        q, v = ca.SX.sym("q", 2), ca.SX.sym("v", 2)  # (x, y) and (vx, vy)
        ball = ContactModel(q, v, f_c=q[1], f_v=[0, -9.81], e=0.8)
    """

    #: Tangent Jacobian; None where there is no friction and no default (n_q != 2).
    J_t: ca.SX | None

    def __init__(
        self,
        q: ca.SX,
        v: ca.SX,
        *,
        f_c: ca.SX | Sequence | float,
        e: float | Sequence[float],
        mu: float | Sequence[float] = 0.0,
        f_v: ca.SX | Sequence | float | None = None,
        M: ca.SX | Sequence | np.ndarray | None = None,
        J_n: ca.SX | None = None,
        J_t: ca.SX | None = None,
        u: ca.SX | None = None,
        p: ca.SX | None = None,
        name: str = "contact model",
    ) -> None:
        self.name = name
        n_q = self._init_symbols(q, v, u, p)
        n_c = self._init_gaps(f_c)
        self._init_coefficients(e, mu, n_c)
        self.f_v = ca.SX.zeros(n_q) if f_v is None else as_column(f_v, "f_v")
        if self.f_v.numel() != n_q:
            raise ValueError(
                f"f_v: expected {n_q} entries (one per entry of q), got {self.f_v.numel()}"
            )
        self._depends("f_v", self.f_v, ("q", "v", "u", "p"))
        self.M = self._mass_matrix(M, n_q)
        self._init_jacobians(J_n, J_t, n_q, n_c)

    def _init_symbols(self, q, v, u, p) -> int:
        """``q``, ``v``, ``u``, ``p`` checked (distinct symbols, as many ``v`` as ``q``);
        returns ``n_q``."""
        self.q = symbol_vector(q, "q")
        self.v = symbol_vector(v, "v")
        n_q = int(self.q.numel())
        if n_q == 0:
            raise ValueError("q: at least one generalized coordinate is required")
        if self.v.numel() != n_q:
            raise ValueError(
                f"v: expected {n_q} velocities (one per entry of q), got {self.v.numel()}"
            )
        self.u = symbol_vector(u, "u") if u is not None else ca.SX(0, 1)
        self.p = symbol_vector(p, "p") if p is not None else ca.SX(0, 1)
        everything = ca.vertcat(self.q, self.v, self.u, self.p)
        ids = [symbol_id(everything[i]) for i in range(everything.numel())]
        if len(set(ids)) != len(ids):
            raise ValueError("q, v, u, p: a symbol occurs twice among them")
        self._ids = {
            name: {symbol_id(s[i]) for i in range(s.numel())}
            for name, s in (("q", self.q), ("v", self.v), ("u", self.u), ("p", self.p))
        }
        return n_q

    def _init_gaps(self, f_c) -> int:
        """The gap functions, each a function of ``q`` (and ``p``); returns ``n_c``."""
        self.f_c = as_column(f_c, "f_c")
        n_c = int(self.f_c.numel())
        if n_c == 0:
            raise ValueError("f_c: at least one gap function (contact) is required")
        self._depends("f_c", self.f_c, ("q", "p"))
        for i in range(n_c):
            if not ca.depends_on(self.f_c[i], self.q):
                raise ValueError(
                    f"f_c: gap function {i} ({_short(self.f_c[i])}) does not depend on q; "
                    "a gap must change with the configuration"
                )
        return n_c

    def _init_coefficients(self, e, mu, n_c: int) -> None:
        """Restitution ``e`` in [0, 1] and friction ``mu >= 0``, per contact."""
        self.e = _per_contact(e, n_c, "e")
        if np.any((self.e < 0) | (self.e > 1)):
            i = int(np.flatnonzero((self.e < 0) | (self.e > 1))[0])
            raise ValueError(
                f"e: expected coefficients of restitution in [0, 1], got e[{i}] = {self.e[i]}"
            )
        self.mu = _per_contact(mu, n_c, "mu")
        if np.any(self.mu < 0):
            i = int(np.flatnonzero(self.mu < 0)[0])
            raise ValueError(f"mu: expected friction coefficients >= 0, got mu[{i}] = {self.mu[i]}")

    def _init_jacobians(self, J_n, J_t, n_q: int, n_c: int) -> None:
        """The normal and tangent Jacobians, given or by default (``J_t`` only in the
        plane, and needed where there is friction)."""
        if J_n is None:
            self.J_n = ca.jacobian(self.f_c, self.q).T
        else:
            self.J_n = self._matrix(J_n, (n_q, n_c), "J_n")
        if J_t is not None:
            self.J_t = self._matrix(J_t, (n_q, n_c), "J_t", also=(n_q, 2 * n_c))
            for i in np.flatnonzero(self.mu > 0):
                block = self.J_t[:, self.tangent_columns(int(i))]
                if block.is_zero():
                    raise ValueError(
                        f"J_t: contact {int(i)} has friction (mu = {self.mu[i]}) but its "
                        "tangent directions are zero"
                    )
        elif n_q == 2:
            self.J_t = ca.vertcat(self.J_n[1, :], -self.J_n[0, :])
        else:
            self.J_t = None
            if np.any(self.mu > 0):
                first = int(np.flatnonzero(self.mu > 0)[0])
                raise ValueError(
                    f"J_t: contact {first} has friction (mu = {self.mu[first]}), so its tangent "
                    f"Jacobian is needed; give J_t of shape ({n_q}, {n_c}) or "
                    f"({n_q}, {2 * n_c}) (the default exists only for a point in the "
                    "plane, n_q = 2)"
                )

    # -- sizes ------------------------------------------------------------------

    @property
    def n_q(self) -> int:
        return int(self.q.numel())

    @property
    def n_c(self) -> int:
        """Number of contacts."""
        return int(self.f_c.numel())

    @property
    def n_t(self) -> int:
        """Tangent directions per contact: 1 (planar friction) or 2 (in space)."""
        if self.J_t is None:
            return 1
        return int(self.J_t.shape[1]) // self.n_c

    def tangent_columns(self, contact: int) -> list[int]:
        """Columns of `J_t` (entries of `tangent_velocity`) of one contact."""
        return [contact * self.n_t + j for j in range(self.n_t)]

    @property
    def n_u(self) -> int:
        return int(self.u.numel())

    @property
    def n_p(self) -> int:
        return int(self.p.numel())

    @property
    def elastic(self) -> np.ndarray:
        """Boolean mask, shape (n_c,): contacts with ``e > 0``."""
        return self.e > 0

    @property
    def friction(self) -> np.ndarray:
        """Boolean mask, shape (n_c,): contacts with ``mu > 0``."""
        return self.mu > 0

    @property
    def constant_mass(self) -> bool:
        """``M`` depends on neither ``q`` nor ``p``."""
        return not ca.depends_on(self.M, ca.vertcat(self.q, self.p))

    # -- expressions ------------------------------------------------------------

    def normal_velocity(self) -> ca.SX:
        """``J_n(q)^T v``, shape (n_c,): the rate of change of every gap."""
        return ca.mtimes(self.J_n.T, self.v)

    def tangent_velocity(self) -> ca.SX:
        """``J_t(q)^T v``, shape (n_t n_c,) (zeros where ``J_t`` is not given)."""
        if self.J_t is None:
            return ca.SX.zeros(self.n_c)
        return ca.mtimes(self.J_t.T, self.v)

    def check_state(self, q0, v0, p=None) -> tuple[np.ndarray, np.ndarray]:
        """Check an initial state; return it as float arrays.

        Raises
        ------
        ValueError
            ``q0``/``v0``/``p`` of the wrong size or not finite; ``q0``
            inside an obstacle (a gap ``f_c(q0) < 0``); ``M(q0)`` not
            symmetric positive definite.
        """
        q0 = as_vector(q0, self.n_q, "q0")
        v0 = as_vector(v0, self.n_q, "v0")
        p_arr = as_vector(np.zeros(0) if p is None else p, self.n_p, "p")
        gaps = np.asarray(
            ca.Function("gap", [self.q, self.p], [self.f_c])(q0, p_arr), dtype=float
        ).ravel()
        if np.any(gaps < 0):
            i = int(np.argmin(gaps))
            raise ValueError(
                f"q0: the initial state is inside an obstacle: gap f_c[{i}] = {gaps[i]:.6g} < 0 "
                f"at q0 = {q0.tolist()}"
            )
        mass = np.asarray(ca.Function("M", [self.q, self.p], [self.M])(q0, p_arr), dtype=float)
        _check_spd(mass, f"M: at q0 = {q0.tolist()}")
        return q0, v0

    # -- validation helpers -----------------------------------------------------

    def _depends(self, name: str, expr: ca.SX, allowed: tuple[str, ...]) -> None:
        ok = set().union(*(self._ids[a] for a in allowed))
        every = set().union(*self._ids.values())
        check_symbols(name, expr, every, "q, v, u or p of the model")
        deps = symbol_ids(expr)
        wrong = sorted(n for h, n in deps.items() if h not in ok)
        if wrong:
            raise ValueError(
                f"{name}: may depend only on {', '.join(allowed)}, but depends on {wrong}"
            )

    def _matrix(
        self, value, shape: tuple[int, int], name: str, also: tuple[int, int] | None = None
    ) -> ca.SX:
        if isinstance(value, ca.MX):
            raise ValueError(f"{name}: expected a CasADi SX expression, got MX")
        if isinstance(value, ca.SX):
            mat = value
        else:
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError) as err:
                raise ValueError(f"{name}: expected a matrix of shape {shape}") from err
            if arr.ndim == 1 and shape[1] == 1:
                arr = arr.reshape(-1, 1)
            if arr.ndim != 2:
                raise ValueError(f"{name}: expected a matrix of shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: entries must be finite")
            mat = ca.SX(ca.DM(arr))
        if mat.shape != shape and mat.shape != also:
            expected = f"{shape}" if also is None else f"{shape} or {also}"
            raise ValueError(f"{name}: expected shape {expected}, got {mat.shape}")
        self._depends(name, mat, ("q", "p"))
        return mat

    def _mass_matrix(self, M, n_q: int) -> ca.SX:
        if M is None:
            return ca.SX.eye(n_q)
        mat = self._matrix(M, (n_q, n_q), "M")
        if not ca.simplify(mat - mat.T).is_zero():
            raise ValueError("M: the mass matrix must be symmetric")
        if not ca.depends_on(mat, ca.vertcat(self.q, self.p)):
            _check_spd(np.asarray(ca.DM(mat), dtype=float), "M")
        return mat

    def __repr__(self) -> str:
        return (
            f"ContactModel({self.name!r}, n_q={self.n_q}, n_c={self.n_c}, n_u={self.n_u}, "
            f"e={self.e.tolist()}, mu={self.mu.tolist()})"
        )


def _check_spd(mass: np.ndarray, where: str) -> None:
    if not np.all(np.isfinite(mass)):
        raise ValueError(f"{where}: the mass matrix has entries that are not finite")
    if not np.allclose(mass, mass.T, rtol=1e-12, atol=0.0):
        raise ValueError(f"{where}: the mass matrix is not symmetric")
    eig = np.linalg.eigvalsh(mass)
    if eig[0] <= SPD_RELATIVE * max(abs(eig[-1]), 1e-300):
        raise ValueError(
            f"{where}: the mass matrix is not positive definite (smallest eigenvalue {eig[0]:.6g})"
        )


def _per_contact(value, n_c: int, name: str) -> np.ndarray:
    if isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
        return np.full(n_c, check_number(name, value))
    arr = as_vector(value, n_c, name, broadcast=True)
    return arr


def _short(expr: ca.SX) -> str:
    text = str(expr)
    return text if len(text) <= 40 else text[:37] + "..."
