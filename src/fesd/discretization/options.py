"""Options of the FESD / time-stepping discretisation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesd._validate import check_bool, check_choice, check_int, check_number, split_options
from fesd.discretization.modes import CROSS_COMPLEMENTARITY, STEP_EQUILIBRATION
from fesd.rk import EXPLICIT_SCHEMES, SCHEMES, ButcherTableau, tableau

__all__ = [
    "CROSS_COMP_MODES",
    "LOBATTO_IIIC_LIMITATION",
    "STEP_EQUILIBRATION_MODES",
    "DiscretizationOptions",
    "split_options",
]

#: Stages of the families with a free stage count when ``n_stages`` is not given.
DEFAULT_N_STAGES = 2

#: Cross-complementarity variants [FESD (28)] and their aggregated forms (the
#: names of `fesd.discretization.modes.CROSS_COMPLEMENTARITY`).
CROSS_COMP_MODES: tuple[str, ...] = tuple(CROSS_COMPLEMENTARITY)

#: Step-equilibration variants [FESD (31)] and the cheaper surrogates (the names
#: of `fesd.discretization.modes.STEP_EQUILIBRATION`).
STEP_EQUILIBRATION_MODES: tuple[str, ...] = tuple(STEP_EQUILIBRATION)


#: Why Lobatto IIIC can fail at a switch (see `DiscretizationOptions`); failure
#: messages of simulations and OCPs with it quote this.
LOBATTO_IIIC_LIMITATION = (
    "lobatto_iiic's first stage (c = 0) is not at its element's start state "
    "(x_1 = x_n + h sum_j a_1j v_j): after a switch it can lie back across the switching "
    "surface, which makes cross complementarity infeasible; radau_iia and lobatto_iiia "
    "do not have this limitation"
)

#: Smallest element length, relative to the nominal one. Switches closer than
#: this to a fixed boundary are placed on it (an error below the tolerances).
MIN_STEP_FRACTION = 1e-9


@dataclass(frozen=True)
class DiscretizationOptions:
    """How one integration interval is discretised.

    Parameters
    ----------
    scheme : str or ButcherTableau
        RK family, one of `fesd.rk.SCHEMES` (default ``"radau_iia"``), or a
        `fesd.rk.ButcherTableau` of one's own (its stage count is the one
        used; ``n_stages``, if given, must equal it). A tableau must be
        consistent: ``c_i = sum_j a_ij`` and ``sum_i b_i = 1`` (to 1e-12).
        Limitation of ``"lobatto_iiic"`` with FESD: its first stage has
        ``c_1 = 0`` but is not the element's start state (``x_{n,1} = x_n +
        h sum_j a_1j v_j``, a displacement that vanishes only as ``h -> 0``);
        after a switch it can lie back across the switching surface, in the
        region just left, and cross complementarity (every stage of the
        element in the region entered) is then infeasible: whether it does
        depends on the curvature of the solution (the spiral: fine with 2
        stages, infeasible with 3 and 4). Radau IIA and Lobatto IIIA
        (first stage exactly at ``x_n``) do not have this limitation.
    n_stages : int or None
        RK stages ``n_s``. ``None`` (default): the fixed count of an
        explicit scheme (1, 2, 4), else ``DEFAULT_N_STAGES``. An explicit
        scheme accepts only its own count.
    n_elements : int
        Finite elements ``N_FE`` per interval; at least 2 for FESD. With one
        element the sum condition ``sum_n h_n = T`` fixes its length, so a
        switch can only fall on an interval boundary, and cross
        complementarity makes every interval with a switch inside infeasible
        (standard time stepping, ``fesd=False``, accepts 1).
    fesd : bool
        ``True``: FESD (free step sizes, boundary multipliers, cross
        complementarity, step equilibration). ``False``: standard time
        stepping with fixed ``h = T / N_FE`` and stage-wise complementarity.
    cross_comp : str
        One of `CROSS_COMP_MODES`: ``"stage_stage"`` is [FESD (28)]; the
        others sum stage values per element (equivalent since all terms are
        nonnegative, fewer constraints).
    step_equilibration : str
        One of `STEP_EQUILIBRATION_MODES`; ``"exact"`` is the constraint
        ``eta_n (h_n - h_{n-1}) = 0`` of [FESD (31)].
    rho_h : float
        Weight of the step-equilibration penalty (surrogate modes).
    rho_h_homotopy : float
        Weight of ``sum_n ((h_n - hbar) / hbar)^2`` in the homotopy's NLPs
        only (exact mode): without it their step sizes are free where nothing
        switches, and elements drift or collapse onto a switch; the branch
        solve that finishes the homotopy imposes exact step equilibration
        without this bias.
    gamma_h : float
        Step-size bounds ``(1 - gamma_h) hbar <= h_n <= (1 + gamma_h) hbar``,
        ``0 < gamma_h <= 1``; the lower bound is at least
        ``MIN_STEP_FRACTION * hbar`` (an element of length zero is degenerate:
        all its points coincide, so it could take any active set).
    right_boundary_point : str or bool
        ``"auto"``: add boundary multipliers at the element end iff the
        tableau is not stiffly accurate (Gauss–Legendre) [FESD (33)];
        ``True`` / ``False`` force it on / off.
    """

    scheme: str | ButcherTableau = "radau_iia"
    n_stages: int | None = None
    n_elements: int = 2
    fesd: bool = True
    cross_comp: str = "stage_stage"
    step_equilibration: str = "exact"
    rho_h: float = 1.0
    rho_h_homotopy: float = 1e-5
    gamma_h: float = 1.0
    right_boundary_point: str | bool = "auto"

    def __post_init__(self) -> None:
        if isinstance(self.scheme, str):
            check_choice("scheme", self.scheme, SCHEMES)
        elif not isinstance(self.scheme, ButcherTableau):
            raise ValueError(
                f"scheme: expected one of {list(SCHEMES)} or a fesd.rk.ButcherTableau, "
                f"got {type(self.scheme).__name__}"
            )
        if self.n_stages is not None:
            object.__setattr__(self, "n_stages", check_int("n_stages", self.n_stages, 1))
        if isinstance(self.scheme, ButcherTableau):
            _check_tableau(self.scheme, self.n_stages)
        object.__setattr__(self, "n_elements", check_int("n_elements", self.n_elements, 1))
        check_bool("fesd", self.fesd)
        if self.fesd and self.n_elements < 2:
            raise ValueError(
                f"n_elements: FESD needs at least 2 finite elements per interval, got "
                f"{self.n_elements}; with one element sum h = T fixes its length, so a switch "
                "inside an interval cannot be placed on an element boundary and cross "
                "complementarity makes that interval infeasible (use n_elements >= 2, or "
                "standard time stepping with fesd=False)"
            )
        check_choice("cross_comp", self.cross_comp, CROSS_COMP_MODES)
        check_choice("step_equilibration", self.step_equilibration, STEP_EQUILIBRATION_MODES)
        check_number("rho_h", self.rho_h, low=0.0)
        check_number("rho_h_homotopy", self.rho_h_homotopy, low=0.0)
        check_number("gamma_h", self.gamma_h, low=0.0, low_open=True)
        if self.gamma_h > 1.0:
            raise ValueError(f"gamma_h: expected a value in (0, 1], got {self.gamma_h!r}")
        if self.right_boundary_point not in ("auto", True, False):
            raise ValueError(
                "right_boundary_point: expected 'auto', True or False, "
                f"got {self.right_boundary_point!r}"
            )
        if (
            isinstance(self.scheme, str)
            and self.scheme in EXPLICIT_SCHEMES
            and self.n_stages is not None
        ):
            fixed = tableau(self.scheme).n_stages
            if self.n_stages != fixed:
                # Running another count than asked for would mislabel every result.
                raise ValueError(
                    f"n_stages: {self.scheme} has a fixed number of stages ({fixed}), got "
                    f"{self.n_stages}; leave n_stages unset (or give {fixed}), or choose a "
                    "scheme with a free stage count"
                )
        self.tableau  # noqa: B018 - validates n_stages against the scheme

    @property
    def tableau(self) -> ButcherTableau:
        if isinstance(self.scheme, ButcherTableau):
            return self.scheme
        # An explicit scheme rejects any n_stages but its own count (rk.tableau).
        n_s = self.n_stages
        if n_s is None and self.scheme not in EXPLICIT_SCHEMES:
            n_s = DEFAULT_N_STAGES
        return tableau(self.scheme, n_s)

    @property
    def step_bounds(self) -> tuple[float, float]:
        """Bounds of ``h_n / hbar``: ``(max(1 - gamma_h, MIN_STEP_FRACTION), 1 + gamma_h)``."""
        return max(1.0 - self.gamma_h, MIN_STEP_FRACTION), 1.0 + self.gamma_h

    @property
    def uses_right_boundary_point(self) -> bool:
        if self.right_boundary_point == "auto":
            return not self.tableau.is_stiffly_accurate
        return bool(self.right_boundary_point)


#: Tolerance of the consistency conditions of a user's tableau: its entries are
#: O(1), and 1e-12 admits coefficients typed in as decimals to 12 digits.
_CONSISTENCY_TOL = 1e-12


def _check_tableau(tab: ButcherTableau, n_stages: int | None) -> None:
    """Refuse a tableau given as ``scheme`` that is no consistent RK method.

    ``c_i = sum_j a_ij`` (each stage sits at its node's time; the time-dependent
    models and the switch readout use ``c``) and ``sum_i b_i = 1`` (order >= 1).
    Shapes and finiteness are checked by `ButcherTableau` itself.
    """
    row_sums = tab.A.sum(axis=1)
    if not np.allclose(row_sums, tab.c, rtol=0.0, atol=_CONSISTENCY_TOL):
        raise ValueError(
            f"scheme: tableau {tab.name!r} is inconsistent: c must equal the row sums of A "
            f"(c_i = sum_j a_ij), got c = {tab.c.tolist()} and row sums {row_sums.tolist()}"
        )
    if abs(float(tab.b.sum()) - 1.0) > _CONSISTENCY_TOL:
        raise ValueError(
            f"scheme: tableau {tab.name!r} is inconsistent: the weights b must sum to 1, "
            f"got {float(tab.b.sum())!r}"
        )
    if n_stages is not None and n_stages != tab.n_stages:
        raise ValueError(
            f"n_stages: the tableau {tab.name!r} given as scheme has {tab.n_stages} stages, "
            f"got n_stages={n_stages}; leave n_stages unset (or give {tab.n_stages})"
        )
