"""The step problem: one integration step as an MPCC, built once, solved repeatedly.

One integration step of length ``t_final / n_steps`` is discretised once as
an `Mpcc` whose parameters are the step's initial state, its boundary
multipliers, the control and the model parameters. Every step then:

1. predicts the active set from the end of the previous step and solves the
   branch system (smooth, square) by Newton's method; if the result is
   feasible for the MPCC (all multipliers of the right sign), nothing
   switched inside the step and the step is done without any NLP;
2. otherwise runs the relaxation homotopy, warm-started from the prediction,
   and finishes it by a branch solve as soon as the active set is clear.
"""

from __future__ import annotations

import threading
import time
import weakref
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from fesd import codegen
from fesd.discretization import (
    BRANCH,
    EXACT,
    HOMOTOPY,
    MAIN,
    BoundaryPoint,
    DiscretizationOptions,
    Interval,
    ProblemBuilder,
    build_interval,
)
from fesd.model import FilippovModel, FiniteCheck
from fesd.mpcc import BranchNewton, BranchSolution, HomotopyOptions, HomotopySolver, Mpcc
from fesd.numeric import NumericFunction
from fesd.reformulation import (
    ReformulationFactory,
    StewartReformulation,
    SwitchPrediction,
    reformulation_of,
)
from fesd.results import ACTIVE_THRESHOLD
from fesd.simulation.options import COMPILE_AFTER, SimulationOptions


@dataclass(frozen=True)
class LastElement:
    """What a step's exit conditions need to know of the previous step's last element
    (fields of `BoundaryPoint` of the same names).

    Attributes
    ----------
    side_end, side_sum, point_sum : ndarray, shape (n_side,)
        The stage side at the element's last stage, its stage sum and the
        stage sum of the point side (see `fesd.discretization.BoundaryPoint`).
    """

    side_end: np.ndarray
    side_sum: np.ndarray
    point_sum: np.ndarray


#: The fields of `LastElement`, in order (step parameters ``start.<name>``).
BEFORE = tuple(f.name for f in fields(LastElement))
#: What a result reports per stage (`Reformulation.stage_outputs`, `SimResult` fields).
REPORTED = ("theta", "lam", "mu")


@dataclass(frozen=True)
class StepReadout:
    """What a guess or solution of one step says (`StepProblem.readout`).

    Attributes
    ----------
    x : ndarray, shape (n_fe + 1, n_x)
        States at the element boundaries, from the step's start.
    h : ndarray, shape (n_fe,)
        Element lengths.
    x_stages : ndarray, shape (n_fe * n_s, n_x)
        Stage states, element by element.
    theta, lam : ndarray, shape (n_fe * n_s, n_theta)
        Filippov weights and multipliers per stage (`REPORTED`).
    mu : ndarray, shape (n_fe * n_s, n_subsystems)
    side, point : ndarray, shape (n_fe * n_s, n_side)
        The stage and point sides of the reformulation per stage.
    point_start : ndarray, shape (n_side,)
        The point side of the step's start point.
    last : LastElement
        The step's last element as the next step's exit conditions see it.
    """

    x: np.ndarray
    h: np.ndarray
    x_stages: np.ndarray
    theta: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    side: np.ndarray
    point: np.ndarray
    point_start: np.ndarray
    last: LastElement

    @classmethod
    def of(cls, values) -> StepReadout:
        """From the outputs of `StepProblem.readout_function` (in `StepProblem.READOUT` order)."""
        xb, h, xs, theta, lam, mu, side, point, point_start, *before = values
        return cls(
            x=xb,
            h=h.ravel(),
            x_stages=xs,
            theta=theta,
            lam=lam,
            mu=mu,
            side=side,
            point=point,
            point_start=point_start.ravel(),
            last=LastElement(*(v.ravel() for v in before)),
        )


#: Starting value of the multipliers of regions a switch guess makes inactive.
_INACTIVE_FLOOR = 1e-6


#: With ``step_solver="auto"``: calls of a one-call solve before the disk cache
#: is asked for its compiled library.
_LOOK_UP_AFTER = 8
#: Branches per step problem with their own one-call solve (others use the
#: solve for any branch).
_MAX_BRANCHES = 64


class _OneCall:
    """A one-call solve (`StepProblem.predicted_function`) as `SimulationOptions.step_solver`
    asks: compiled (from the disk cache, or now), interpreted, or interpreted until
    `COMPILE_AFTER` calls and then compiled in the background."""

    def __init__(self, fn: ca.Function, mode: str) -> None:
        # One flat output: a call is two copies in, one C call and one copy out
        # (every output of its own costs more in Python than the solve in C).
        shapes = [fn.size_out(i) for i in range(fn.n_out())]
        ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        outs = fn.call(ins)
        flat = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
        fn = ca.Function(fn.name(), ins, [flat], fn.name_in(), ["out"])
        ends = np.cumsum([r * c for r, c in shapes])
        #: Per output of the original function: (start, end, shape).
        self.layout = [
            (int(e - r * c), int(e), (r, c)) for e, (r, c) in zip(ends, shapes, strict=True)
        ]
        self._fn = fn
        self._mode = mode
        self._calls = 0
        self._compilation: codegen.Compilation | None = None
        self.status = "interpreted"
        if mode == "compiled":
            self._load(build=True)
        else:
            self._bind(fn)

    def _load(self, build: bool) -> None:
        """Bind the compiled function (from the cache; compiled now if ``build``)."""
        found, why = codegen.compiled(self._fn, build=build)
        if why in ("cached", "compiled"):
            self.status = "compiled"
        elif why != "not cached":
            self.status = f"interpreted ({why})"
        self._bind(found)

    def _bind(self, fn: ca.Function) -> None:
        # The same arrays for every function bound (interpreted, then compiled):
        # a caller may hold on to `inputs` and the result of `evaluate`.
        if not hasattr(self, "_in"):
            self._in = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
            self._out = np.zeros(fn.nnz_out(0))
        self._buffer, self._eval = fn.buffer()
        # CasADi's stub wants (index, buffer, size); NumPy arrays are buffers, but its
        # stubs (for Python 3.10) do not say so.
        for i, arr in enumerate(self._in):
            self._buffer.set_arg(i, memoryview(arr))  # type: ignore[call-arg, arg-type]
        self._buffer.set_res(0, memoryview(self._out))  # type: ignore[call-arg, arg-type]

    @property
    def inputs(self) -> list[np.ndarray]:
        """The input arrays `evaluate` reads (one per input of the function)."""
        return self._in

    def __call__(self, w0: np.ndarray, q: np.ndarray) -> np.ndarray:
        """All outputs, flat (see `layout`): a fresh array."""
        self._in[0][:] = w0
        self._in[1][:] = q
        return self.evaluate().copy()

    def evaluate(self) -> np.ndarray:
        """All outputs at `inputs`, flat (see `layout`): the output buffer itself,
        overwritten by the next call."""
        self._calls += 1
        if self._mode == "auto" and self.status == "interpreted":
            if self._calls == _LOOK_UP_AFTER:
                # Looking the library up costs a serialization (tens of ms for a
                # large step): only for a branch that recurs.
                self._load(build=False)
            elif self._calls == COMPILE_AFTER:
                self._compilation = codegen.Compilation(self._fn)
            elif self._compilation is not None and self._compilation.done():
                fn, why = self._compilation.result()
                self._compilation = None
                if why == "compiled":
                    self._bind(fn)
                    self.status = "compiled"
                else:
                    self.status = f"interpreted ({why})"
        self._eval()
        return self._out


