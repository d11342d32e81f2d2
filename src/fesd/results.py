"""Result objects of simulation and optimal control (named fields, SciPy style).

Both results save to and load from ``.npz`` (NumPy, arrays stored as they
are) and ``.json`` files, and convert to and from plain JSON-serialisable
dicts; every field survives the round trip bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import MISSING, asdict, dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import casadi as ca
import numpy as np

from fesd._validate import check_symbols, is_number, symbol_ids
from fesd.discretization import LOBATTO_IIIC_LIMITATION
from fesd.mpcc import NlpSolveStats
from fesd.rk import ButcherTableau
from fesd.status import Outcome, Status

if TYPE_CHECKING:
    from pathlib import Path

    from fesd.discretization import DiscretizationOptions
    from fesd.model import FilippovModel

__all__ = [
    "COLLAPSED_RELATIVE",
    "SWITCH_KINDS",
    "ElementPoints",
    "Grid",
    "OcpResult",
    "Sensitivities",
    "SimResult",
    "StageStates",
    "StepStats",
    "SurfaceChange",
    "SwitchEvent",
    "Trajectory",
    "active_sets",
    "element_times",
    "failure_hint",
    "grid_of",
    "switch_times_of",
]

#: Version of the saved format (``"version"`` in files and dicts).
FORMAT_VERSION = 1
#: Suffixes `save` and `load` understand.
SAVE_FORMATS = (".npz", ".json")

#: A Filippov weight above this counts its region as active. Far above the
#: complementarity tolerance (1e-9) and far below any genuine weight.
ACTIVE_THRESHOLD = 1e-6

#: An element not longer than this fraction of the longest one has collapsed
#: (FESD may shrink one onto a switch): it has no interior to say anything.
COLLAPSED_RELATIVE = 1e-10

_METHODS = ("predicted", "predicted_switch", "homotopy")


@dataclass(frozen=True)
class StepStats(Outcome):
    """Cost and outcome of one simulation step.

    ``method`` is ``"predicted"`` (active set carried over, solved by Newton
    on the branch system, no NLP), ``"predicted_switch"`` (a single switch
    located by a branch solve with free step sizes, no NLP) or
    ``"homotopy"`` (relaxation homotopy, possibly finished by a branch
    solve: ``polished``). ``status`` is a `Status` (the MPCC solve's, or
    ``"solved"`` for a step without NLP). A step that was split into shorter
    ones (`SimulationOptions.max_step_splits`) has one record per part, all
    with its ``step``; ``cpu_time`` of the first part includes the failed
    attempts before the split.
    """

    step: int
    t_start: float
    method: str
    polished: bool
    nlp_solves: int
    ipopt_iterations: int
    newton_iterations: int
    comp_residual: float
    cpu_time: float
    status: Status
    message: str


def _step_status(entry: Any) -> Any:
    """A saved step record; one saved before steps had a status has a ``success`` flag."""
    if not isinstance(entry, dict) or "success" not in entry or "status" in entry:
        return entry
    out = {k: v for k, v in entry.items() if k != "success"}
    out["status"] = "solved" if entry["success"] else "failed"
    return out


def active_sets(theta: np.ndarray, threshold: float = ACTIVE_THRESHOLD) -> list[frozenset[int]]:
    """Active regions per element from stage weights of shape (n_el, n_s, n_theta).

    Elements with the same active regions share one set: a long run has few
    distinct ones, and a set per element would cost more than its weights.
    """
    theta = np.asarray(theta)
    if theta.shape[0] == 0:
        return []
    rows, which = np.unique(theta.max(axis=1) > threshold, axis=0, return_inverse=True)
    distinct = [frozenset(np.flatnonzero(row).tolist()) for row in rows]
    return [distinct[i] for i in which.ravel()]


def switch_times_of(t: np.ndarray, sets: list[frozenset[int]]) -> np.ndarray:
    """Element-boundary times where the active set changes.

    Elements of zero length (FESD may collapse one onto a switch) carry no
    information: they are skipped, so a switch is reported once.
    """
    h = np.diff(t)
    scale = float(np.max(h, initial=0.0))
    kept = [n for n in range(len(sets)) if h[n] > COLLAPSED_RELATIVE * scale]
    return np.array(
        [t[b] for a, b in zip(kept, kept[1:], strict=False) if sets[b] != sets[a]], dtype=float
    )


def element_times(
    h: np.ndarray, c: Sequence[float] | np.ndarray, t0: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The times of a grid of elements of lengths ``h`` (shape (n_el,)) from ``t0``.

    Returns the element boundaries, shape (n_el + 1,), and the stage times
    ``t_n + c_i h_n`` of the RK nodes ``c``, shape (n_el, n_s).
    """
    h = np.asarray(h, dtype=float).ravel()
    t = np.concatenate([[0.0], np.cumsum(h)])
    if t0:
        t = t0 + t
    return t, t[:-1, None] + h[:, None] * np.asarray(c, dtype=float)[None, :]


@dataclass(frozen=True)
class Grid:
    """The solution grid of a result, assembled from its elements (`grid_of`).

    Attributes
    ----------
    t : ndarray, shape (n_el + 1,)
        Element boundary times, from 0.
    h : ndarray, shape (n_el,)
    t_stages : ndarray, shape (n_el, n_s)
    active : list of frozenset
        Active regions of each element (`active_sets`).
    switch_times : ndarray
        Boundaries where the active set changes (`switch_times_of`).
    """

    t: np.ndarray
    h: np.ndarray
    t_stages: np.ndarray
    active: list[frozenset[int]]
    switch_times: np.ndarray


