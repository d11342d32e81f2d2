"""NOSBENCH runner: every (problem, method) pair in its own process, one JSON line each.

Solves the NOSBENCH problems (``.json`` / ``.json.gz``, `fesd.mpcc.load_nosbench`) in DIR
with each method of `fesd.mpcc.METHODS`, appends one JSON line per (problem, method) to
``--out`` as soon as it finishes, and prints a summary table per method and per family.

Isolation and time limits
-------------------------
Each pair runs in a fresh Python process (this file started with ``--child``): the solve
gets ``time_limit=S`` and ``max_cpu_time=S`` (the solver's own limits), and the parent kills
the child's process group once ``S + margin`` seconds have passed since its start (load and
NLP construction included). A crash or hang therefore costs one line (status ``"crashed"``
or ``"timeout"`` with the error text), never the run. The child reports plain data only
(floats, strings and the point ``w`` as a list) on its original stdout; anything the
solver libraries print goes to stderr, whose tail is kept for the error text.

The runner's verdict
--------------------
``solved`` is recomputed by the runner, never taken from the solver: the problem is
loaded again in the parent and the returned ``w`` evaluated there. Solved means
constraint violation ``<= 1e-6`` (`Mpcc.constraint_violation`: bounds, ``g`` and the
signs of ``G``, ``H``) and ``max_i min(|G_i|, |H_i|) <= 1e-9``. ``objective``,
``comp_residual`` and ``violation`` in the line are these recomputed values; the solver's
own are kept as ``solver_objective`` and ``solver_comp_residual``. ``solved_loose`` is the
NOSBENCH paper's looser criterion (complementarity residual ``<= 1e-7``, same violation),
with which its published table counts (Scholtes + IPOPT with l-infinity steering: 73.8 % of
the full suite).

Where the time went
-------------------
Each line keeps the solver's phases (``phases``: the relaxation homotopy, the branch NLPs,
the LPECs, the infeasibility measure; NLPs, LPECs, IPOPT iterations and seconds each), and
``overshoot``: solve time beyond the time limit. ``--per-problem`` prints them as a table,
one row per run; an ``infeasible`` run also keeps its certificate (``infeasibility``: the l1
violation at the point, the LPEC's bound on its linearisation) and its point ``w``, which
``benchmarks/check_infeasible.py`` checks by enumerating branches.

Resume
------
Pairs already present in ``--out`` are skipped, so an interrupted run (Ctrl-C, a killed
job) continues where it stopped; a half-written last line is ignored (and re-run).

The peer
--------
``--methods mpecss --mpecss-python VENV/bin/python`` also runs the Python MPCC peer on PyPI,
``mpecss`` (Scholtes regularisation with adaptive paths), installed in its own virtual
environment (a yardstick only, never a dependency of fesd): the child is that interpreter
with a short script (`PEER_CHILD`) that loads the problem with mpecss's own NOSBENCH loader,
calls ``run_mpecss`` from its default start with ``wall_timeout`` set to the time limit, and
returns its point ``z_final``; the same kill deadline holds, and the point is judged here by
the same check as fesd's.

Executors
---------
By default a local pool of ``--jobs`` threads, each driving one child process at a time.
With ``--scheduler ADDRESS`` the pairs are submitted to a Dask distributed cluster
(``dask`` is imported only then: ``pip install 'fesd[dask]'``). Each Dask task is
``subprocess.run`` of the same child command with the same kill deadline, and returns
the child's output: plain JSON data (floats, strings, the point ``w``). The workers
need nothing from this process but that command line, so the interpreter path, fesd,
this file and the problem files must be at the same paths on the workers as here.

Examples
--------
    python benchmarks/nosbench.py DIR [--methods scholtes active_set] [--time-limit 60]
        [--jobs 2] [--scheduler tcp://127.0.0.1:8786] [--out results.jsonl]
        [--problems 'CLS1D_*'] [--summary-only]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import fnmatch
import functools
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

#: The runner's verdict: a point is solved at these tolerances (the NOSBENCH README's).
VIOLATION_TOL = 1e-6
COMP_TOL = 1e-9
#: The NOSBENCH paper's looser complementarity criterion (its published table).
COMP_TOL_LOOSE = 1e-7
#: A solved objective is "worse" than the best solved one of any method on the problem when
#: f - f_best > WORSE_RTOL * |f_best| + WORSE_ATOL.
WORSE_RTOL = 1e-4
WORSE_ATOL = 1e-9
#: Seconds the parent waits beyond the time limit (start-up, loading, NLP construction).
DEFAULT_MARGIN = 15.0
#: Seconds without any finished run, beyond time limit + margin, after which a Dask
#: cluster counts as broken.
DASK_STALL = 120.0
#: Characters of a child's stderr kept in the line of a failed run.
STDERR_TAIL = 2000
#: Thread counts the children get unless already set (one core per job, fair timings).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

SUFFIXES = (".json.gz", ".json")


class UsageError(Exception):
    """Invalid command line (exit code 2)."""


# -- problems and tasks -----------------------------------------------------------


def problem_name(path: str | Path) -> str:
    name = Path(path).name
    for suffix in SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def family_of(problem: str) -> str:
    """The family: the name before its first underscore."""
    return problem.split("_", 1)[0]


def find_problems(directory: Path, patterns: list[str] | None = None) -> list[Path]:
    """NOSBENCH files in ``directory`` whose problem or file name matches a glob."""
    if not directory.is_dir():
        raise UsageError(f"{directory}: not a directory")
    files = sorted(p for p in directory.iterdir() if p.name.endswith(SUFFIXES) and p.is_file())
    if patterns:
        files = [
            p
            for p in files
            if any(
                fnmatch.fnmatchcase(problem_name(p), g) or fnmatch.fnmatchcase(p.name, g)
                for g in patterns
            )
        ]
    return files


def make_tasks(
    files: list[Path], methods: list[str], time_limit: float, margin: float
) -> list[dict]:
    """One plain-data task per (problem, method), by problem then method."""
    return [
        {
            "path": str(path.resolve()),
            "problem": problem_name(path),
            "method": method,
            "time_limit": time_limit,
            "margin": margin,
        }
        for path in files
        for method in methods
    ]


# -- the child process ------------------------------------------------------------


def child_command(path: str, method: str, time_limit: float) -> list[str]:
    """The command of one child: this file in ``--child`` mode, same interpreter."""
    return [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        path,
        method,
        repr(time_limit),
    ]


def child_main(argv: list[str]) -> int:
    """Solve one problem and write plain data as one JSON object to the original stdout.

    C-level output of the solver libraries (fd 1) is sent to stderr, so only the
    result reaches the parent's pipe.
    """
    path, method, time_limit = argv[0], argv[1], float(argv[2])
    for var in THREAD_VARS:  # before numpy / IPOPT load their thread pools
        os.environ.setdefault(var, "1")
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    from fesd.mpcc import load_nosbench, solve

    t0 = time.perf_counter()
    mpcc = load_nosbench(path)
    t1 = time.perf_counter()
    result = solve(mpcc, method, time_limit=time_limit, max_cpu_time=time_limit)
    t2 = time.perf_counter()
    data = {
        "outcome": "finished",
        "status": str(result.status),
        "message": str(result.message),
        "f": float(result.f),
        "comp_residual": float(result.comp_residual),
        "constraint_violation": float(result.constraint_violation),
        "stationarity": str(result.stationarity),
        "n_biactive": int(result.n_biactive),
        "cpu_time": float(result.cpu_time),
        "load_time": t1 - t0,
        "solve_time": t2 - t1,
        "phases": [
            {
                "name": str(ph.name),
                "nlps": int(ph.nlps),
                "lpecs": int(ph.lpecs),
                "ipopt_iterations": int(ph.ipopt_iterations),
                "time": float(ph.time),
            }
            for ph in result.phases
        ],
        "w": [float(x) for x in result.w],
    }
    cert = getattr(result, "infeasibility", None)
    if cert is not None:
        data["infeasibility"] = {
            "violation": float(cert.violation),
            "max_violation": float(cert.max_violation),
            "lpec_bound": float(cert.lpec_bound),
            "rho": float(cert.rho),
            "n_tied": int(cert.n_tied),
            "bound_tol": float(getattr(cert, "bound_tol", 0.0)),
        }
    json.dump(data, out)
    out.flush()
    return 0


#: The peer's method name and its child (run by the peer's own interpreter).
PEER = "mpecss"
PEER_CHILD = r"""
import gzip, json, os, shutil, sys, tempfile, time
path, time_limit = sys.argv[1], float(sys.argv[2])
out = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)
sys.stdout = sys.stderr
from mpecss import run_mpecss
from mpecss.helpers.loaders.nosbench_loader import load_nosbench
t0 = time.perf_counter()
with tempfile.TemporaryDirectory() as tmp:
    plain = os.path.join(tmp, os.path.basename(path).removesuffix(".gz"))
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rb") as src, open(plain, "wb") as dst:
        shutil.copyfileobj(src, dst)
    problem = load_nosbench(plain)
