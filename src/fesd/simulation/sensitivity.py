"""Exact sensitivities of the discrete simulation map (FESD or standard time stepping).

A converged step is the solution of its branch system: with the active set
fixed, the step's unknowns (stage states and algebraics, step sizes,
boundary multipliers) solve a smooth square system ``r(w, q) = 0`` in the
step's parameters ``q``. The implicit function theorem gives ``dw/dq`` with
one linear solve (`fesd.mpcc.BranchNewton.derivative`), and the steps are
chained through their initial states. This is the derivative of the
discrete map itself, not an approximation of it: for FESD it includes how
the switch times move (the step sizes are unknowns), for standard time
stepping it shows what its fixed grid does to derivatives.

Of the step's parameters only the initial state and the model parameters
vary. A time-dependent model's step also takes its start time, which is
fixed by the grid of steps (a step's element lengths sum to its length),
so only the stage times inside a step move with the step sizes. The others
(the boundary multipliers of the initial state, what the exit conditions
know of the previous step's last element) are functions of the previous
steps too, but on a branch they enter the step's equations only in
products whose other factor vanishes there, so their derivatives drop out.
A multiplier or weight of an inactive region pairs with variables fixed
at zero (cross complementarity) and enters the switch and exit indicators
only where those multiply a zero step-size difference or a zero weight;
one of an active region is zero and stays zero. This fails only at
nonsmooth points of the discrete map (a state exactly on a switching
surface at a step start, a switch or an exit exactly on a step boundary),
which `Sensitivities.residual` shows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from fesd.numeric import NumericFunction
from fesd.results import Sensitivities

if TYPE_CHECKING:  # the stepping loop owns the step problem; only its type is used here
    from fesd.simulation.step_problem import StepProblem

__all__ = ["StepChain"]


class StepChain:
    """Accumulates ``d(trajectory)/d(x0, p)`` step by step along a simulation.

    Parameters
    ----------
    problem : StepProblem
        The step problem of the simulation.
    """

    def __init__(self, problem: StepProblem) -> None:
        self.problem = problem
        model = problem.model
        self.n_x, self.n_p = model.n_x, model.n_p
        # Per step problem (a simulation may split steps): readout Jacobians and
        # where the initial state and the parameters sit in its q.
        self._pieces: dict[int, tuple] = {}
        # d(step's initial state)/d(x0, p).
        self._dx = np.hstack([np.eye(self.n_x), np.zeros((self.n_x, self.n_p))])
        self._x: list[np.ndarray] = [self._dx.copy()]
        self._xs: list[np.ndarray] = []
        self._h: list[np.ndarray] = []
        self.residual = 0.0
        self.rank_deficient_steps: list[int] = []
        self._k = 0

    def _pieces_of(self, problem: StepProblem) -> tuple:
        key = id(problem)
        if key not in self._pieces:
            mpcc = problem.mpcc
            # Readout outputs and their Jacobians in (w, q), vectorised column by column.
            outs = problem.readout_function(w=mpcc.w, q=mpcc.p)
            wanted = ("x", "h", "x_stages")
            shapes = {name: outs[name].shape for name in wanted}
            vec = ca.vertcat(*[ca.vec(outs[name]) for name in wanted])
            sizes = [int(np.prod(shapes[n])) for n in wanted]
            offsets = dict(zip(wanted, np.cumsum([0, *sizes[:-1]]).tolist(), strict=True))
            readout_jac = NumericFunction(
                ca.Function(
                    "readout_jac",
                    [mpcc.w, mpcc.p],
                    [ca.jacobian(vec, mpcc.w), ca.jacobian(vec, mpcc.p)],
                ),
                keep_shape=True,
            )
            place = np.zeros((mpcc.n_p, self.n_x + self.n_p))
            place[problem.param_slice("x0"), : self.n_x] = np.eye(self.n_x)
            place[problem.param_slice("p"), self.n_x :] = np.eye(self.n_p)
            self._pieces[key] = (shapes, offsets, sizes[1], readout_jac, place)
        return self._pieces[key]

    def add_step(
        self,
        w: np.ndarray,
        q: np.ndarray,
        fixed: np.ndarray | None,
        problem: StepProblem | None = None,
    ) -> None:
        """Chain one converged step: solution ``w``, parameters ``q``; ``fixed``: the
        indices its branch solve held at their guess (none if ``None``); ``problem``:
        the step problem it solved (default: the simulation's)."""
        problem = self.problem if problem is None else problem
        shapes, offsets, n_h, readout_jac, place = self._pieces_of(problem)
        newton = problem.newton
        seeds = place.copy()
        seeds[problem.param_slice("x0")] = self._dx
        mask = newton.mask_from(w, q)
        der = newton.derivative(w, q, mask, seeds, fixed=fixed)
        self.residual = max(self.residual, der.residual)
        if der.rank_deficient:
            self.rank_deficient_steps.append(self._k)
        O_w, O_q = readout_jac(w, q)
        dO = O_w @ der.dw + O_q @ seeds
        n_out = seeds.shape[1]

        def block(name: str) -> np.ndarray:
            o = offsets[name]
            rows, cols = shapes[name]
            # CasADi vectorises column by column.
            return dO[o : o + rows * cols].reshape(cols, rows, n_out).transpose(1, 0, 2)

        dx = block("x")  # (n_fe + 1, n_x, n_out)
        n_fe = dx.shape[0] - 1
        n_s = shapes["x_stages"][0] // n_fe
        self._x.extend(dx[1:])
        self._xs.append(block("x_stages").reshape(n_fe, n_s, self.n_x, n_out))
        self._h.append(dO[offsets["h"] : offsets["h"] + n_h])
        self._dx = dx[-1]
        self._k += 1

    def result(self) -> Sensitivities:
        """The derivatives of every element boundary, stage and step size so far."""
        n_x, n_out = self.n_x, self.n_x + self.n_p
        n_s = self.problem.options.tableau.n_stages
        x = np.stack(self._x)
        xs = np.concatenate(self._xs) if self._xs else np.zeros((0, n_s, n_x, n_out))
        h = np.concatenate(self._h) if self._h else np.zeros((0, n_out))
        return Sensitivities(
            dx_dx0=x[..., :n_x],
            dx_dp=x[..., n_x:],
            dx_stages_dx0=xs[..., :n_x],
            dx_stages_dp=xs[..., n_x:],
            dh_dx0=h[:, :n_x],
            dh_dp=h[:, n_x:],
            residual=self.residual,
            rank_deficient_steps=tuple(self.rank_deficient_steps),
        )