def grid_of(h: np.ndarray, theta: np.ndarray, c: Sequence[float] | np.ndarray) -> Grid:
    """The grid of elements of lengths ``h`` (n_el,) with stage weights ``theta``
    (n_el, n_s, n_theta) of an RK method with nodes ``c``."""
    h = np.asarray(h, dtype=float).ravel()
    t, t_stages = element_times(h, c)
    sets = active_sets(theta)
    return Grid(t, h, t_stages, sets, switch_times_of(t, sets))


@dataclass(frozen=True)
class StageStates:
    """States a solver tried at stage points, with their times and controls
    (what `failure_hint` checks).

    Attributes
    ----------
    x : ndarray, shape (n, n_x)
    t : ndarray, shape (n,)
    u : ndarray, shape (n, n_u)
    """

    x: np.ndarray
    t: np.ndarray
    u: np.ndarray


def failure_hint(
    finite: Callable[..., str | None],
    p: np.ndarray,
    tried: Iterable[StageStates],
    discretization: DiscretizationOptions,
    where: str,
) -> str:
    """What the message of a failed solve adds (simulation steps and OCPs alike).

    The first model expression that is not finite (NaN) at a stage state
    the solver tried (``finite`` is the model's `fesd.model.FiniteCheck`,
    ``p`` the model parameters; points in the order of ``tried``), as
    ``"; <where>, <expression>"`` (``where`` a format string, ``{t}`` the
    stage's time); else a known limitation of the scheme, if one applies;
    else ``""``.
    """
    for states in tried:
        for x, t, u in zip(states.x, states.t, states.u, strict=True):
            undefined = finite(x, u, p, t=t, nan_only=True)
            if undefined is not None:
                return f"; {where.format(t=t)}, {undefined}"
    if discretization.fesd and discretization.scheme == "lobatto_iiic":
        return f" (possibly a known limitation: {LOBATTO_IIIC_LIMITATION})"
    return ""


#: The kinds of a `SurfaceChange` (those of `fesd.reference.ReferenceEvent`).
SWITCH_KINDS = ("crossing", "slide_start", "slide_end")


@dataclass(frozen=True)
class SurfaceChange:
    """How one switching function changed at a switch.

    Attributes
    ----------
    surface : int
        Index ``j`` of the switching function ``c_j`` among all of the
        model's (its subsystems in order).
    kind : str or None
        ``"crossing"`` (the active regions were on one side of ``c_j = 0``
        and are on the other), ``"slide_start"`` (one side to both: a
        sliding mode on ``c_j = 0`` starts), ``"slide_end"`` (both sides to
        one: it ends); None for any other change (several regions of a
        subsystem at once).
    """

    surface: int
    kind: str | None


@dataclass(frozen=True)
class SwitchEvent:
    """A switch of a discrete solution (`Trajectory.events`).

    Attributes
    ----------
    t : float
        Its time: the element boundary where the active set changes.
    changes : tuple of SurfaceChange
        The switching functions that changed there, and how (empty where the
        model is not known).
    """

    t: float
    changes: tuple[SurfaceChange, ...]


def _change_kind(before: set[int], after: set[int]) -> str | None:
    """The kind of change of the signs ``S_ij`` of the active regions of one function."""
    if len(before) == 1 and len(after) == 1:
        return "crossing"
    if len(before) == 1 and len(after) == 2:
        return "slide_start"
    if len(before) == 2 and len(after) == 1:
        return "slide_end"
    return None