t1 = time.perf_counter()
res = run_mpecss(problem, problem["x0_fn"](0), {"wall_timeout": time_limit})
t2 = time.perf_counter()
w = [float(x) for x in res["z_final"]][: problem["n_x"]]
json.dump({"outcome": "finished", "status": str(res["status"]), "message": "mpecss",
           "f": float(res["f_final"]), "comp_residual": float(res["comp_res"]),
           "constraint_violation": float("nan"), "stationarity": str(res["stationarity"]),
           "n_biactive": 0, "cpu_time": t2 - t1, "load_time": t1 - t0, "solve_time": t2 - t1,
           "phases": [], "w": w}, out)
out.flush()
"""


def task_command(task: dict) -> list[str]:
    """The child of a task: fesd's (`child_command`) or, for `PEER`, the peer's."""
    if task["method"] == PEER:
        python = task.get("peer_python")
        if not python:
            raise UsageError(f"--methods {PEER}: needs --mpecss-python (its venv's python)")
        return [python, "-c", PEER_CHILD, task["path"], repr(task["time_limit"])]
    return child_command(task["path"], task["method"], task["time_limit"])


# -- running one task (in a pool thread, or on a Dask worker) ----------------------


def _kill(proc: subprocess.Popen) -> None:
    """Kill a child and its process group (it leads its own session)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.kill()
    except ProcessLookupError:
        pass