#: What a fused predicted step (`StepProblem.fused_call`) appends per element to a
#: run's trajectory, in order (`StepReadout` fields; ``x``: the element end states).
TRAJECTORY = ("h", "x", "x_stages", *REPORTED)


class FusedStep:
    """A whole predicted step of one branch in one call (`StepProblem.fused_function`).

    The call reads `state` (where the step starts: its initial state, the
    blocks of the previous step's last stage and `LastElement`, flat) and
    `step` (the control, the model parameters, the control jump and, for a
    time-dependent model, the start time), and leaves in its flat output:
    ``ok`` (1 where the step is solved on this branch: the model finite at the
    start, the guess on the branch, the solution accepted), the Newton
    iterations, the complementarity residual, the next step's `state` and the
    rows the step adds to the trajectory (`TRAJECTORY`, element by element,
    row-major).
    """

    def __init__(
        self,
        call: _OneCall,
        sizes: dict[str, int],
        state: dict[str, int],
        step: dict[str, int],
        n_fe: int,
    ) -> None:
        self.call = call
        #: The input arrays the call reads.
        self.state, self.step = call.inputs
        self.n_fe = n_fe
        #: Per output part: its slice of the flat output.
        self.slices = _slices(sizes)
        #: Per part of `state` and `step`: its slice.
        self.state_slices, self.step_slices = _slices(state), _slices(step)
        #: The next step's `state` in the output.
        self.next_state = slice(self.slices["x0"].start, self.slices[f"start.{BEFORE[-1]}"].stop)
        #: The trajectory rows of the step's elements in the output (`element_shapes`).
        self.rows = self.slices["rows"]
        #: The element lengths in the output (the first entry of each row).
        width = (self.rows.stop - self.rows.start) // n_fe
        self.h = slice(self.rows.start, self.rows.stop, width)


@dataclass(frozen=True)
class _SwitchCandidate:
    """A guess for a step with one switch: stage algebraics per element, element
    lengths, the element boundary the switch is placed on, and the active sets
    after it."""

    algs: list[dict[str, np.ndarray]]
    h: np.ndarray
    boundary: int
    sets: list[frozenset[int]]