@dataclass(frozen=True)
class ElementPoints:
    """The computed points of every element of a trajectory, in time order
    (`Trajectory.element_points`).

    Per element: its left boundary, its stage points at nodes distinct from
    the boundaries and from each other, and its right boundary. Where a
    stage node repeats or coincides with a boundary (Radau's ``c = 1``,
    Lobatto's ``c = 0``, RK4's ``c = 1/2`` twice) the first of them is kept
    and the boundary value wins: a repeated node's stage values are
    intermediate predictions, not the solution.

    Attributes
    ----------
    t : ndarray, shape (n_el, m)
        Their times (the stored times, bit for bit).
    x : ndarray, shape (n_el, m, n_x)
        Their states (the stored states).
    tau : ndarray, shape (n_el, m)
        Their place in the element, ``(t - t_n) / h_n``, from 0 to 1.
    collapsed : ndarray of bool, shape (n_el,)
        Elements of (about) zero length (`COLLAPSED_RELATIVE`): no interior.
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    collapsed: np.ndarray


class Trajectory:
    """What `SimResult` and `OcpResult` share: a discrete solution on a grid of elements.

    The grid (`grid_of`), dense output between the computed points
    (`evaluate`, as SciPy's ``OdeResult.sol`` or diffrax's
    ``Solution.evaluate``) and the switches with what changed at each
    (`events`).
    """

    t: np.ndarray
    x: np.ndarray
    h: np.ndarray
    t_stages: np.ndarray
    x_stages: np.ndarray
    theta: np.ndarray
    switch_times: np.ndarray
    tableau: ButcherTableau | None

    @property
    def dense_is_polynomial(self) -> bool:
        """Whether `evaluate` gives the collocation polynomial of each element (the
        tableau is a collocation method) rather than straight lines."""
        return self.tableau is not None and self.tableau.is_collocation

    def element_points(self) -> ElementPoints:
        """The computed points of each element (its boundaries and distinct stage points)."""
        t = np.asarray(self.t, dtype=float)
        n_el = len(t) - 1
        x = np.asarray(self.x, dtype=float).reshape(len(t), -1)
        n_x = x.shape[1]
        if n_el < 1:
            return ElementPoints(
                np.zeros((0, 2)), np.zeros((0, 2, n_x)), np.zeros((0, 2)), np.zeros(0, dtype=bool)
            )
        ts = np.asarray(self.t_stages, dtype=float).reshape(n_el, -1)
        xs = np.asarray(self.x_stages, dtype=float).reshape(n_el, ts.shape[1], n_x)
        h = np.diff(t)
        collapsed = h <= COLLAPSED_RELATIVE * float(np.max(h, initial=0.0))
        times = np.concatenate([t[:-1, None], t[1:, None], ts], axis=1)
        values = np.concatenate([x[:-1, None], x[1:, None], xs], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = (times - t[:-1, None]) / h[:, None]
        tau[:, 0], tau[:, 1] = 0.0, 1.0
        # The nodes kept: from the longest element (the same pattern in all; the
        # rounding of its stage times is the least).
        ref = tau[int(np.argmax(h))]
        _, first = np.unique(np.round(ref, 10), return_index=True)
        order = first[np.argsort(ref[first])]
        return ElementPoints(times[:, order], values[:, order], tau[:, order], collapsed)

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """The state at the times ``t``: the dense output of the discrete solution.

        Within an element: with a collocation tableau (`dense_is_polynomial`)
        the polynomial through its computed points (`element_points`: the
        boundaries and the stage points lie on the element's collocation
        polynomial of degree ``n_s``, the method's own continuous solution,
        whose error is of order ``h^(n_s + 1)`` between the points);
        otherwise (Lobatto IIIC, RK4, a result without a tableau) straight
        lines between them. An element of about zero length
        (`COLLAPSED_RELATIVE`) is the line between its boundaries. At an
        element boundary or a stage point (its stored time) the value is the
        stored state, bit for bit; a boundary time gives the boundary state
        from either side.

        Parameters
        ----------
        t : float or array_like
            Times in ``[t[0], t[-1]]`` (the result's horizon).

        Returns
        -------
        ndarray
            Shape (n_x,) for a scalar ``t``, else ``(*t.shape, n_x)``.

        Raises
        ------
        ValueError
            ``t`` is not finite or outside the horizon.
        """
        q = np.asarray(t, dtype=float)
        grid = np.asarray(self.t, dtype=float)
        lo, hi = float(grid[0]), float(grid[-1])
        bad = ~np.isfinite(q) | (q < lo) | (q > hi)
        if np.any(bad):
            first = float(q.ravel()[np.flatnonzero(bad.ravel())[0]])
            raise ValueError(
                f"t: expected times in the horizon [{lo:.17g}, {hi:.17g}] of the result, "
                f"got {first!r}"
            )
        flat = q.ravel()
        n_x = np.asarray(self.x).reshape(len(grid), -1).shape[1]
        if len(grid) < 2:
            out = np.broadcast_to(np.asarray(self.x, dtype=float).reshape(1, n_x), (flat.size, n_x))
            return out.reshape(*q.shape, n_x).copy()
        pts = self.element_points()
        n_el = len(grid) - 1
        elem = np.clip(np.searchsorted(grid, flat, side="right") - 1, 0, n_el - 1)
        h = np.diff(grid)[elem]
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(h > 0, (flat - grid[elem]) / h, 0.0)
        nodes, values = pts.tau[elem], pts.x[elem]  # (m_q, m), (m_q, m, n_x)
        if self.dense_is_polynomial:
            # Lagrange basis of each element's nodes at tau: exactly 1 and 0 at the nodes.
            eye = np.eye(nodes.shape[1], dtype=bool)[None]
            gaps = np.where(eye, 1.0, nodes[:, :, None] - nodes[:, None, :])  # (m_q, m, m)
            basis = np.where(eye, 1.0, (tau[:, None] - nodes)[:, None, :] / gaps).prod(axis=2)
            out = np.einsum("qm,qmx->qx", basis, values)
        else:
            # The segment between the nodes around tau (nodes ascend from 0).
            seg = np.minimum((tau[:, None] >= nodes[:, 1:]).sum(axis=1), nodes.shape[1] - 2)
            rows = np.arange(flat.size)
            a, b = nodes[rows, seg], nodes[rows, seg + 1]
            w = ((tau - a) / (b - a))[:, None]
            out = (1.0 - w) * values[rows, seg] + w * values[rows, seg + 1]
        gone = pts.collapsed[elem]
        if np.any(gone):
            w = tau[gone, None]
            out[gone] = (1.0 - w) * values[gone, 0] + w * values[gone, -1]
        # The stored values at the stored times, bit for bit.
        hit = flat[:, None] == pts.t[elem]
        on = hit.any(axis=1)
        out[on] = values[on, hit[on].argmax(axis=1)]
        return out.reshape(*q.shape, n_x)

    def events(self, model: FilippovModel | None = None) -> list[SwitchEvent]:
        """The switches (``switch_times``), with what changed at each.

        At each switch the active regions of the elements on either side
        (the nearest that have not collapsed, as in `switch_times_of`) are
        compared: switching function ``c_j`` changed where the signs
        ``S_ij`` of its subsystem's active regions differ (see
        `SurfaceChange`). Without the ``model`` only the times are known.

        Raises
        ------
        ValueError
            The model has another number of Filippov weights than the result.
        """
        times = np.asarray(self.switch_times, dtype=float).ravel()
        if times.size == 0:
            return []
        t = np.asarray(self.t, dtype=float)
        theta = np.asarray(self.theta, dtype=float)
        if model is None or theta.size == 0:
            return [SwitchEvent(float(ts), ()) for ts in times]
        if theta.shape[2] != model.n_theta:
            raise ValueError(
                f"model: has {model.n_theta} Filippov weights, the result {theta.shape[2]}"
            )
        blocks, col, fun = [], 0, 0
        for sub in model.subsystems:
            blocks.append((col, fun, np.asarray(sub.S)))
            col, fun = col + sub.n_f, fun + sub.n_c
        sets = active_sets(theta)
        h = np.diff(t)
        kept = [n for n in range(len(sets)) if h[n] > COLLAPSED_RELATIVE * float(np.max(h))]
        events = []
        for a, b in zip(kept, kept[1:], strict=False):
            if sets[a] == sets[b] or not np.any(np.isclose(times, t[b], rtol=0, atol=1e-12)):
                continue
            changes = []
            for col, fun, S in blocks:
                rows = range(col, col + S.shape[0])
                for j in range(S.shape[1]):
                    before = {int(S[i - col, j]) for i in rows if i in sets[a]}
                    after = {int(S[i - col, j]) for i in rows if i in sets[b]}
                    if before != after:
                        changes.append(SurfaceChange(fun + j, _change_kind(before, after)))
            events.append(SwitchEvent(float(t[b]), tuple(changes)))
        return events


_NONFINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def _encode_float(v: float) -> float | str:
    """A float for strict JSON; non-finite ones as the strings ``"inf"``, ``"-inf"``, ``"nan"``."""
    v = float(v)
    if math.isfinite(v):
        return v
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def _plain(v: Any) -> Any:
    """A record field as a JSON value (NumPy scalars as Python ones, a `Status` as its value)."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, Status):
        v = v.value
    return _encode_float(v) if isinstance(v, float) else v