class Children:
    """The children started by this process's pool threads, to stop them on interrupt."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopped = False

    def started(self, proc: subprocess.Popen) -> bool:
        """Register a new child; False (and the child killed) once stopped."""
        with self._lock:
            if not self.stopped:
                self._procs.add(proc)
                return True
        _kill(proc)
        return False

    def finished(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(proc)

    def kill_all(self) -> None:
        with self._lock:
            self.stopped = True
            procs = list(self._procs)
        for proc in procs:
            _kill(proc)


#: The local pool's children (a Dask worker runs `run_task` without one).
CHILDREN = Children()


def _tail(text: bytes | str | None) -> str:
    if not text:
        return ""
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    return text[-STDERR_TAIL:]


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1].strip() if lines else ""


def _deadline(task: dict) -> float:
    return float(task["time_limit"]) + float(task["margin"])


def _timed_out(task: dict, wall: float, err: bytes | str | None = None) -> dict:
    return {
        "outcome": "timeout",
        "wall": wall,
        "error": (
            f"killed after {_deadline(task):g} s (time limit {task['time_limit']:g} s "
            f"+ margin {task['margin']:g} s)"
        ),
        "stderr": _tail(err),
    }


def child_outcome(returncode: int, out: bytes | str, err: bytes | str, wall: float) -> dict:
    """The child's result object, or a ``"crashed"`` outcome saying why there is none."""
    stderr = _tail(err)
    if returncode != 0:
        how = f"killed by signal {-returncode}" if returncode < 0 else f"exit code {returncode}"
        last = _last_line(stderr)
        return {
            "outcome": "crashed",
            "wall": wall,
            "error": f"child {how}" + (f": {last}" if last else ""),
            "stderr": stderr,
        }
    try:
        data = json.loads(out)
        if not isinstance(data, dict) or data.get("outcome") != "finished":
            raise ValueError("not a result object")
    except ValueError as exc:
        return {
            "outcome": "crashed",
            "wall": wall,
            "error": f"child returned no result ({exc})",
            "stderr": stderr,
        }
    data["wall"] = wall
    return data


def run_task(task: dict, children: Children | None = None) -> dict:
    """Run one (problem, method) in a child process; the child's plain data, or why not.

    Returns a dict with ``outcome`` ``"finished"`` (the child's fields), ``"timeout"``
    (its process group killed at ``time_limit + margin``) or ``"crashed"`` (non-zero
    exit, no result, or the process could not be started), with ``wall`` seconds and
    ``error`` text.
    """
    argv = task_command(task)
    start = time.perf_counter()
    try:
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
    except OSError as err:
        return {"outcome": "crashed", "wall": 0.0, "error": f"cannot start child: {err}"}
    if children is not None and not children.started(proc):
        proc.communicate()
        return {"outcome": "crashed", "wall": 0.0, "error": "run interrupted"}
    try:
        try:
            out, err = proc.communicate(timeout=_deadline(task))
        except subprocess.TimeoutExpired:
            _kill(proc)
            _, err = proc.communicate()
            return _timed_out(task, time.perf_counter() - start, err)
    finally:
        if children is not None:
            children.finished(proc)
    return child_outcome(proc.returncode, out, err, time.perf_counter() - start)