class StepProblem:
    """The MPCC of one integration step, built once and solved repeatedly."""

    #: Names of the `readout_function` outputs, in order (the fields of `StepReadout`,
    #: its `LastElement` flattened).
    READOUT = (*(f.name for f in fields(StepReadout) if f.name != "last"), *BEFORE)

    def __init__(
        self,
        model: FilippovModel,
        step_length: float,
        discretization: DiscretizationOptions,
        solver: HomotopyOptions,
        simulation: SimulationOptions,
        reformulation: ReformulationFactory = StewartReformulation,
    ) -> None:
        self.model = model
        self.options = discretization
        self.simulation = simulation
        self.step_length = step_length
        self._solver = solver
        self._factory = reformulation
        self._half: StepProblem | None = None
        self.reformulation = reformulation_of(reformulation, model)
        _memoize_point_values(self.reformulation)
        #: Names a model expression that is not finite at a point (see `FiniteCheck`).
        self.finite = FiniteCheck(model)
        b = ProblemBuilder()
        params = b.parameters
        x0 = params.add("x0", model.n_x)
        stage_alg = {s.name: ca.SX.sym(s.name, s.size) for s in self.reformulation.stage_layout()}
        n_side = int(self.reformulation.stage_side(stage_alg).numel())
        # The previous step's last element, seen from this step's start: its
        # weights at the boundary and their stage sum (exit conditions).
        start = BoundaryPoint(
            alg={
                s.name: params.add(f"start.{s.name}", s.size)
                for s in self.reformulation.point_layout()
            },
            **{name: params.add(f"start.{name}", n_side) for name in BEFORE},
        )
        u = params.add("u", model.n_u)
        p = params.add("p", model.n_p)
        # The step's start time, only where the model depends on time.
        t0 = params.add("t0", 1) if model.time_dependent else None
        self.interval: Interval = build_interval(
            b,
            self.reformulation,
            discretization,
            x_start=x0,
            u=u,
            p=p,
            length=step_length,
            start=start,
            label="step",
            control_jump=params.add("start.control_jump", 1),
            t_start=t0,
        )
        name = f"{model.name}_step"
        # The exact FESD problem: branch solves and residuals use it.
        self.mpcc = Mpcc(**b.mpcc_fields((MAIN, EXACT, BRANCH)), name=name)
        # The homotopy's NLPs leave exact step equilibration out (see
        # fesd.discretization.interval); branch solves impose it.
        self._relaxed = Mpcc(**b.mpcc_fields((MAIN, HOMOTOPY)), name=name)
        self._homotopy: HomotopySolver | None = None
        self._newton: BranchNewton | None = None
        iv = self.interval
        last = iv.elements[-1].end
        no_side = ca.SX.zeros(n_side)
        ref = self.reformulation
        stages = [st for e in iv.elements for st in e.stages]
        reported = [ref.stage_outputs(st.x, st.pt, st.alg) for st in stages]

        def per_stage(rows: list[ca.SX]) -> ca.SX:
            return ca.horzcat(*rows).T if rows else ca.SX(0, 1)

        per_name = {name: per_stage([r[name] for r in reported]) for name in REPORTED}
        #: Per `REPORTED` name: its entries per stage (columns of that `readout` array;
        #: a step-form model too large to enumerate its regions reports the weights
        #: of the two sides of each surface).
        self.stage_widths = {name: int(v.size2()) for name, v in per_name.items()}
        n_s = discretization.tableau.n_stages
        self._element_shapes: dict[str, tuple[int, ...]] = {
            "h": (),
            "x": (model.n_x,),
            "x_stages": (n_s, model.n_x),
            **{name: (n_s, self.stage_widths[name]) for name in REPORTED},
        }
        #: ``(w, q) ->`` the outputs named in `READOUT` (`StepReadout.of` reads them).
        self.readout_function = ca.Function(
            "readout",
            [b.variables.w, b.parameters.p],
            [
                iv.boundary_states(),
                iv.step_sizes(),
                iv.stage_states(),
                *per_name.values(),
                per_stage([ref.stage_side(st.alg) for st in stages]),
                per_stage([ref.point_side(st.alg) for st in stages]),
                ref.point_side(start.alg).T,
                *[no_side if last is None else getattr(last, name) for name in BEFORE],
            ],
            ["w", "q"],
            list(self.READOUT),
        )
        self._readout = NumericFunction(self.readout_function, keep_shape=True)
        reg = b.variables
        self._idx_x = np.vstack(
            [reg.index(iv.stage_states()), reg.index(iv.boundary_states()[1:, :])]
        )
        # Per element: positions of every algebraic block at its stages and,
        # where the tableau needs one, at its own right boundary point.
        self._idx_stage_alg = [
            {name: reg.index(ca.horzcat(*[st.alg[name] for st in e.stages]).T) for name in names}
            for e in iv.elements
            for names in [tuple(e.stages[0].alg)]
        ]
        self._idx_end_alg = [
            {name: reg.index(v.T) for name, v in e.end.alg.items()}
            if e.end is not None and e.end.alg is not e.stages[-1].alg
            else {}
            for e in iv.elements
        ]
        self._idx_h = (
            reg.index(iv.step_sizes()).ravel() if discretization.fesd else np.zeros(0, int)
        )
        # Per algebraic block, over all elements: positions in w and the entry of
        # the block each takes (`guess` with the same blocks everywhere).
        self._idx_alg_all: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for stage_idx, end_idx in zip(self._idx_stage_alg, self._idx_end_alg, strict=True):
            for idx in (stage_idx, end_idx):
                for name, positions in idx.items():
                    positions = np.atleast_2d(positions)
                    src = np.broadcast_to(np.arange(positions.shape[-1]), positions.shape)
                    done = self._idx_alg_all.get(name, (np.zeros(0, int), np.zeros(0, int)))
                    self._idx_alg_all[name] = (
                        np.concatenate([done[0], positions.ravel()]),
                        np.concatenate([done[1], src.ravel()]),
                    )
        #: Variables held at their guess in a predicted step: the step sizes
        #: (nothing switches, so the grid is equidistant).
        self.fixed_when_predicted = self._idx_h
        self._param_slices = {
            name: params.slice_of(name)
            for name in ["x0", "u", "p", "start.control_jump"]
            + (["t0"] if model.time_dependent else [])
            + [f"start.{name}" for name in BEFORE]
            + [f"start.{s.name}" for s in self.reformulation.point_layout()]
        }
        self._n_p = len(b.parameters.p0)
        # The one-call solves of predicted steps (built on first use): per branch
        # seen (None where its system is not square), and for any branch.
        self._branch_calls: dict[bytes, _OneCall | None] = {}
        self._generic_call: _OneCall | None = None
        # The branch solves of predicted steps (`_predicted_branch`), per branch system.
        self._predicted_branches: dict[bytes, ca.Function | None] = {}
        # The fused predicted steps (`fused_call`), per branch seen.
        self._fused_calls: dict[bytes, FusedStep | None] = {}
        # The one-call branch solves of switch candidates (`solve_branch`), per branch.
        self._candidate_calls: dict[bytes, _OneCall | None] = {}
        #: How predicted steps are solved: ``"python"``, ``"interpreted"`` or
        #: ``"compiled"`` (see `SimulationOptions.step_solver`), and why: of the
        #: one-call solve (or fused step) of the last predicted step.
        self.step_solver_status = "not built"

    @property
    def homotopy(self) -> HomotopySolver:
        """The relaxation homotopy of steps that switch (IPOPT; built on first use:
        a simulation whose steps all keep or locate their switches by branch
        solves never needs it)."""
        if self._homotopy is None:
            self._homotopy = HomotopySolver(self._relaxed, self._solver)
        return self._homotopy

    @property
    def newton(self) -> BranchNewton:
        """Branch solves of this step (built on first use)."""
        if self._newton is None:
            self._newton = BranchNewton(
                self.mpcc,
                tol=self.simulation.newton_tol,
                comp_tol=self._solver.comp_tol,
                max_iter=self.simulation.newton_max_iter,
            )
        return self._newton

    def predicted_function(self, mask: np.ndarray | None = None, w0=None, q=None):
        """The whole solve of a predicted step and its readout as one CasADi function.

        ``(w0, q) -> (*BranchNewton.SOLVE_OUTPUTS, *READOUT)``: the branch
        solve from the guess ``w0`` with the step sizes held
        (`fixed_when_predicted`), and `readout` of its result. Of the branch
        ``mask`` (`BranchNewton.branch_function`, its rows chosen at ``w0,
        q``; None if its system is not square), or by default of the branch
        ``w0`` suggests (`BranchNewton.solve_function`).
        """
        newton = self.newton
        solve: ca.Function | None
        if mask is None:
            solve = newton.solve_function(self.fixed_when_predicted)
        else:
            solve = self._predicted_branch(mask, w0, q)
            if solve is None:
                return None
        w0_s = ca.MX.sym("w0", self.mpcc.n_w)
        q_s = ca.MX.sym("q", self._n_p)
        outs = solve(w0_s, q_s)
        read = self.readout_function(outs[0], q_s)
        return ca.Function(
            "fesd_step",
            [w0_s, q_s],
            [*outs, *read],
            ["w0", "q"],
            [*BranchNewton.SOLVE_OUTPUTS, *(f"out_{name}" for name in self.READOUT)],
        )

    def _predicted_branch(self, mask: np.ndarray, w0: np.ndarray, q: np.ndarray):
        """`BranchNewton.branch_function` of ``mask`` with the step sizes held, once per
        branch system: its rows are chosen where it is first built, and the
        one-call and the fused solves of a branch share them (the same arithmetic)."""
        key = self.newton.branch_key(mask)
        if key not in self._predicted_branches:
            self._predicted_branches[key] = self.newton.branch_function(
                mask, w0, q, self.fixed_when_predicted
            )
        return self._predicted_branches[key]

    def element_shapes(self) -> dict[str, tuple[int, ...]]:
        """What a run's trajectory stores per element (`TRAJECTORY`, in order): the
        shape of each."""
        return dict(self._element_shapes)

    def state_layout(self) -> dict[str, int]:
        """The parts of `FusedStep.state`, in order, and their sizes: ``x0``, the
        stage blocks of the previous step's last stage (``last.<name>``) and its
        `LastElement` (``start.<name>``)."""
        out = {"x0": self.model.n_x}
        out.update({f"last.{s.name}": s.size for s in self.reformulation.stage_layout()})
        n_side = self._param_slices["start.side_end"]
        out.update({f"start.{name}": n_side.stop - n_side.start for name in BEFORE})
        return out

    def step_layout(self) -> dict[str, int]:
        """The parts of `FusedStep.step`, in order, and their sizes."""
        out = {"u": self.model.n_u, "p": self.model.n_p, "start.control_jump": 1}
        if self.model.time_dependent:
            out["t0"] = 1
        return out

    def fused_function(self, mask: np.ndarray, w0: np.ndarray, q: np.ndarray):
        """A whole predicted step of the branch ``mask`` as one CasADi function
        (see `FusedStep`); None where the branch has no square system
        (`BranchNewton.branch_function`) or the reformulation gives no
        symbolic guess (`Reformulation.symbolic_next_guess`).

        The guess (`guess` of `Reformulation.next_stage_guess`), the parameters
        (`parameters`), the check of the model at the start (`finite`) and the
        branch the guess suggests are the same operations as in Python, so the
        step gives the same numbers as `solve_predicted` (tests/test_step_solver.py).
        """
        ref, model = self.reformulation, self.model
        n_s = self.options.tableau.n_stages
        solve = self._predicted_branch(mask, w0, q)
        if solve is None:
            return None
        state_parts, step_parts = self.state_layout(), self.step_layout()
        state = ca.SX.sym("state", sum(state_parts.values()))
        step = ca.SX.sym("step", sum(step_parts.values()))
        named = {**_split(state, state_parts), **_split(step, step_parts)}
        x, u, p = named["x0"], named["u"], named["p"]
        pt = model.with_time(p, named["t0"] if model.time_dependent else None)
        last = {s.name: named[f"last.{s.name}"] for s in ref.stage_layout()}
        alg = ref.symbolic_next_guess(x, pt, last)
        point = ref.symbolic_point_values(x, pt)
        if alg is None or point is None:
            return None
        # The guess (`guess`): the default start, the state everywhere, the blocks.
        w: list[ca.SX] = [ca.SX(v) for v in self.mpcc.w0]
        for row in np.atleast_2d(self._idx_x):
            for j, pos in enumerate(row):
                w[int(pos)] = x[j]
        for name, (idx, src) in self._idx_alg_all.items():
            block = ca.vec(alg[name])
            for pos, j in zip(idx.tolist(), src.tolist(), strict=True):
                w[pos] = block[j]
        for pos in self._idx_h.tolist():
            w[pos] = ca.SX(self.step_length / self.options.n_elements)
        # The parameters (`parameters`).
        q_s: list[ca.SX] = [ca.SX(0.0)] * self._n_p
        values = {**named, **{f"start.{name}": ca.vec(v) for name, v in point.items()}}
        for name, sl in self._param_slices.items():
            for j, pos in enumerate(range(sl.start, sl.stop)):
                q_s[pos] = values[name][j]
        w_s, q_v = ca.vertcat(*w), ca.vertcat(*q_s)
        exprs = ca.vertcat(*[e for _, e in model.expressions()])
        values_at = ca.Function("model_values", [model.x, model.u, model.pt], [exprs])(x, u, pt)
        finite = ca.mmin(ca.lt(ca.fabs(values_at), ca.inf)) if values_at.numel() else ca.SX(1)
        G, H = ca.Function("sides", [self.mpcc.w, self.mpcc.p], [self.mpcc.G, self.mpcc.H])(
            w_s, q_v
        )
        same = ca.mmin(ca.eq(ca.le(G, H), ca.DM(mask))) if G.numel() else ca.SX(1)
        start = ca.Function(
            "fesd_step_start", [state, step], [w_s, q_v, ca.logic_and(finite, same)]
        )
        # The step (MX: the solve is an MX function), its readout and the next state.
        state_m, step_m = ca.MX.sym("state", state.numel()), ca.MX.sym("step", step.numel())
        w0_m, q_m, ready = start(state_m, step_m)
        w_m, iters, _res, _viol, comp, accepted = solve(w0_m, q_m)
        read = dict(zip(self.READOUT, self.readout_function(w_m, q_m), strict=True))
        last_stage = [w_m[idx[-1].tolist()] for idx in self._idx_stage_alg[-1].values()]
        parts = {
            "ok": ca.logic_and(ready, accepted),
            "iterations": iters,
            "comp": comp,
            "x0": read["x"][-1, :].T,
            **{f"last.{n}": v for n, v in zip(self._idx_stage_alg[-1], last_stage, strict=True)},
            **{f"start.{name}": ca.vec(read[name]) for name in BEFORE},
            # One row per element, as a run's trajectory stores it (`element_shapes`).
            "rows": ca.vertcat(
                *[
                    ca.vertcat(
                        read["h"][e],
                        read["x"][e + 1, :].T,
                        *[
                            ca.vec(read[name][e * n_s : (e + 1) * n_s, :].T)
                            for name in TRAJECTORY[2:]
                        ],
                    )
                    for e in range(self.options.n_elements)
                ]
            ),
        }
        assert tuple(parts)[3 : 3 + len(state_parts)] == tuple(state_parts)
        sizes = {name: int(v.numel()) for name, v in parts.items()}
        fn = ca.Function(
            "fesd_fused_step",
            [state_m, step_m],
            [ca.vertcat(*[ca.vec(v) for v in parts.values()])],
            ["state", "step"],
            ["out"],
        )
        return fn, sizes

    def fused_call(self, w0: np.ndarray, pvec: np.ndarray) -> FusedStep | None:
        """The fused predicted step (`FusedStep`) of the branch the guess ``w0`` of the
        step with parameters ``pvec`` suggests (built on first use); None where there
        is none (`fused_function`, or Python iterations asked for)."""
        mode = self.simulation.step_solver
        if mode == "python":
            return None
        key = self.newton.branch_key(self.newton.mask_from(w0, pvec))
        if key not in self._fused_calls:
            fused = None
            if len(self._fused_calls) < _MAX_BRANCHES:
                built = self.fused_function(self.newton.mask_from(w0, pvec), w0, pvec)
                if built is not None:
                    fn, sizes = built
                    fused = FusedStep(
                        _OneCall(fn, mode),
                        sizes,
                        self.state_layout(),
                        self.step_layout(),
                        self.options.n_elements,
                    )
            self._fused_calls[key] = fused
        return self._fused_calls[key]

    def _one_call(self, w0: np.ndarray, pvec: np.ndarray) -> _OneCall | None:
        """The one-call solve of the branch ``w0`` suggests (None: Python iterations)."""
        mode = self.simulation.step_solver
        if mode == "python":
            self.step_solver_status = "python"
            return None
        mask = self.newton.mask_from(w0, pvec)
        key = self.newton.branch_key(mask)
        call = self._branch_calls.get(key)
        if call is None:
            if key not in self._branch_calls and len(self._branch_calls) < _MAX_BRANCHES:
                fn = self.predicted_function(mask, w0, pvec)
                call = None if fn is None else _OneCall(fn, mode)
                self._branch_calls[key] = call
            if call is None:
                if self._generic_call is None:
                    self._generic_call = _OneCall(self.predicted_function(), mode)
                call = self._generic_call
        return call

    def solve_branch(
        self, w0: np.ndarray, pvec: np.ndarray, mask: np.ndarray
    ) -> BranchSolution | None:
        """`BranchNewton.solve` of the branch ``mask`` from ``w0`` (nothing held but what
        the bounds fix) in one call (`BranchNewton.branch_function`, one per branch
        system); None where that does not stand for it: the options ask for Python
        iterations, the branch has no square system, or its iterations stopped on a
        value that is not finite (the Python iterations then take minimum-norm steps,
        or name the iterate).

        Otherwise the same Newton iterations as `BranchNewton.solve` (the same
        system, to rounding): its solution where it accepts one, else its last
        iterate after all iterations, or its converged but infeasible point.
        """
        mode = self.simulation.step_solver
        if mode == "python":
            return None
        newton = self.newton
        key = newton.branch_key(mask)
        if key not in self._candidate_calls:
            call = None
            if len(self._candidate_calls) < _MAX_BRANCHES:
                fn = newton.branch_function(mask, w0, pvec)
                call = None if fn is None else _OneCall(fn, mode)
            self._candidate_calls[key] = call
        call = self._candidate_calls[key]
        if call is None:
            return None
        flat = call(w0, pvec)
        (a, b, _), *scalars = call.layout
        sol = _one_call_solution(newton, flat[a:b], *(float(flat[lo]) for lo, _, _ in scalars))
        # The one call's system holds the fixed sides as constants, so a field that is
        # not finite where its weight is zero drops out of it (0 * nan folded to 0); the
        # MPCC's functions keep it. Where they are not finite at the solution, the
        # Python iterations take over and name the iterate, as without the one call.
        if sol is None or not self._mpcc_finite(sol.w, pvec):
            return None
        return sol

    def _mpcc_finite(self, w: np.ndarray, pvec: np.ndarray) -> bool:
        """Whether the MPCC's constraint functions are finite at ``w``."""
        return bool(np.isfinite(self.mpcc.constraint_values(w, pvec)).all())

    def solve_predicted(
        self, w0: np.ndarray, pvec: np.ndarray
    ) -> tuple[BranchSolution, float, StepReadout | None] | None:
        """A predicted step in one call (`predicted_function`).

        Returns ``(solution, comp_residual, readout)``, the readout where the
        solution is accepted (else None), as `solve_branch` (held: the step sizes,
        `fixed_when_predicted`); None where the one call does not stand for the
        Python iterations (see `solve_branch`).
        """
        call = self._one_call(w0, pvec)
        if call is None:
            return None
        flat = call(w0, pvec)
        self.step_solver_status = call.status
        layout = call.layout
        (a, b, _), *scalars = layout[:6]
        sol = _one_call_solution(self.newton, flat[a:b], *(float(flat[lo]) for lo, _, _ in scalars))
        if sol is None:
            return None
        if not sol.accepted:
            # As in `solve_branch`: where the MPCC's functions are not finite at the
            # failed point, the Python iterations take over.
            if not self._mpcc_finite(sol.w, pvec):
                return None
            return sol, float(flat[layout[4][0]]), None
        # Views of the flat result, in the shapes of the outputs.
        read = [flat[a:b].reshape(shape, order="F") for a, b, shape in layout[6:]]
        return sol, float(flat[layout[4][0]]), StepReadout.of(read)

    def parameters(
        self,
        x0: np.ndarray,
        u: np.ndarray,
        p: np.ndarray,
        before: LastElement | None = None,
        control_jump: bool = True,
        t0: float = 0.0,
    ) -> np.ndarray:
        """Parameter vector of a step starting at ``x0`` at time ``t0``.

        ``before``: the previous step's last element as seen by this step's
        exit conditions (`StepReadout.last` of its readout); ``None`` at
        the initial time, where nothing precedes the step. ``control_jump``:
        whether the control changes at the step's start. ``t0`` matters only for
        a time-dependent model.
        """
        out = np.zeros(self._n_p)
        out[self._param_slices["x0"]] = x0
        out[self._param_slices["u"]] = u
        out[self._param_slices["p"]] = p
        out[self._param_slices["start.control_jump"]] = float(control_jump)
        if self.model.time_dependent:
            out[self._param_slices["t0"]] = t0
        if before is not None:
            for name in BEFORE:
                out[self._param_slices[f"start.{name}"]] = getattr(before, name)
        pt = np.asarray(self.model.with_time(p, t0))
        for name, value in self.reformulation.point_values(x0, pt).items():
            out[self._param_slices[f"start.{name}"]] = value
        return out

    def guess(
        self,
        x: np.ndarray,
        alg: dict[str, np.ndarray] | list[dict[str, np.ndarray]],
        h: np.ndarray | None = None,
    ) -> np.ndarray:
        """Constant extrapolation of a state over the step.

        ``alg`` gives the stage algebraics for all elements, or one dict per
        element; ``h`` the element lengths (default: equidistant).
        """
        w = self.mpcc.w0.copy()
        w[self._idx_x] = x
        if not isinstance(alg, list):
            # The same blocks in every element: one gather per block.
            for name, (idx, src) in self._idx_alg_all.items():
                w[idx] = np.asarray(alg[name], dtype=float).ravel()[src]
            w[self._idx_h] = self.step_length / self.options.n_elements if h is None else h
            return w
        per_element = alg
        for values, stage_idx, end_idx in zip(
            per_element, self._idx_stage_alg, self._idx_end_alg, strict=True
        ):
            for name, idx in stage_idx.items():
                w[idx] = values[name]
            for name, idx in end_idx.items():
                w[idx] = values[name]
        w[self._idx_h] = self.step_length / self.options.n_elements if h is None else h
        return w

    def active_sets(self, w: np.ndarray, pvec: np.ndarray) -> list[frozenset[int]]:
        """Active entries per group at the last stage of a guess or solution ``w``."""
        side = self.readout(w, pvec).side[-1]
        return self.reformulation.active_sets(side, ACTIVE_THRESHOLD)

    def last_stage(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """The algebraic blocks of the last stage of the step in ``w``."""
        return {name: w[idx[-1]] for name, idx in self._idx_stage_alg[-1].items()}

    def switch_candidates(
        self,
        x: np.ndarray,
        p: np.ndarray,
        active: list[frozenset[int]],
        failed_w: np.ndarray,
        pvec: np.ndarray,
    ) -> list[_SwitchCandidate]:
        """Guesses of per-element algebraics for a single switch inside the step.

        From a failed prediction (the old active set continued over the
        step): regions whose multiplier went negative want to enter, regions
        whose weight went negative want to leave. Each resulting set is tried
        with the switch at every element boundary of the step. None where the
        reformulation has no `SwitchPrediction` (the step goes to the homotopy).
        """
        ref = self.reformulation
        if not isinstance(ref, SwitchPrediction):
            return []
        out = self.readout(failed_w, pvec)
        options = ref.switch_options(
            active, out.side.min(axis=0), out.point.min(axis=0), self.simulation.newton_tol
        )
        # Per group that wants to switch: (first time a sign goes wrong, group, new sets).
        changes = [
            (self._switch_time_estimate(out, pvec, o.entering, o.leaving), o.group, o.sets)
            for o in options
        ]
        # The earliest switch first: the failed prediction is wrong after it, so
        # later sign changes may be artefacts of having missed it.
        changes.sort(key=lambda change: change[0])
        side_prev = pvec[self._param_slices["start.side_end"]]
        before = ref.switch_guess(x, p, active, active, side_prev, _INACTIVE_FLOOR)
        n_fe, hbar = self.options.n_elements, self.step_length / self.options.n_elements
        lo, hi = (bound * hbar for bound in self.options.step_bounds)
        candidates = []
        for t_switch, k, group_sets in changes:
            for new in group_sets:
                sets = list(active)
                sets[k] = new
                after = ref.switch_guess(x, p, sets, active, side_prev, _INACTIVE_FLOOR)
                for boundary in range(n_fe):
                    # Elements before the switch share t_switch, those after the rest.
                    t_s = t_switch if boundary > 0 else 0.0
                    h = np.empty(n_fe)
                    h[:boundary] = t_s / max(boundary, 1)
                    h[boundary:] = (self.step_length - t_s) / (n_fe - boundary)
                    if np.all((h >= lo) & (h <= hi)):
                        algs = [before] * boundary + [after] * (n_fe - boundary)
                        candidates.append(_SwitchCandidate(algs, h, boundary, sets))
        return candidates

    def later_switch_candidates(
        self,
        x: np.ndarray,
        p: np.ndarray,
        first: _SwitchCandidate,
        solved_w: np.ndarray,
        pvec: np.ndarray,
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Starting points with a second switch after the one ``first`` placed.

        ``solved_w`` solves the branch system of ``first`` (the first switch is
        located) but is infeasible after it: a second group switches later in
        the step. Its signs over the elements after the first switch are read
        as those of a failed prediction: the second switch is placed on each
        later element boundary, the elements between the switches sharing the
        time up to it. Returns ``(w, h)`` pairs, warm-started from ``solved_w``.
        """
        n_fe, n_s = self.options.n_elements, self.options.tableau.n_stages
        ref = self.reformulation
        if first.boundary >= n_fe - 1 or not isinstance(ref, SwitchPrediction):
            return []
        out = self.readout(solved_w, pvec)
        h_sol = out.h
        later = slice(first.boundary * n_s, None)
        options = ref.switch_options(
            first.sets,
            out.side[later].min(axis=0),
            out.point[later].min(axis=0),
            self.simulation.newton_tol,
        )
        # Stage times of the solution, and the first wrong sign after the first switch.
        starts = np.concatenate([[0.0], np.cumsum(h_sol)[:-1]])
        t_stage = (starts[:, None] + h_sol[:, None] * np.asarray(self.options.tableau.c)).ravel()
        t_first = float(starts[first.boundary])
        hbar = self.step_length / n_fe
        lo, hi = (bound * hbar for bound in self.options.step_bounds)
        candidates = []
        for option in options:
            signal = _wrong_sign(option.entering, option.leaving, out.point, out.side)
            crossing = _first_wrong_sign(t_stage[later], signal[later])
            if crossing is None or crossing[0] == 0:
                continue
            t_switch = crossing[1]
            for new in option.sets:
                sets = list(first.sets)
                sets[option.group] = new
                after = ref.switch_guess(x, p, sets, first.sets, out.side[-1], _INACTIVE_FLOOR)
                for boundary in range(first.boundary + 1, n_fe):
                    h = h_sol.copy()
                    n_mid, n_end = boundary - first.boundary, n_fe - boundary
                    h[first.boundary : boundary] = (t_switch - t_first) / n_mid
                    h[boundary:] = (self.step_length - t_switch) / n_end
                    if np.all((h >= lo) & (h <= hi)):
                        candidates.append((self._with_algebraics(solved_w, boundary, after, h), h))
        return candidates

    def _with_algebraics(
        self, w: np.ndarray, first_element: int, alg: dict[str, np.ndarray], h: np.ndarray
    ) -> np.ndarray:
        """``w`` with the stage algebraics of the elements from ``first_element`` on set
        to ``alg`` and the element lengths to ``h``."""
        w = w.copy()
        for n in range(first_element, self.options.n_elements):
            for name, idx in self._idx_stage_alg[n].items():
                w[idx] = alg[name]
            for name, idx in self._idx_end_alg[n].items():
                w[idx] = alg[name]
        w[self._idx_h] = h
        return w

    def _switch_time_estimate(
        self,
        out: StepReadout,
        pvec: np.ndarray,
        entering: np.ndarray,
        leaving: np.ndarray,
    ) -> float:
        """First time (linear interpolation of the signs from the step start over the
        stages) a sign goes wrong."""
        hbar = self.step_length / self.options.n_elements
        # Stage times of the (equidistant) failed prediction, after the step start.
        c = np.asarray(self.options.tableau.c)
        t = np.concatenate(
            [[0.0], ((np.arange(self.options.n_elements)[:, None] + c[None, :]) * hbar).ravel()]
        )
        # At the start: the point side of the initial state, and the stage side the
        # previous step ended with (an exit just after a step start is common).
        point = np.vstack([out.point_start, out.point])
        side_start = pvec[self._param_slices["start.side_end"]]
        if not np.any(side_start):  # initial time: nothing before the step
            side_start = out.side[0]
        side = np.vstack([side_start, out.side])
        crossing = _first_wrong_sign(t, _wrong_sign(entering, leaving, point, side))
        if crossing is None:
            return 0.5 * self.step_length
        i, t_cross = crossing
        return float(t[1]) if i == 0 else t_cross

    def well_formed(self, w: np.ndarray) -> bool:
        """Whether no element of ``w`` has collapsed below its lower bound.

        Branch solves do not see bounds, and an element of length zero
        satisfies every condition with any weights: it could absorb a switch
        (an exit at the step start, say) without locating it. Half the lower
        bound separates it from every admissible element.
        """
        if not self.options.fesd:
            return True
        h_min = self.options.step_bounds[0] * self.step_length / self.options.n_elements
        return bool(np.all(w[self._idx_h] >= 0.5 * h_min))

    def param_slice(self, name: str) -> slice:
        return self._param_slices[name]

    def start_time(self, pvec: np.ndarray) -> float:
        """The start time of the step whose parameter vector is ``pvec`` (0 for a
        model without time, where steps do not know it)."""
        if not self.model.time_dependent:
            return 0.0
        return float(pvec[self._param_slices["t0"]][0])

    def pt_at_start(self, pvec: np.ndarray) -> np.ndarray:
        """The model's parameters and time (`FilippovModel.pt`) at the step's start."""
        return np.asarray(
            self.model.with_time(pvec[self._param_slices["p"]], self.start_time(pvec))
        )

    def half(self) -> StepProblem:
        """The same step problem for steps of half the length (built on first use)."""
        if self._half is None:
            self._half = StepProblem(
                self.model,
                self.step_length / 2,
                self.options,
                self._solver,
                self.simulation,
                self._factory,
            )
        return self._half

    def readout(self, w: np.ndarray, pvec: np.ndarray) -> StepReadout:
        """What a guess or solution ``w`` of the step with parameters ``pvec`` says."""
        return StepReadout.of(self._readout(w, pvec))


def _memoize_point_values(reformulation) -> None:
    """Let ``reformulation.point_values`` remember its last result.

    A step asks for the boundary multipliers of its end state twice: to guess
    the next step's stage algebraics (`next_stage_guess`) and in the next
    step's parameters, at the same state and parameters. A pure function of
    its arguments: the cache changes no result.
    """
    if getattr(reformulation, "_point_values_memo", False):
        return
    compute = reformulation.point_values
    last: list = [None, None]

    def point_values(x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        x, p = np.asarray(x, dtype=float), np.asarray(p, dtype=float)
        key = (x.tobytes(), p.tobytes())
        if last[0] != key:
            last[0], last[1] = key, compute(x, p)
        return dict(last[1])

    reformulation.point_values = point_values
    reformulation._point_values_memo = True


def _one_call_solution(
    newton: BranchNewton,
    w: np.ndarray,
    iterations: float,
    residual: float,
    violation: float,
    comp: float,
    accepted: float,
) -> BranchSolution | None:
    """What `BranchNewton.solve` would return, from the outputs of a one-call solve
    (`BranchNewton.SOLVE_OUTPUTS`); None where they do not tell: its iterations
    stopped on a value that is not finite (the Python iterations take a
    minimum-norm step there, or name the iterate)."""
    if not np.isfinite(residual):
        return None
    if accepted:
        message = "branch solution accepted"
    elif residual <= newton.tol:
        message = f"branch infeasible (sign violation {violation:.1e}, complementarity {comp:.1e})"
    elif int(iterations) == newton.max_iter:
        message = f"Newton did not converge (residual {residual:.1e})"
    else:
        return None
    return BranchSolution(
        w=w,
        accepted=bool(accepted),
        iterations=int(iterations),
        residual=residual,
        sign_violation=max(violation, comp),
        message=message,
    )


def _slices(sizes: dict[str, int]) -> dict[str, slice]:
    """Per name: its slice of a vector of the parts of these sizes, in order."""
    ends = np.cumsum([0, *sizes.values()])
    return {
        name: slice(int(a), int(b)) for name, a, b in zip(sizes, ends[:-1], ends[1:], strict=True)
    }


def _split(v: ca.SX, sizes: dict[str, int]) -> dict[str, ca.SX]:
    """The parts of ``v``, in order, of the given sizes."""
    ends = np.cumsum([0, *sizes.values()])
    return {name: v[int(a) : int(b)] for name, a, b in zip(sizes, ends[:-1], ends[1:], strict=True)}


def _wrong_sign(
    entering: np.ndarray, leaving: np.ndarray, point: np.ndarray, side: np.ndarray
) -> np.ndarray:
    """Per time point (row): the smallest point-side value of the entries that want to
    enter and stage-side value of those that want to leave (negative: wrong sign)."""
    return np.minimum(
        np.where(entering, point, np.inf).min(axis=1),
        np.where(leaving, side, np.inf).min(axis=1),
    )


def _first_wrong_sign(t: np.ndarray, signal: np.ndarray) -> tuple[int, float] | None:
    """Index of the first negative ``signal`` and the time where the line from the value
    before crosses zero (at the first value, its own time); None if none is negative."""
    bad = np.flatnonzero(signal < 0)
    if bad.size == 0:
        return None
    i = int(bad[0])
    if i == 0:
        return 0, float(t[0])
    t0, t1, s0, s1 = t[i - 1], t[i], signal[i - 1], signal[i]
    return i, float(t0 + (t1 - t0) * s0 / (s0 - s1)) if s0 > s1 else float(t1)


#: Step problems built by this process, per model (weakly: they go with the
#: model), thread and options: Simulators of the same model and options in one
#: thread share one. A cache, not state: a step problem holds what every run
#: needs and caches that do not change results (runs in any order give the
#: same bits, tests/test_simulator.py). Per thread, because its evaluation
#: buffers are not shared safely between threads.
_SHARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_SHARED_LOCK = threading.Lock()
#: Step problems kept per model.
_SHARED_PER_MODEL = 8


def shared_step_problem(
    model: FilippovModel,
    step_length: float,
    discretization: DiscretizationOptions,
    solver: HomotopyOptions,
    simulation: SimulationOptions,
    reformulation: ReformulationFactory,
) -> StepProblem:
    """The step problem of these options, built once per model, thread and options."""
    key = (threading.get_ident(), repr((step_length, discretization, solver, simulation)))
    with _SHARED_LOCK:
        per_model = _SHARED.setdefault(model, {})
        for factory, problem in per_model.get(key, []):
            # The factory itself, not its repr (two lambdas may print alike).
            if factory is reformulation or (isinstance(factory, str) and factory == reformulation):
                return problem
    problem = StepProblem(model, step_length, discretization, solver, simulation, reformulation)
    with _SHARED_LOCK:
        per_model = _SHARED.setdefault(model, {})
        per_model.setdefault(key, []).append((reformulation, problem))
        # A sweep over options (step lengths, say) keeps only the latest ones.
        while sum(len(v) for v in per_model.values()) > _SHARED_PER_MODEL:
            oldest = next(iter(per_model))
            per_model[oldest].pop(0)
            if not per_model[oldest]:
                del per_model[oldest]
    return problem


@dataclass(frozen=True, eq=False)
class StepSpec:
    """What a simulation's step problem is built from: the model, the horizon and
    the options (merged). Pickles where the built problem cannot."""

    model: FilippovModel
    t_final: float
    n_steps: int
    discretization: DiscretizationOptions
    solver: HomotopyOptions
    simulation: SimulationOptions
    reformulation: ReformulationFactory

    def build(self) -> tuple[StepProblem, float]:
        """The step problem (shared, see `shared_step_problem`) and the seconds its build took."""
        t_build = time.perf_counter()
        problem = shared_step_problem(
            self.model,
            self.t_final / self.n_steps,
            self.discretization,
            self.solver,
            self.simulation,
            self.reformulation,
        )
        return problem, time.perf_counter() - t_build