def _decode_float(v: Any, name: str) -> float:
    if isinstance(v, str):
        if v not in _NONFINITE:
            raise ValueError(f"{name}: expected a number, 'inf', '-inf' or 'nan', got {v!r}")
        return _NONFINITE[v]
    if not is_number(v):
        raise ValueError(f"{name}: expected a number, got {v!r}")
    return float(v)


def _encode_array(a: np.ndarray) -> list:
    a = np.asarray(a, dtype=float)
    if np.all(np.isfinite(a)):
        return a.tolist()
    return np.vectorize(_encode_float, otypes=[object])(a).tolist()


def _decode_array(data: Any, shape: Any, name: str) -> np.ndarray:
    flat: list[float] = []

    def walk(v: Any) -> None:
        if isinstance(v, list):
            for item in v:
                walk(item)
        else:
            flat.append(_decode_float(v, name))

    walk(data)
    try:
        return np.array(flat, dtype=float).reshape(tuple(int(n) for n in shape))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: {len(flat)} values do not fit shape {shape!r}") from err


def _encode_nested(value: Any, name: str, apart: dict[str, np.ndarray] | None) -> Any:
    """A dataclass of arrays and scalars (or None) as a JSON value; with ``apart``,
    its arrays are put there (as ``"{name}.{field}"``) and only their names kept."""
    if value is None:
        return None
    out: dict[str, Any] = {}
    shapes: dict[str, list[int]] = {}
    for f in fields(value):
        v = getattr(value, f.name)
        if isinstance(v, np.ndarray):
            shapes[f.name] = list(v.shape)
            if apart is None:
                out[f.name] = _encode_array(v)
            else:
                apart[f"{name}.{f.name}"] = v
        elif isinstance(v, tuple):
            out[f.name] = [_plain(item) for item in v]
        else:
            out[f.name] = _plain(v)
    out["shapes"] = shapes
    return out


def _decode_nested(record: type, data: Any, name: str, arrays: dict[str, np.ndarray]) -> Any:
    """What `_encode_nested` gave ``data`` for (arrays from ``arrays`` if saved apart)."""
    if data is None:
        return None
    if not isinstance(data, dict) or not isinstance(data.get("shapes"), dict):
        raise ValueError(f"{name}: expected a dict of {record.__name__} fields with 'shapes'")
    values: dict[str, Any] = {}
    for f in fields(record):
        key = f"{name}.{f.name}"
        if f.name in data["shapes"]:
            if key in arrays:
                values[f.name] = arrays[key]
            elif f.name in data:
                values[f.name] = _decode_array(data[f.name], data["shapes"][f.name], key)
            else:
                raise ValueError(f"{name}: missing array {f.name!r}")
        elif f.name not in data:
            raise ValueError(f"{name}: missing field {f.name!r}")
        elif isinstance(data[f.name], list):
            values[f.name] = tuple(int(i) for i in data[f.name])
        else:
            values[f.name] = _decode_float(data[f.name], key)
    return record(**values)


_R = TypeVar("_R", bound="_Saved")