# -- executors: iterate (task, raw result) as they finish --------------------------


def run_local(tasks: list[dict], jobs: int) -> Iterator[tuple[dict, dict]]:
    """A pool of ``jobs`` threads, each running one child process at a time."""
    children = CHILDREN
    children.stopped = False
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=jobs)
    futures = {pool.submit(run_task, task, children): task for task in tasks}
    try:
        for fut in concurrent.futures.as_completed(futures):
            task = futures[fut]
            try:
                raw = fut.result()
            except Exception as exc:  # a bug in run_task itself: still one line
                raw = {"outcome": "crashed", "wall": 0.0, "error": f"runner: {exc!r}"}
            yield task, raw
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        children.kill_all()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_dask(tasks: list[dict], address: str) -> Iterator[tuple[dict, dict]]:
    """Submit the tasks to the Dask scheduler at ``address``; results as they finish.

    Connects (and fails with `UsageError`) at once, before anything runs. Each Dask
    task runs the same child process with the same kill deadline (`subprocess.run` with
    ``timeout``, which kills the child), so a healthy cluster finishes some run at least
    every ``time_limit + margin`` seconds; when none finishes for that long plus
    `DASK_STALL`, the cluster is taken as broken (e.g. no workers) and a `RuntimeError`
    ends the run: the pairs still pending get no line, so a rerun resumes them.
    """
    try:
        import distributed
    except ImportError as exc:
        raise UsageError(
            f"--scheduler needs dask.distributed, which is not installed ({exc}); "
            "install it with: pip install 'fesd[dask]'  (or: pip install 'dask[distributed]')"
        ) from exc
    try:
        client = distributed.Client(address, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"--scheduler: cannot connect to {address}: {exc}") from exc
    stall = max(float(t["time_limit"]) + float(t["margin"]) for t in tasks) + DASK_STALL
    return _dask_results(client, distributed, tasks, address, stall)


def _dask_results(client, distributed, tasks, address, stall) -> Iterator[tuple[dict, dict]]:
    futures = {}
    try:
        for task in tasks:
            # The task is subprocess.run of the child command (stdlib only: the workers
            # need fesd and this file at the same path, nothing to unpickle of ours).
            call = functools.partial(
                subprocess.run,
                task_command(task),
                stdin=subprocess.DEVNULL,
                capture_output=True,
                timeout=_deadline(task),
            )
            futures[client.submit(call, pure=False, retries=0)] = task
        pending = set(futures)
        while pending:
            try:
                done, pending = distributed.wait(
                    list(pending), timeout=stall, return_when="FIRST_COMPLETED"
                )
            except TimeoutError as exc:
                raise RuntimeError(
                    f"Dask cluster at {address}: no run finished within {stall:g} s, "
                    f"{len(pending)} pending (no workers?); rerun to resume"
                ) from exc
            for fut in done:
                task = futures[fut]
                try:
                    proc = fut.result()
                except subprocess.TimeoutExpired:  # subprocess.run killed the child
                    raw = _timed_out(task, _deadline(task))
                except Exception as exc:  # no child started, its worker died, ...
                    raw = {"outcome": "crashed", "wall": 0.0, "error": f"dask: {exc!r}"}
                else:
                    raw = child_outcome(proc.returncode, proc.stdout, proc.stderr, math.nan)
                    if raw["outcome"] == "finished":  # wall on the worker: the child's own
                        raw["wall"] = raw.get("load_time", 0.0) + raw.get("solve_time", 0.0)
                yield task, raw
    finally:
        client.cancel(list(futures))
        client.close()


# -- the runner's verdict ----------------------------------------------------------


