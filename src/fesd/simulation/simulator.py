"""`simulate` and `Simulator`: the entry points of simulation."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import casadi as ca
import numpy as np

from fesd._validate import as_vector, check_int, check_positive
from fesd.discretization import (
    DiscretizationOptions,
    split_options,
)
from fesd.model import FilippovModel
from fesd.mpcc import HomotopyOptions
from fesd.progress import Progress, ProgressArg, reporter
from fesd.reformulation import ReformulationFactory, StewartReformulation
from fesd.results import SimResult
from fesd.simulation import batch
from fesd.simulation.options import SimulationOptions
from fesd.simulation.sensitivity import StepChain
from fesd.simulation.step_problem import StepSpec
from fesd.simulation.stepping import run_steps


def _check_horizon(t_final, n_steps) -> int:
    check_positive("t_final", t_final)
    return check_int("n_steps", n_steps, 1)


def _check_inputs(
    model: FilippovModel, n_steps: int, x0, u, p, names: tuple[str, str, str] = ("x0", "u", "p")
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``x0``, ``u`` of shape (n_steps, n_u) and ``p`` as checked float arrays."""
    x0 = as_vector(x0, model.n_x, names[0])
    if u is None and model.n_u > 0:
        # A silent u = 0 would simulate a different system than the user meant.
        raise ValueError(
            f"{names[1]}: the model has {model.n_u} control(s) {_names(model.u)}; "
            f"expected {names[1]} of shape ({model.n_u},) or ({n_steps}, {model.n_u})"
        )
    u_arr = np.zeros((n_steps, model.n_u)) if u is None else np.asarray(u, dtype=float)
    if u_arr.ndim <= 1:
        u_arr = np.tile(as_vector(u_arr, model.n_u, names[1]), (n_steps, 1))
    if u_arr.shape != (n_steps, model.n_u) or not np.all(np.isfinite(u_arr)):
        raise ValueError(
            f"{names[1]}: expected finite values of shape ({model.n_u},) or "
            f"({n_steps}, {model.n_u}), got shape {u_arr.shape}"
        )
    if p is None and model.n_p > 0:
        # As for u: a silent p = 0 would simulate another system (and say "solved").
        raise ValueError(
            f"{names[2]}: the model has {model.n_p} parameter(s) {_names(model.p)}; "
            f"expected {names[2]} of shape ({model.n_p},)"
        )
    p_arr = np.zeros(0) if p is None else as_vector(p, model.n_p, names[2])
    return x0, u_arr, p_arr


def _check_sensitivities(sensitivities: object) -> None:
    if not isinstance(sensitivities, bool):
        raise ValueError(f"sensitivities: expected True or False, got {sensitivities!r}")


def _names(symbols: ca.SX) -> list[str]:
    return [str(symbols[i]) for i in range(symbols.numel())]


def simulate(
    model: FilippovModel,
    x0,
    t_final: float,
    n_steps: int,
    *,
    u=None,
    p=None,
    discretization: DiscretizationOptions | None = None,
    solver: HomotopyOptions | None = None,
    simulation: SimulationOptions | None = None,
    progress: ProgressArg = False,
    reformulation: ReformulationFactory = StewartReformulation,
    sensitivities: bool = False,
    **options,
) -> SimResult:
    """Simulate a Filippov system over ``[0, t_final]`` in ``n_steps`` FESD steps.

    Builds a `Simulator` and runs it once; to simulate the same model from
    many initial states, controls or parameters, build the `Simulator`
    once and call its ``run`` or ``run_batch`` (same results, without the
    build each time).

    Parameters
    ----------
    model : FilippovModel
    x0 : array_like, shape (n_x,)
        Initial state.
    t_final : float
        End time (> 0), in the model's time unit.
    n_steps : int
        Number of integration steps, each with ``n_elements`` finite elements.
    u : array_like, shape (n_u,) or (n_steps, n_u)
        Piecewise-constant control per step; required when the model has
        controls.
    p : array_like, shape (n_p,), optional
        Model parameters; required when the model has parameters.
    discretization, solver, simulation : options objects, optional
        `DiscretizationOptions`, `HomotopyOptions`, `SimulationOptions`.
    progress : bool or callable, optional
        ``True``: a line on ``sys.stderr`` at most once per second once the
        run has taken a second (`fesd.ProgressPrinter`); a callable is
        called with a `fesd.Progress` after every step. Default: silent.
    reformulation : str or callable, optional
        ``"stewart"`` (default) or ``"heaviside"`` (`fesd.reformulation.REFORMULATIONS`),
        or a callable: the model -> the `Reformulation` to step, e.g.
        ``functools.partial(SmoothedReformulation, sigma=1e-3)`` with
        ``fesd=False``; a name or callable, not an instance, so that a
        `Simulator` pickles.
    sensitivities : bool
        Also compute the exact derivatives of the discrete map with respect
        to ``x0`` and ``p`` (`SimResult.dx_dx0`, `SimResult.dx_dp`, and per
        element `SimResult.sensitivities`; see `fesd.simulation.sensitivity`).
    **options
        Any field of those three classes by name, e.g. ``scheme="gauss_legendre",
        n_stages=3, comp_tol=1e-10``. Unknown names raise ``ValueError``.

    Returns
    -------
    SimResult
        ``status`` is ``"failed"`` (with the failing step in ``message``)
        when a step's MPCC could not be solved, or when a model expression
        is not finite at a step's initial state (the message names it); the
        result then holds the steps done before.

    Raises
    ------
    fesd.Interrupted
        On Ctrl-C (a ``KeyboardInterrupt`` raised in fesd's Python code or in
        the ``progress`` callable): a ``KeyboardInterrupt`` whose ``result``
        holds the steps done before, status ``"interrupted"``, ``message``
        "interrupted at step k of n, t = ...", no sensitivities.
    """
    if not isinstance(model, FilippovModel):
        raise ValueError(f"model: expected a FilippovModel, got {type(model).__name__}")
    n_steps = _check_horizon(t_final, n_steps)
    # The inputs are checked before the build: a wrong x0 costs no build time.
    inputs = _check_inputs(model, n_steps, x0, u, p)
    _check_sensitivities(sensitivities)
    report = reporter(progress)
    sim = Simulator(
        model,
        t_final,
        n_steps,
        discretization=discretization,
        solver=solver,
        simulation=simulation,
        reformulation=reformulation,
        **options,
    )
    return sim._run_checked(*inputs, report, sensitivities)