class _Saved:
    """Saving and loading of a frozen result dataclass.

    Subclasses name their array fields (``_ARRAYS``), their fields of
    records (tuples of dataclasses, ``_RECORDS``) and of floats
    (``_FLOATS``); other fields are JSON values as they are.
    """

    _ARRAYS: ClassVar[tuple[str, ...]] = ()
    _FLOATS: ClassVar[tuple[str, ...]] = ()
    _RECORDS: ClassVar[dict[str, type]] = {}
    #: Fields holding a dataclass of arrays and scalars, or None (`Sensitivities`):
    #: in ``.npz`` files its arrays are stored as they are, as ``"{field}.{name}"``.
    _NESTED: ClassVar[dict[str, type]] = {}

    def _encode(self, name: str, value: Any) -> Any:
        if name == "tableau":
            if value is None:
                return None
            arrays = {k: np.asarray(getattr(value, k)).tolist() for k in ("A", "b", "c")}
            return {"name": value.name, "order": value.order, **arrays}
        if name in self._RECORDS:
            return [{k: _plain(v) for k, v in asdict(r).items()} for r in value]
        if name in self._FLOATS:
            return _encode_float(value)
        return _plain(value)

    @classmethod
    def _decode(cls, name: str, value: Any) -> Any:
        if name == "tableau":
            try:
                return None if value is None else ButcherTableau(**value)
            except (TypeError, ValueError) as err:
                raise ValueError("tableau: expected name, order, A, b and c") from err
        if name in cls._RECORDS:
            record = cls._RECORDS[name]
            floats = {f.name for f in fields(record) if f.type in ("float", float)}
            try:
                return tuple(
                    record(
                        **{
                            k: _decode_float(v, f"{name}[{i}].{k}") if k in floats else v
                            for k, v in entry.items()
                        }
                    )
                    for i, entry in enumerate(value)
                )
            except (AttributeError, TypeError) as err:
                raise ValueError(f"{name}: expected a list of {record.__name__} fields") from err
        if name in cls._FLOATS:
            return _decode_float(value, name)
        return value

    def _meta(self, apart: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
        """The fields that are not arrays, encoded; the arrays of nested fields go to
        ``apart`` when given (``.npz``), else into the dict (JSON)."""
        out: dict[str, Any] = {"format": f"fesd.{type(self).__name__}", "version": FORMAT_VERSION}
        for f in fields(self):  # type: ignore[arg-type]
            if f.name in self._NESTED:
                out[f.name] = _encode_nested(getattr(self, f.name), f.name, apart)
            elif f.name not in self._ARRAYS:
                out[f.name] = self._encode(f.name, getattr(self, f.name))
        return out

    @classmethod
    def _check_format(cls, meta: Any) -> None:
        if not isinstance(meta, dict):
            raise ValueError(f"data: expected a dict, got {type(meta).__name__}")
        expected = f"fesd.{cls.__name__}"
        if meta.get("format") != expected:
            raise ValueError(f"data: expected format {expected!r}, got {meta.get('format')!r}")
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(
                f"data: expected version {FORMAT_VERSION}, got {meta.get('version')!r}"
            )

    @classmethod
    def _from_parts(cls: type[_R], meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> _R:
        # A field with a default may be absent: saved before the field existed.
        all_fields = fields(cls)  # type: ignore[arg-type]
        optional = {f.name for f in all_fields if f.default is not MISSING}
        present = set(meta) | set(arrays)
        names = [f.name for f in all_fields if f.name in present or f.name not in optional]
        missing = [n for n in names if n not in meta and n not in arrays]
        if missing:
            raise ValueError(f"data: missing fields {missing}")
        values = {}
        for n in names:
            if n in cls._NESTED:
                values[n] = _decode_nested(cls._NESTED[n], meta[n], n, arrays)
            else:
                values[n] = arrays[n] if n in arrays else cls._decode(n, meta[n])
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """All fields as a JSON-serialisable dict (strict JSON: ``allow_nan=False`` works).

        Arrays become nested lists (their shapes are kept under ``"shapes"``),
        non-finite floats the strings ``"inf"``, ``"-inf"``, ``"nan"``;
        ``"format"`` and ``"version"`` say what it holds.
        """
        out = self._meta()
        for name in self._ARRAYS:
            out[name] = _encode_array(getattr(self, name))
        out["shapes"] = {name: list(np.shape(getattr(self, name))) for name in self._ARRAYS}
        return out

    @classmethod
    def from_dict(cls: type[_R], data: dict[str, Any]) -> _R:
        """The result `to_dict` gave ``data`` for (also after a JSON round trip)."""
        cls._check_format(data)
        shapes = data.get("shapes")
        if not isinstance(shapes, dict):
            raise ValueError("data: expected a dict of array shapes under 'shapes'")
        arrays = {}
        for name in cls._ARRAYS:
            if name not in data or name not in shapes:
                raise ValueError(f"data: missing array {name!r}")
            arrays[name] = _decode_array(data[name], shapes[name], name)
        return cls._from_parts(data, arrays)

    def to_npz(self, path: str | Path) -> None:
        """Save to a NumPy ``.npz`` file: the arrays as they are, the rest as JSON text.

        Loading needs no pickle (`from_npz` uses ``allow_pickle=False``).
        """
        import json  # json and pathlib on first use: `import fesd` stays fast

        arrays = {name: np.asarray(getattr(self, name), dtype=float) for name in self._ARRAYS}
        apart: dict[str, np.ndarray] = {}
        meta = np.array(json.dumps(self._meta(apart), allow_nan=False))
        arrays.update(apart)
        with open(path, "wb") as fh:  # a file object: savez would append ".npz" to a name
            # NumPy's stub types **kwds against the keyword allow_pickle (a bool).
            np.savez(fh, meta=meta, **arrays)  # type: ignore[arg-type]

    @classmethod
    def from_npz(cls: type[_R], path: str | Path) -> _R:
        """Load what `to_npz` saved."""
        import json

        with np.load(path, allow_pickle=False) as data:
            if "meta" not in data.files:
                raise ValueError(f"{path}: not a saved fesd result (no 'meta' entry)")
            meta = json.loads(str(data["meta"]))
            try:
                cls._check_format(meta)
            except ValueError as err:
                raise ValueError(f"{path}: {err}") from err
            missing = [name for name in cls._ARRAYS if name not in data.files]
            if missing:
                raise ValueError(f"{path}: missing arrays {missing}")
            arrays = {name: data[name] for name in data.files if name != "meta"}
        return cls._from_parts(meta, arrays)

    def save(self, path: str | Path) -> None:
        """Save to ``path``; the format follows its suffix: ``.npz`` or ``.json``."""
        import json
        from pathlib import Path

        path = Path(path)
        suffix = _save_format(path)
        if suffix == ".npz":
            self.to_npz(path)
        else:
            path.write_text(json.dumps(self.to_dict(), allow_nan=False))

    @classmethod
    def load(cls: type[_R], path: str | Path) -> _R:
        """Load what `save` wrote (format by suffix: ``.npz`` or ``.json``)."""
        import json
        from pathlib import Path

        path = Path(path)
        if _save_format(path) == ".npz":
            return cls.from_npz(path)
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except ValueError as err:  # also json.JSONDecodeError
            raise ValueError(f"{path}: {err}") from err


#: Array fields on the solution grid that `SimResult` and `OcpResult` share.
_GRID_ARRAYS = ("t", "x", "h", "t_stages", "x_stages", "theta")


def _save_format(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SAVE_FORMATS:
        raise ValueError(
            f"path: expected a file name ending in {' or '.join(SAVE_FORMATS)}, got '{path}'"
        )
    return suffix


@dataclass(frozen=True)
class Sensitivities:
    """Derivatives of a simulation's discrete trajectory (`fesd.simulate`, ``sensitivities=True``).

    Exact derivatives of the discrete map (FESD or standard time stepping)
    with respect to the initial state ``x0`` and the model parameters ``p``,
    from the implicit function theorem on every step's branch system (see
    `fesd.simulation.sensitivity`).

    Attributes
    ----------
    dx_dx0, dx_dp : ndarray, shape (n_el + 1, n_x, n_x) and (n_el + 1, n_x, n_p)
        Of the states at the element boundaries (`SimResult.x`).
    dx_stages_dx0, dx_stages_dp : ndarray, shape (n_el, n_s, n_x, n_x | n_p)
        Of the stage states (`SimResult.x_stages`).
    dh_dx0, dh_dp : ndarray, shape (n_el, n_x | n_p)
        Of the element lengths (zero for standard time stepping).
    residual : float
        Largest relative residual of the linearised step systems; about
        rounding where the discrete map is differentiable, larger at a
        nonsmooth point (a state on a switching surface, a switch exactly on
        a step boundary), where the values are a least-squares compromise.
    rank_deficient_steps : tuple of int
        Steps whose solution was not locally unique (minimum-norm derivative).
    """

    dx_dx0: np.ndarray
    dx_dp: np.ndarray
    dx_stages_dx0: np.ndarray
    dx_stages_dp: np.ndarray
    dh_dx0: np.ndarray
    dh_dp: np.ndarray
    residual: float
    rank_deficient_steps: tuple[int, ...]

    @property
    def dt_dx0(self) -> np.ndarray:
        """Of the element boundary times (`SimResult.t`), shape (n_el + 1, n_x)."""
        return np.vstack([np.zeros((1, self.dh_dx0.shape[1])), np.cumsum(self.dh_dx0, axis=0)])

    @property
    def dt_dp(self) -> np.ndarray:
        """Of the element boundary times, shape (n_el + 1, n_p)."""
        return np.vstack([np.zeros((1, self.dh_dp.shape[1])), np.cumsum(self.dh_dp, axis=0)])


@dataclass(frozen=True)
class SimResult(Trajectory, Outcome, _Saved):
    """Result of `fesd.simulate`.

    Attributes
    ----------
    t : ndarray, shape (n_el + 1,)
        All element boundary times.
    x : ndarray, shape (n_el + 1, n_x)
        States at ``t``.
    h : ndarray, shape (n_el,)
        Element lengths.
    t_stages : ndarray, shape (n_el, n_s)
        Times of the RK stage points.
    x_stages : ndarray, shape (n_el, n_s, n_x)
        States at the stage points.
    theta, lam : ndarray, shape (n_el, n_s, n_theta)
        Filippov weights of the model's regions and Stewart multipliers at
        the stage points (with the Heaviside reformulation the weights are
        the products of the steps, and ``lam``, ``mu`` are zero).
    mu : ndarray, shape (n_el, n_s, n_subsystems)
    active : list of frozenset
        Active regions of each element.
    switch_times : ndarray
        Times where the active set changes (element boundaries).
    status : Status
        ``"solved"``, or the status of the step that failed (``message`` says
        which step and why); see `fesd.status`.
    step_stats : tuple of StepStats
    build_time, solve_time : float
        Seconds spent building the step problem once and stepping.
    dx_dx0, dx_dp : ndarray, shape (n_x, n_x) and (n_x, n_p), or None
        ``dx(T)/dx0`` and ``dx(T)/dp`` of the discrete map; only with
        ``simulate(..., sensitivities=True)``.
    sensitivities : Sensitivities or None
        The same for every element boundary, stage and step size.
    tableau : ButcherTableau or None
        The Runge--Kutta method of the steps (for `evaluate`: whether the
        stage values lie on a collocation polynomial); None in a result
        saved before results kept it.

    ``evaluate(t)`` gives the state at any time of the horizon (dense
    output), ``events(model)`` the switches with what changed at each (see
    `Trajectory`).

    ``save(path)`` / ``SimResult.load(path)`` (``.npz`` or ``.json``),
    ``to_dict()`` / ``SimResult.from_dict(d)``, ``to_npz`` / ``from_npz``.
    """

    _ARRAYS: ClassVar[tuple[str, ...]] = (*_GRID_ARRAYS, "lam", "mu", "switch_times")
    _FLOATS: ClassVar[tuple[str, ...]] = ("build_time", "solve_time")
    _RECORDS: ClassVar[dict[str, type]] = {"step_stats": StepStats}
    _NESTED: ClassVar[dict[str, type]] = {"sensitivities": Sensitivities}

    t: np.ndarray
    x: np.ndarray
    h: np.ndarray
    t_stages: np.ndarray
    x_stages: np.ndarray
    theta: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    active: list
    switch_times: np.ndarray
    status: Status
    message: str
    step_stats: tuple[StepStats, ...]
    build_time: float
    solve_time: float
    sensitivities: Sensitivities | None = None
    tableau: ButcherTableau | None = None

    @property
    def dx_dx0(self) -> np.ndarray | None:
        return None if self.sensitivities is None else self.sensitivities.dx_dx0[-1]

    @property
    def dx_dp(self) -> np.ndarray | None:
        return None if self.sensitivities is None else self.sensitivities.dx_dp[-1]

    @property
    def x_final(self) -> np.ndarray:
        return self.x[-1]

    @property
    def nlp_solves(self) -> int:
        return sum(s.nlp_solves for s in self.step_stats)

    @property
    def ipopt_iterations(self) -> int:
        return sum(s.ipopt_iterations for s in self.step_stats)

    def _encode(self, name: str, value: Any) -> Any:
        if name == "active":
            return [sorted(int(i) for i in regions) for regions in value]
        return super()._encode(name, value)

    @classmethod
    def _decode(cls, name: str, value: Any) -> Any:
        if name == "active":
            # One set per distinct pattern, shared as `active_sets` shares them.
            distinct: dict[tuple[int, ...], frozenset[int]] = {}
            return [
                distinct.setdefault(key, frozenset(key))
                for key in (tuple(int(i) for i in regions) for regions in value)
            ]
        if name == "step_stats" and isinstance(value, list):
            value = [_step_status(e) for e in value]
        return super()._decode(name, value)

    def summary(self) -> str:
        """A short table of the run: status, steps, elements, final state, switch times,
        NLP solves and times.

        Returns
        -------
        str
            One ``label  value`` row per line; nothing is printed
            (``print(result.summary())`` shows it).
        """
        n = len(self.step_stats)
        counts = {m: sum(s.method == m for s in self.step_stats) for m in _METHODS}
        lines = [
            f"status          {self.status}: {self.message}",
            f"steps           {n} ({counts['predicted']} predicted, "
            f"{counts['predicted_switch']} switch predicted, {counts['homotopy']} homotopy)",
            f"elements        {len(self.h)}",
            f"t_final         {self.t[-1]:.12g}",
            "x_final         " + np.array2string(self.x[-1], precision=12, separator=", "),
            "switch times    " + np.array2string(self.switch_times, precision=12, separator=", "),
            f"NLP solves      {self.nlp_solves} ({self.nlp_solves / max(n, 1):.2f} per step)",
            f"IPOPT iters     {self.ipopt_iterations}",
            f"build time      {1e3 * self.build_time:.1f} ms",
            f"solve time      {1e3 * self.solve_time:.1f} ms "
            f"({1e3 * self.solve_time / max(n, 1):.2f} ms per step)",
        ]
        return "\n".join(lines)


@dataclass(frozen=True)
class OcpResult(Trajectory, Outcome, _Saved):
    """Result of `fesd.Ocp.solve`.

    Attributes
    ----------
    t, x, h : element boundary times (n_el + 1,), states (n_el + 1, n_x), lengths (n_el,)
    t_stages, x_stages : stage times (n_el, n_s) and states (n_el, n_s, n_x)
    theta : ndarray, shape (n_el, n_s, n_theta)
        Filippov weights at the stage points.
    u : ndarray, shape (N, n_u)
        Optimal control of each control interval.
    t_controls : ndarray, shape (N + 1,)
        Control interval boundaries.
    t_final : float
    cost : float
        The objective as written (without step-equilibration penalties).
    comp_residual, constraint_violation : float
        Of the exact discretised problem at the returned point.
    switch_times : ndarray
        Element boundaries where the active set changes.
    status : Status
        ``"solved"``, or how the MPCC solve failed (``"failed"``,
        ``"not_converged"``, ``"time_limit"``); ``message`` says more; see
        `fesd.status`.
    nlp_stats : tuple of NlpSolveStats
        Every NLP of the homotopy.
    polished : bool
        Whether the branch NLP (exact complementarity) gave the final point.
    branch_solves : int
        Branch NLP attempts (each one call of a branch NLP, up to three
        IPOPT solves when step equilibration adds boundaries).
    branch_stats : tuple of NlpSolveStats
        Every IPOPT solve of those attempts (``sigma`` is NaN: no relaxation).
    build_time, solve_time : float
        Seconds.
    w : ndarray
        The full primal solution.
    tableau : ButcherTableau, optional
        The Runge--Kutta method of the discretisation (for plots: whether the
        stage values lie on a collocation polynomial).

    ``save(path)`` / ``OcpResult.load(path)`` (``.npz`` or ``.json``),
    ``to_dict()`` / ``OcpResult.from_dict(d)``, ``to_npz`` / ``from_npz``.
    ``value(expr)`` evaluates an expression of the problem's ``x``, ``u``,
    ``p`` (and ``T``) on the solution (a result of `fesd.Ocp.solve` in this
    session: a loaded one has no symbols). ``evaluate(t)`` gives the state
    at any time of the horizon (dense output), ``events(model)`` the
    switches with what changed at each (see `Trajectory`).
    """

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        *_GRID_ARRAYS,
        "u",
        "t_controls",
        "switch_times",
        "w",
    )
    _FLOATS: ClassVar[tuple[str, ...]] = (
        "t_final",
        "cost",
        "comp_residual",
        "constraint_violation",
        "build_time",
        "solve_time",
    )
    _RECORDS: ClassVar[dict[str, type]] = {
        "nlp_stats": NlpSolveStats,
        "branch_stats": NlpSolveStats,
    }

    t: np.ndarray
    x: np.ndarray
    h: np.ndarray
    t_stages: np.ndarray
    x_stages: np.ndarray
    theta: np.ndarray
    u: np.ndarray
    t_controls: np.ndarray
    t_final: float
    cost: float
    comp_residual: float
    constraint_violation: float
    switch_times: np.ndarray
    status: Status
    message: str
    nlp_stats: tuple
    polished: bool
    branch_solves: int
    build_time: float
    solve_time: float
    w: np.ndarray
    tableau: ButcherTableau | None = None
    branch_stats: tuple = ()

    @property
    def x0(self) -> np.ndarray:
        return self.x[0]

    def bind(self, x: ca.SX, u: ca.SX, p: ca.SX, T: ca.SX, p_values: np.ndarray) -> OcpResult:
        """Attach the problem's symbols and parameter values (for `value`); returns self.

        Not a field: neither saved nor compared, and dropped when pickled.
        """
        object.__setattr__(self, "_symbols", (x, u, p, T, np.asarray(p_values, dtype=float)))
        return self

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "_symbols"}

    def value(self, expr: ca.SX | float) -> np.ndarray:
        """``expr``, an expression of ``x``, ``u``, ``p`` and ``T``, on the solution grid.

        Evaluated at every element boundary ``t`` (``n_el + 1`` points) with the
        state there and the control of the interval that starts at the point
        (at the final time: of the last interval).

        Returns
        -------
        ndarray, shape (n_el + 1,) for a scalar ``expr``, else (n_el + 1, len(expr))
        """
        symbols = self.__dict__.get("_symbols")
        if symbols is None:
            raise ValueError(
                "expr: this result has no problem symbols (loaded, or not from Ocp.solve); "
                "evaluate on the arrays x, u instead"
            )
        x, u, p, T, p_values = symbols
        if isinstance(expr, (int, float)) and not isinstance(expr, bool):
            expr = ca.SX(expr)
        if not isinstance(expr, ca.SX):
            raise ValueError(f"expr: expected a CasADi SX expression, got {type(expr).__name__}")
        known = {k for a in (x, u, p, T) for k in symbol_ids(a)}
        check_symbols("expr", expr, known, "x, u, p or T")
        n_pts = self.x.shape[0]
        n_el, n_int = n_pts - 1, self.u.shape[0]
        # The interval of each point: the one its element belongs to.
        interval = np.minimum(np.arange(n_pts) // max(n_el // n_int, 1), n_int - 1)
        inputs = [x, u, p]
        values = [self.x.T, self.u[interval].T, np.tile(p_values[:, None], (1, n_pts))]
        if T.is_symbolic():  # a fixed final time is a constant in the expressions
            inputs.append(T)
            values.append(np.full((1, n_pts), self.t_final))
        out = ca.Function("value", inputs, [ca.vec(expr)]).map(n_pts)(*values)
        arr = np.asarray(out, dtype=float).T
        return arr[:, 0] if expr.numel() == 1 else arr

    @property
    def x_final(self) -> np.ndarray:
        return self.x[-1]

    @property
    def nlp_solves(self) -> int:
        return len(self.nlp_stats)

    def summary(self) -> str:
        """A short table of the result: status, cost, final time, initial and final state,
        complementarity, violation, switch times, NLP solves and times.

        Returns
        -------
        str
            One ``label  value`` row per line; nothing is printed
            (``print(result.summary())`` shows it).
        """
        lines = [
            f"status          {self.status}: {self.message}",
            f"cost            {self.cost:.12g}",
            f"t_final         {self.t_final:.12g}",
            "x(0)            " + np.array2string(self.x[0], precision=10, separator=", "),
            "x(T)            " + np.array2string(self.x[-1], precision=10, separator=", "),
            f"complementarity {self.comp_residual:.2e}",
            f"violation       {self.constraint_violation:.2e}",
            "switch times    " + np.array2string(self.switch_times, precision=8, separator=", "),
            f"NLP solves      {self.nlp_solves} homotopy, {self.branch_solves} branch "
            f"({'used' if self.polished else 'not used'})",
            f"build / solve   {1e3 * self.build_time:.1f} ms / {1e3 * self.solve_time:.1f} ms",
        ]
        return "\n".join(lines)