class Verifier:
    """Loads problems again (small LRU cache) and judges returned points."""

    def __init__(self, cache_size: int = 8) -> None:
        self._cache: OrderedDict[str, object] = OrderedDict()
        self._size = cache_size

    def load(self, path: str):
        from fesd.mpcc import load_nosbench

        if path in self._cache:
            self._cache.move_to_end(path)
            return self._cache[path]
        mpcc = load_nosbench(path)
        self._cache[path] = mpcc
        while len(self._cache) > self._size:
            self._cache.popitem(last=False)
        return mpcc

    def check(self, path: str, w: list[float]) -> dict:
        """``objective``, ``comp_residual``, ``violation`` and ``solved`` at ``w``."""
        import numpy as np

        mpcc = self.load(path)
        w_arr = np.asarray(w, dtype=float).ravel()
        if w_arr.size != mpcc.n_w:
            raise ValueError(f"returned w has {w_arr.size} entries, the problem {mpcc.n_w}")
        violation = float(mpcc.constraint_violation(w_arr, mpcc.p0))
        residual = float(mpcc.complementarity_residual(w_arr, mpcc.p0))
        objective = float(mpcc.objective_value(w_arr, mpcc.p0))
        finite = bool(np.all(np.isfinite(w_arr))) and violation <= VIOLATION_TOL
        return {
            "objective": objective,
            "comp_residual": residual,
            "violation": violation,
            "solved": finite and residual <= COMP_TOL,
            "solved_loose": finite and residual <= COMP_TOL_LOOSE,
        }


def make_record(task: dict, raw: dict, verifier: Verifier) -> dict:
    """The JSON line of one (problem, method)."""
    rec = {
        "problem": task["problem"],
        "family": family_of(task["problem"]),
        "method": task["method"],
        "time_limit": task["time_limit"],
        "status": None,
        "solved": False,
        "objective": None,
        "comp_residual": None,
        "violation": None,
        "stationarity": None,
        "n_biactive": None,
        "time": raw.get("wall", 0.0),
        "wall": raw.get("wall", 0.0),
        "error": None,
    }
    if raw.get("outcome") != "finished":
        rec["overshoot"] = max(float(rec["time"]) - float(task["time_limit"]), 0.0)
        rec["status"] = raw.get("outcome", "crashed")
        rec["error"] = raw.get("error") or "unknown failure"
        if raw.get("stderr"):
            rec["stderr"] = raw["stderr"]
        return rec
    rec.update(
        status=raw["status"],
        message=raw.get("message"),
        stationarity=raw.get("stationarity"),
        n_biactive=raw.get("n_biactive"),
        time=raw.get("solve_time", rec["time"]),
        load_time=raw.get("load_time"),
        cpu_time=raw.get("cpu_time"),
        solver_objective=raw.get("f"),
        solver_comp_residual=raw.get("comp_residual"),
        solver_violation=raw.get("constraint_violation"),
        phases=raw.get("phases", []),
    )
    rec["overshoot"] = max(float(rec["time"]) - float(task["time_limit"]), 0.0)
    if raw.get("infeasibility"):
        rec["infeasibility"] = raw["infeasibility"]
        rec["w"] = raw["w"]  # the evidence, for an independent check
    try:
        rec.update(verifier.check(task["path"], raw["w"]))
    except Exception as exc:
        rec["solved"] = False
        rec["error"] = f"verification failed: {exc!r}"
    return rec