class Simulator:
    """Build once, run many: the step problem of a simulation, for any ``x0, u, p``.

    ``Simulator(model, t_final, n_steps, **options).run(x0, u=u, p=p)`` gives
    the same result as ``simulate(model, x0, t_final, n_steps, u=u, p=p,
    **options)`` (bit for bit), but the step problem (CasADi functions,
    IPOPT instances) is built once, here, and every ``run`` only steps.

    Parameters
    ----------
    model, t_final, n_steps, discretization, solver, simulation, reformulation, **options
        As for `simulate`.

    Attributes
    ----------
    build_time : float
        Seconds spent building the step problem; every result of this
        simulator reports it as its ``build_time``.

    Notes
    -----
    A simulator pickles as its model and options (the built problem cannot
    be pickled): unpickling builds it again.
    """

    def __init__(
        self,
        model: FilippovModel,
        t_final: float,
        n_steps: int,
        *,
        discretization: DiscretizationOptions | None = None,
        solver: HomotopyOptions | None = None,
        simulation: SimulationOptions | None = None,
        reformulation: ReformulationFactory = StewartReformulation,
        **options,
    ) -> None:
        if not isinstance(model, FilippovModel):
            raise ValueError(f"model: expected a FilippovModel, got {type(model).__name__}")
        self.n_steps = _check_horizon(t_final, n_steps)
        self.model = model
        self.t_final = float(t_final)
        kw_d, kw_s, kw_m = split_options(
            options, DiscretizationOptions, HomotopyOptions, SimulationOptions
        )
        self.discretization = _merge(discretization, DiscretizationOptions, kw_d, "discretization")
        self.solver = _merge(solver, HomotopyOptions, kw_s, "solver")
        self.simulation = _merge(simulation, SimulationOptions, kw_m, "simulation")
        self.reformulation = reformulation
        self.spec = StepSpec(
            model,
            self.t_final,
            self.n_steps,
            self.discretization,
            self.solver,
            self.simulation,
            reformulation,
        )
        self.problem, self.build_time = self.spec.build()
        self._spec_data: bytes | None = None

    def run(
        self,
        x0,
        *,
        u=None,
        p=None,
        progress: ProgressArg = False,
        sensitivities: bool = False,
    ) -> SimResult:
        """Simulate from ``x0`` with control ``u`` and parameters ``p``.

        Parameters
        ----------
        x0 : array_like, shape (n_x,)
        u : array_like, shape (n_u,) or (n_steps, n_u), optional
            Required when the model has controls.
        p : array_like, shape (n_p,), optional
            Required when the model has parameters.
        progress : bool or callable, optional
        sensitivities : bool
            As for `simulate`.

        Returns
        -------
        SimResult
        """
        inputs = _check_inputs(self.model, self.n_steps, x0, u, p)
        _check_sensitivities(sensitivities)
        return self._run_checked(*inputs, reporter(progress), sensitivities)

    def _run_checked(
        self,
        x0: np.ndarray,
        u: np.ndarray,
        p: np.ndarray,
        report: Callable[[Progress], object] | None,
        sensitivities: bool,
    ) -> SimResult:
        """`run` once its inputs are checked (`simulate` checks them before the build)."""
        chain = StepChain(self.problem) if sensitivities else None
        return run_steps(self.problem, x0, u, p, self.build_time, report, chain)

    def run_batch(
        self,
        x0s,
        *,
        us=None,
        ps=None,
        executor=None,
        max_workers: int | None = None,
        chunk_size: int | None = None,
        progress: ProgressArg = False,
    ) -> list[SimResult]:
        """Simulate many runs: one per entry of ``x0s``, ``us``, ``ps``.

        Parameters
        ----------
        x0s : sequence of array_like, each shape (n_x,)
            Initial states, e.g. an array of shape (N, n_x).
        us : sequence, optional
            One control per run, each of shape (n_u,) or (n_steps, n_u).
        ps : sequence, optional
            One parameter vector per run, each of shape (n_p,); required when the
            model has parameters.
        executor : None, "processes" or an executor, optional
            ``None``: one after the other in this process, with this
            simulator. ``"processes"``: a local pool of ``max_workers``
            processes (default: one per CPU), shut down at the end. Or any
            object with ``submit(fn, *args)`` returning a future with
            ``result()``: a ``concurrent.futures`` executor, or a
            ``dask.distributed.Client`` (workers need fesd importable and
            should run one thread each). Each worker thread builds the step
            problem once (from the pickled model and options) and keeps the
            last one it built, so later batches of the same simulator do not
            build again.
        max_workers : int, optional
            Number of processes of ``executor="processes"``.
        chunk_size : int, optional
            Runs per task sent to an executor (default: 1, the best load
            balance; larger chunks save inter-process traffic of short runs).
        progress : bool or callable, optional
            As for `simulate`, counting runs (a `fesd.Progress` with task
            ``"batch"``, unit ``"run"``) as their results come back in order.

        Returns
        -------
        list of SimResult
            In the order of the inputs, each identical to the `simulate` of
            the same inputs.

        Notes
        -----
        The batch arguments given must have the same length N; one of
        length 1 is used for every run (``x0s=[x0], ps=ps`` sweeps the
        parameters from one initial state).
        """
        jobs = self._batch_jobs(x0s, us, ps)
        report = reporter(progress)
        processes = isinstance(executor, str) and executor == "processes"
        if executor is not None and not (processes or callable(getattr(executor, "submit", None))):
            raise ValueError(
                "executor: expected None, 'processes', a concurrent.futures executor or a "
                f"dask.distributed Client, got {executor!r}"
            )
        if max_workers is not None:
            if not processes:
                raise ValueError("max_workers: only used with executor='processes'")
            check_int("max_workers", max_workers, 1)
        if chunk_size is not None:
            check_int("chunk_size", chunk_size, 1)
        if executor is None:
            return batch.run_here(self.problem, self.build_time, jobs, report)
        size = chunk_size or 1
        chunks = [jobs[i : i + size] for i in range(0, len(jobs), size)]
        if processes:
            # Imported here: multiprocessing is a large part of `import fesd`'s time.
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=max_workers) as pool:
                return batch.submit(pool, self._spec_bytes(), chunks, len(jobs), report)
        return batch.submit(executor, self._spec_bytes(), chunks, len(jobs), report)

    def _batch_jobs(self, x0s, us, ps) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        given = {}
        for name, value in (("x0s", x0s), ("us", us), ("ps", ps)):
            if value is None:
                continue
            try:
                len(value)
            except TypeError:
                ok = False
            else:
                ok = not isinstance(value, (str, bytes))
            if not ok:
                raise ValueError(
                    f"{name}: expected a sequence with one entry per run, got {value!r}"
                )
            given[name] = value
        if "x0s" not in given:
            raise ValueError("x0s: expected a sequence of initial states, got None")
        lengths = {name: len(v) for name, v in given.items()}
        n = max(lengths.values())
        for name, m in lengths.items():
            if m not in (1, n):
                raise ValueError(
                    f"{name}: expected 1 or {n} entries (one per run), got {m}; "
                    + ", ".join(f"{k} has {v}" for k, v in lengths.items() if k != name)
                )

        def entry(name: str, i: int):
            value = given.get(name)
            return None if value is None else value[i if len(value) > 1 else 0]

        def label(name: str, i: int) -> str:
            return f"{name}[{i if lengths.get(name, 1) > 1 else 0}]"

        return [
            _check_inputs(
                self.model,
                self.n_steps,
                entry("x0s", i),
                entry("us", i),
                entry("ps", i),
                names=(label("x0s", i), label("us", i), label("ps", i)),
            )
            for i in range(n)
        ]

    def _spec_bytes(self) -> bytes:
        if self._spec_data is None:
            self._spec_data = batch.pickled(self.spec)
        return self._spec_data

    def __reduce__(self):
        return (_simulator_from_spec, (self._spec_bytes(),))


def _simulator_from_spec(data: bytes) -> Simulator:
    spec = batch.unpickled(data)
    return Simulator(
        spec.model,
        spec.t_final,
        spec.n_steps,
        discretization=spec.discretization,
        solver=spec.solver,
        simulation=spec.simulation,
        reformulation=spec.reformulation,
    )


def _merge(obj, cls, overrides: dict, name: str):
    if obj is not None and not isinstance(obj, cls):
        raise ValueError(f"{name}: expected a {cls.__name__}, got {type(obj).__name__}")
    base = obj if obj is not None else cls()
    return replace(base, **overrides) if overrides else base