def _plain(value):
    """JSON-safe: non-finite floats become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


# -- the output file ---------------------------------------------------------------


def read_records(path: Path) -> list[dict]:
    """The records of a JSONL file; unreadable lines (a half-written last one) are skipped."""
    if not path.exists():
        return []
    records = []
    with path.open(encoding="utf-8") as fh:
        for number, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                print(f"warning: {path}:{number}: unreadable line skipped", file=sys.stderr)
                continue
            if isinstance(rec, dict) and "problem" in rec and "method" in rec:
                records.append(rec)
    return records


def append_record(path: Path, record: dict) -> None:
    """Append one line (starting a new line if the file ends mid-line) and flush it."""
    line = json.dumps(_plain(record), allow_nan=False)
    with path.open("a+b") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() > 0:
            fh.seek(-1, os.SEEK_END)
            if fh.read(1) != b"\n":
                fh.write(b"\n")
        fh.write(line.encode("utf-8") + b"\n")
        fh.flush()
        os.fsync(fh.fileno())


def run(
    tasks: list[dict],
    out: Path,
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """Run the tasks not yet in ``out``, appending a line each; the new records."""
    done = {(r["problem"], r["method"]) for r in read_records(out)}
    todo = [t for t in tasks if (t["problem"], t["method"]) not in done]
    if progress:
        progress(
            f"{len(tasks) - len(todo)} of {len(tasks)} runs already in {out}, {len(todo)} to go"
        )
    if not todo:
        return []
    out.parent.mkdir(parents=True, exist_ok=True)
    verifier = Verifier()
    results = run_dask(todo, scheduler) if scheduler else run_local(todo, jobs)
    records = []
    for k, (task, raw) in enumerate(results, 1):
        rec = make_record(task, raw, verifier)
        append_record(out, rec)
        records.append(rec)
        if progress:
            verdict = "solved" if rec["solved"] else "not solved"
            progress(
                f"[{k:>{len(str(len(todo)))}}/{len(todo)}] {rec['problem']} {rec['method']}: "
                f"{verdict} (status {rec['status']}) {rec['time']:.2f} s"
                + (f"  ({rec['error']})" if rec.get("error") else "")
            )
    return records


# -- summary -----------------------------------------------------------------------


def _latest(records: Iterable[dict]) -> list[dict]:
    """One record per (problem, method): the last one."""
    by_pair: dict[tuple[str, str], dict] = {}
    for rec in records:
        by_pair[(rec["problem"], rec["method"])] = rec
    return list(by_pair.values())


def best_objectives(records: Iterable[dict]) -> dict[str, float]:
    """Per problem, the best (smallest) objective among solved records of any method."""
    best: dict[str, float] = {}
    for rec in records:
        f = rec.get("objective")
        if rec.get("solved") and isinstance(f, int | float) and math.isfinite(f):
            best[rec["problem"]] = min(best.get(rec["problem"], math.inf), float(f))
    return best


def is_worse(rec: dict, best: dict[str, float]) -> bool:
    """A solved record whose objective exceeds the problem's best solved one."""
    if not rec.get("solved") or rec.get("objective") is None:
        return False
    f_best = best.get(rec["problem"])
    if f_best is None:
        return False
    return float(rec["objective"]) - f_best > WORSE_RTOL * abs(f_best) + WORSE_ATOL


def _stats(group: list[dict], best: dict[str, float]) -> dict:
    times = [float(r["time"]) for r in group if isinstance(r.get("time"), int | float)]
    solved = sum(1 for r in group if r.get("solved"))
    return {
        "runs": len(group),
        "solved": solved,
        "fraction": solved / len(group) if group else math.nan,
        "claimed": sum(1 for r in group if r.get("status") == "solved"),
        "median": statistics.median(times) if times else math.nan,
        "total": sum(times),
        "worse": sum(1 for r in group if is_worse(r, best)),
        "failed_runs": sum(1 for r in group if r.get("status") in ("timeout", "crashed")),
        "loose": sum(1 for r in group if solved_loose(r)),
        "infeasible": sum(1 for r in group if r.get("status") == "infeasible"),
        "time_limit": sum(1 for r in group if r.get("status") == "time_limit"),
        "overshoot": max((overshoot(r) for r in group), default=0.0),
    }


def solved_loose(rec: dict) -> bool:
    """The paper's criterion (older lines: from their recomputed residual and violation)."""
    if "solved_loose" in rec:
        return bool(rec["solved_loose"])
    res, viol = rec.get("comp_residual"), rec.get("violation")
    if not isinstance(res, int | float) or not isinstance(viol, int | float):
        return False
    return res <= COMP_TOL_LOOSE and viol <= VIOLATION_TOL


def overshoot(rec: dict) -> float:
    """Seconds of solve time beyond the run's time limit (0 within it)."""
    t, limit = rec.get("time"), rec.get("time_limit")
    if not isinstance(t, int | float) or not isinstance(limit, int | float):
        return 0.0
    return max(float(t) - float(limit), 0.0)


_HEAD = (
    "runs",
    "solved",
    "solved %",
    "solver ok",
    "median s",
    "total s",
    "worse obj",
    "killed",
    "1e-7",
    "1e-7 %",
    "infeas",
    "t-limit",
    "over s",
)


def _row(label: list[str], s: dict, widths: list[int]) -> str:
    cells = [
        str(s["runs"]),
        str(s["solved"]),
        f"{100 * s['fraction']:.1f}",
        str(s["claimed"]),
        f"{s['median']:.2f}",
        f"{s['total']:.1f}",
        str(s["worse"]),
        str(s["failed_runs"]),
        str(s["loose"]),
        f"{100 * s['loose'] / s['runs']:.1f}" if s["runs"] else "nan",
        str(s["infeasible"]),
        str(s["time_limit"]),
        f"{s['overshoot']:.2f}",
    ]
    left = "  ".join(f"{c:<{w}}" for c, w in zip(label, widths, strict=True))
    return left + "".join(f"{c:>11}" for c in cells)


def summarize(records: Iterable[dict]) -> str:
    """The summary tables: per method, then per family and method."""
    records = _latest(records)
    if not records:
        return "no results"
    best = best_objectives(records)
    methods = sorted({r["method"] for r in records})
    families = sorted({r.get("family") or family_of(r["problem"]) for r in records})
    lines = []
    w_m = max(6, *(len(m) for m in methods))
    w_f = max(6, *(len(f) for f in families))
    head = "".join(f"{h:>11}" for h in _HEAD)
    lines.append("per method")
    lines.append(f"{'method':<{w_m}}" + head)
    for m in methods:
        group = [r for r in records if r["method"] == m]
        lines.append(_row([m], _stats(group, best), [w_m]))
    lines.append("")
    lines.append("per family")
    lines.append(f"{'family':<{w_f}}  {'method':<{w_m}}" + head)
    for fam in families:
        for m in methods:
            group = [
                r
                for r in records
                if r["method"] == m and (r.get("family") or family_of(r["problem"])) == fam
            ]
            if group:
                lines.append(_row([fam, m], _stats(group, best), [w_f, w_m]))
    lines.append("")
    lines += [
        f"solved: recomputed at the returned point (violation <= {VIOLATION_TOL:g}, "
        f"max_i min(|G_i|,|H_i|) <= {COMP_TOL:g})",
        "solver ok: the solver's own status was 'solved'",
        "median s, total s: solve wall time over all runs (killed runs: until killed)",
        "worse obj: solved, but objective > best solved objective of any method on the "
        f"problem + {WORSE_RTOL:g}*|best| + {WORSE_ATOL:g}",
        "killed: child process timed out (killed) or crashed",
        f"1e-7: solved at the NOSBENCH paper's looser criterion (residual <= {COMP_TOL_LOOSE:g})",
        "infeas, t-limit: runs that ended with status 'infeasible' (certified), 'time_limit'",
        "over s: the largest solve time beyond the time limit",
    ]
    return "\n".join(lines)


#: The phases of a record, in the order of the per-problem table.
PHASES = ("homotopy", "branch", "lpec", "infeasibility")


def per_problem(records: Iterable[dict]) -> str:
    """One row per run: verdicts, time, overshoot and the seconds of each solver phase."""
    records = sorted(_latest(records), key=lambda r: (r["problem"], r["method"]))
    if not records:
        return "no results"
    w_p = max(7, *(len(r["problem"]) for r in records))
    w_m = max(6, *(len(r["method"]) for r in records))
    head = ["status", "strict", "1e-7", "time s", "over s"]
    head += [f"{ph[:7]} s" for ph in PHASES] + ["NLPs", "LPECs", "iters"]
    lines = [f"{'problem':<{w_p}}  {'method':<{w_m}}" + "".join(f"{h:>13}" for h in head)]
    for r in records:
        phases = {ph.get("name"): ph for ph in r.get("phases") or []}

        def secs(name: str, phases: dict = phases) -> str:
            ph = phases.get(name)
            return "-" if ph is None else f"{float(ph.get('time') or 0.0):.2f}"

        cells = [
            str(r.get("status")),
            "yes" if r.get("solved") else "no",
            "yes" if solved_loose(r) else "no",
            f"{float(r.get('time') or 0.0):.2f}",
            f"{overshoot(r):.2f}",
            *(secs(ph) for ph in PHASES),
            str(sum(int(ph.get("nlps") or 0) for ph in phases.values())),
            str(sum(int(ph.get("lpecs") or 0) for ph in phases.values())),
            str(sum(int(ph.get("ipopt_iterations") or 0) for ph in phases.values())),
        ]
        lines.append(
            f"{r['problem']:<{w_p}}  {r['method']:<{w_m}}" + "".join(f"{c:>13}" for c in cells)
        )
    lines.append("")
    lines.append(
        "phase seconds as the solver measured them: homotopy = its relaxed NLPs (IPOPT), "
        "branch = branch NLPs, lpec = LPEC MILPs, infeasi = the violation measure; the rest "
        "of 'time s' is building the NLPs and Python"
    )
    return "\n".join(lines)


# -- command line ------------------------------------------------------------------


def build_parser(method_names: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nosbench.py",
        description="Run fesd.mpcc methods on NOSBENCH problems, one process per run.",
    )
    parser.add_argument("dir", type=Path, help="directory of NOSBENCH .json / .json.gz files")
    parser.add_argument(
        "--methods",
        nargs="+",
        metavar="NAME",
        help=f"methods to run, of {', '.join(method_names)} (default: all)",
    )
    parser.add_argument(
        "--time-limit", type=float, default=60.0, metavar="S", help="seconds per run (default 60)"
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=DEFAULT_MARGIN,
        metavar="S",
        help=f"the child is killed at time limit + S (default {DEFAULT_MARGIN:g})",
    )
    parser.add_argument(
        "--jobs", type=int, default=1, metavar="N", help="parallel local runs (default 1)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask distributed cluster (e.g. tcp://127.0.0.1:8786) instead",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("nosbench_results.jsonl"),
        metavar="FILE",
        help="JSONL results, appended to and resumed from (default nosbench_results.jsonl)",
    )
    parser.add_argument(
        "--problems",
        action="append",
        metavar="GLOB",
        help="only problems whose name matches (repeatable), e.g. 'CLS1D_*'",
    )
    parser.add_argument(
        "--summary-only", action="store_true", help="print the summary of --out, run nothing"
    )
    parser.add_argument(
        "--mpecss-python",
        metavar="PYTHON",
        help=f"interpreter of a venv with mpecss installed, for --methods {PEER} (the peer)",
    )
    parser.add_argument(
        "--per-problem",
        action="store_true",
        help="also print one row per run: verdicts, overshoot, seconds per solver phase",
    )
    return parser


def _methods(arg: list[str] | None, valid: list[str]) -> list[str]:
    if not arg:
        return list(valid)
    names = [n for item in arg for n in item.split(",") if n]
    bad = [n for n in names if n not in valid]
    if bad:
        raise UsageError(f"--methods: unknown method {bad[0]!r}; choose from {', '.join(valid)}")
    return list(dict.fromkeys(names))


def _tasks_of(args: argparse.Namespace, methods: list[str]) -> list[dict]:
    """The runs the command line asks for; `UsageError` where an argument is wrong."""
    if not (args.time_limit > 0 and math.isfinite(args.time_limit)):
        raise UsageError(f"--time-limit: expected a positive number, got {args.time_limit}")
    if not args.margin >= 0:
        raise UsageError(f"--margin: expected a number >= 0, got {args.margin}")
    if args.jobs < 1:
        raise UsageError(f"--jobs: expected an integer >= 1, got {args.jobs}")
    files = find_problems(args.dir, args.problems)
    if not files:
        raise UsageError(f"{args.dir}: no NOSBENCH problems (.json, .json.gz) match")
    tasks = make_tasks(files, methods, args.time_limit, args.margin)
    if PEER in methods:
        if not args.mpecss_python or not Path(args.mpecss_python).is_file():
            raise UsageError(
                f"--methods {PEER}: --mpecss-python must name the python of a venv with "
                f"mpecss installed, got {args.mpecss_python!r}"
            )
        for task in tasks:
            task["peer_python"] = args.mpecss_python
    return tasks


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--child"]:
        return child_main(argv[1:])
    from fesd.mpcc import METHODS

    valid = [*METHODS, PEER]
    parser = build_parser(valid)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 2
    try:
        # (By default fesd's methods; the peer only when named.)
        methods = _methods(args.methods, valid) if args.methods else list(METHODS)
        tasks = _tasks_of(args, methods)
        start = time.perf_counter()
        if not args.summary_only:
            try:
                run(
                    tasks,
                    args.out,
                    jobs=args.jobs,
                    scheduler=args.scheduler,
                    progress=lambda s: print(s, file=sys.stderr, flush=True),
                )
            except RuntimeError as err:
                print(f"error: {err}", file=sys.stderr)
                return 1
            except KeyboardInterrupt:
                CHILDREN.kill_all()
                print(
                    f"\ninterrupted; rerun the same command to resume from {args.out}",
                    file=sys.stderr,
                )
                return 130
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    selected = {(t["problem"], t["method"]) for t in tasks}
    records = [r for r in read_records(args.out) if (r["problem"], r["method"]) in selected]
    if args.per_problem:
        print(per_problem(records))
        print()
    print(summarize(records))
    if not args.summary_only:
        print(f"\nwall time of this run: {elapsed:.1f} s ({args.out})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
