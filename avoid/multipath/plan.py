"""A 2-D floor plan for around-the-corner localisation (Thai et al. 2019, section II, Fig. 2).

A :class:`Plan` holds the walls (finite segments of vertical walls, as in
:mod:`avoid.multipath.images`), the radar pose, the area of interest and its grid, and the
propagation settings of the ray tracer (:mod:`avoid.multipath.raytrace`). It is validated when
it is made, so every :class:`Plan` that exists is usable.

Frame and units
---------------
SI units: metres; angles in radians inside the code, degrees in the file. The plan frame is the
floor-plan frame of :mod:`avoid.multipath.images`: x, y horizontal, azimuth measured from +x
toward +y (``atan2(dy, dx)``); with x forward and y right seen from above (z down) this is the
clockwise-positive azimuth of DESIGN.md.

The grid covers ``[x_min, x_max] x [y_min, y_max]`` with square cells of side ``step_m``; cell
``c = iy * nx + ix`` has its centre at ``(x_min + (ix + 0.5) step, y_min + (iy + 0.5) step)``,
so a per-cell array of length ``nx * ny`` reshapes to a map ``[ny, nx]`` (row = y).

File format (``plan.toml``)
---------------------------
Every key is typed; unknown keys and sections are rejected; integers are accepted where a float
is expected, booleans never. Sections and keys (defaults in brackets)::

    name = "t-junction"                 # free text [""]

    [radar]
    position_m = [6.8, 0.0]             # radar x, y [m] (required)
    yaw_deg = 90.0                      # boresight, from +x toward +y [0]
    fov_deg = 360.0                     # full azimuth field of view kept around the
                                        # boresight, (0, 360] [360 = no beam limit]

    [area]                              # the area of interest (required)
    min_m = [10.0, 10.0]                # x_min, y_min [m]
    max_m = [20.0, 20.0]                # x_max, y_max [m]; each extent a multiple of step_m
    step_m = 0.25                       # cell side [m] [0.25, the paper's section V]

    [propagation]
    reflection_loss_db = 3.0            # loss per wall reflection [dB] [3, section II]
    max_bounces = 2                     # reflections per leg, 0..4 [2]
    max_paths = 16                      # strongest round-trip paths kept per cell [16]

    [limits]
    memory_budget_mb = 256.0            # refuse a plan whose estimated state exceeds it [256]
    n_bins = 300                        # range bins N the bases are sized for [300]
    n_columns = 3                       # most paths per cell M(x, y), the bases' width [3]

    [detection]
    design_snr_db = 15.0                # SNR (eq. 21) of a target for which M(x, y) is
                                        # chosen, per cell, by eqs. 18-19 [15, the paper's
                                        # Figs. 8-10]; see detect.design_path_count

    [[walls]]                           # one table per wall, any number
    start_m = [4.0, -2.0]
    end_m = [4.0, 10.0]
    name = "stem-left"                  # optional [""]

Validation (each failure raises :class:`PlanError` naming the offending key or wall):
zero-length walls; walls that intersect other than at a shared end point (a proper crossing,
an end point touching the inside of another wall, or collinear overlap; split such a wall at
the contact point); a radar within 1 mm of a wall (walls have no thickness, so *on* and
*inside* coincide); an empty or misaligned area; out-of-range settings; unknown keys; wrong
types; and a grid whose estimated memory (path table + ray-tracing workspace + MPF bases, see
:func:`estimate_bytes`) exceeds ``limits.memory_budget_mb``.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from avoid.errors import InputError
from avoid.multipath import sizes
from avoid.multipath.images import Wall

__all__ = [
    "PlanError",
    "Plan",
    "load_plan",
    "plan_from_dict",
    "plan_to_dict",
    "plan_to_toml",
    "estimate_bytes",
    "t_junction_plan",
]

RADAR_CLEARANCE_M = 1e-3  # a radar closer than this to a wall is "on" it
_TOL_M = 1e-6  # geometric tolerance of the wall checks [m]
MAX_BOUNCES_LIMIT = 4


class PlanError(InputError):
    """A floor plan that cannot be used: bad geometry, key, type, value or size."""


@dataclass(frozen=True)
class Plan:
    """A validated floor plan (see the module docstring for every field's meaning and unit).

    Attributes
    ----------
    walls : tuple of Wall
    radar_xy_m : tuple of float
        Radar position (x, y) [m].
    area_min_m, area_max_m : tuple of float
        Corners (x_min, y_min) and (x_max, y_max) of the area of interest [m].
    step_m : float
        Cell side [m].
    radar_yaw_rad : float
        Boresight azimuth [rad], from +x toward +y.
    fov_rad : float
        Full azimuth field of view around the boresight [rad]; ``2 pi`` keeps every direction.
    reflection_loss_db : float
        Amplitude loss per wall reflection [dB] (applied as ``10 ** (-dB / 20)``).
    max_bounces : int
        Wall reflections per leg (radar -> target, target -> radar).
    max_paths : int
        Round-trip paths kept per cell in the path table, strongest first.
    memory_budget_mb : float
        Refuse plans whose estimated state (:func:`estimate_bytes`) exceeds this [MB = 1e6 B].
    n_bins, n_columns : int
        Range bins N and the most paths per cell M(x, y) (the bases' width) the estimate is
        sized for; each cell's M(x, y) <= n_columns is chosen by eqs. 18-19.
    design_snr_db : float
        SNR of a target (eq. 21) for which M(x, y) is chosen [dB].
    name : str
    """

    walls: tuple[Wall, ...]
    radar_xy_m: tuple[float, float]
    area_min_m: tuple[float, float]
    area_max_m: tuple[float, float]
    step_m: float = 0.25
    radar_yaw_rad: float = 0.0
    fov_rad: float = 2.0 * math.pi
    reflection_loss_db: float = 3.0
    max_bounces: int = 2
    max_paths: int = 16
    memory_budget_mb: float = 256.0
    n_bins: int = 300
    n_columns: int = 3
    design_snr_db: float = 15.0
    name: str = ""

    def __post_init__(self) -> None:
        def pair(name):
            v = getattr(self, name)
            try:
                x, y = (float(c) for c in v)
            except (TypeError, ValueError):
                raise PlanError(f"{name} must be a pair of numbers (x, y), got {v!r}") from None
            object.__setattr__(self, name, (x, y))

        for name in ("radar_xy_m", "area_min_m", "area_max_m"):
            pair(name)
        object.__setattr__(self, "walls", tuple(self.walls))
        _validate(self)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (ny, nx): per-cell arrays reshape to ``[ny, nx]``."""
        return _grid_shape(self.area_min_m, self.area_max_m, self.step_m)

    @property
    def n_cells(self) -> int:
        ny, nx = self.shape
        return ny * nx

    def cell_centres_m(self) -> np.ndarray:
        """Cell centres, float[ny * nx, 2] [m], cell ``iy * nx + ix``."""
        ny, nx = self.shape
        xs = self.area_min_m[0] + (np.arange(nx) + 0.5) * self.step_m
        ys = self.area_min_m[1] + (np.arange(ny) + 0.5) * self.step_m
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def cell_of(self, xy_m) -> int:
        """Index of the cell containing the point ``xy_m`` [m]; PlanError outside the area."""
        x, y = (float(v) for v in xy_m)
        ny, nx = self.shape
        ix = int(math.floor((x - self.area_min_m[0]) / self.step_m))
        iy = int(math.floor((y - self.area_min_m[1]) / self.step_m))
        if not (0 <= ix < nx and 0 <= iy < ny):
            raise PlanError(f"point ({x}, {y}) is outside the area of interest")
        return iy * nx + ix

    def wall_array(self) -> np.ndarray:
        """The walls as float[W, 2, 2] segments [m]."""
        if not self.walls:
            return np.zeros((0, 2, 2))
        return np.array([[w.start_m, w.end_m] for w in self.walls], dtype=float)


def _grid_shape(lo, hi, step) -> tuple[int, int]:
    n = [int(round((hi[k] - lo[k]) / step)) for k in (0, 1)]
    return n[1], n[0]


# ----------------------------------------------------------------------------- validation


def _cross(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _point_segment_distance(p, a, b) -> float:
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    d = b - a
    t = np.clip((p - a) @ d / (d @ d), 0.0, 1.0)
    return float(np.hypot(*(a + t * d - p)))


def _wall_contact(w1: Wall, w2: Wall) -> str | None:
    """Why two walls may not coexist (crossing, T-contact, overlap), or None when they may."""
    p, p2 = np.asarray(w1.start_m, float), np.asarray(w1.end_m, float)
    q, q2 = np.asarray(w2.start_m, float), np.asarray(w2.end_m, float)
    r, s = p2 - p, q2 - q
    lr, ls = np.hypot(*r), np.hypot(*s)
    denom = _cross(r, s)
    qp = q - p
    ends1, ends2 = (p, p2), (q, q2)
    if abs(denom) <= 1e-12 * lr * ls:  # parallel
        if abs(_cross(qp, r)) / lr > _TOL_M:
            return None  # parallel, distinct lines
        u0, u1 = sorted(((q - p) @ r / lr**2, (q2 - p) @ r / lr**2))
        overlap = (min(1.0, u1) - max(0.0, u0)) * lr
        if overlap > _TOL_M:
            return f"overlap along {overlap:.6g} m (collinear)"
        return None  # collinear, at most touching at an end point
    t = _cross(qp, s) / denom
    u = _cross(qp, r) / denom
    tt, tu = _TOL_M / lr, _TOL_M / ls
    if not (-tt <= t <= 1 + tt and -tu <= u <= 1 + tu):
        return None
    x = p + t * r
    at_end1 = any(np.hypot(*(x - e)) <= _TOL_M for e in ends1)
    at_end2 = any(np.hypot(*(x - e)) <= _TOL_M for e in ends2)
    where = f"({x[0]:.6g}, {x[1]:.6g})"
    if at_end1 and at_end2:
        return None
    if at_end1 or at_end2:
        return (
            f"touch at {where}, an end point of one but inside the other "
            f"(split the wall there so that they share an end point)"
        )
    return f"cross at {where}"


def _wall_label(i: int, w: Wall) -> str:
    return f"walls[{i}]" + (f" {w.name!r}" if w.name else "")


def _validate(plan: Plan) -> None:
    def finite(name: str, *vals: float) -> None:
        if not all(math.isfinite(v) for v in vals):
            raise PlanError(f"{name} must be finite, got {vals if len(vals) > 1 else vals[0]}")

    finite("radar position_m", *plan.radar_xy_m)
    finite("area min_m", *plan.area_min_m)
    finite("area max_m", *plan.area_max_m)
    finite("area step_m", plan.step_m)
    finite("radar yaw", plan.radar_yaw_rad)
    if not plan.step_m > 0:
        raise PlanError(f"area step_m must be > 0, got {plan.step_m}")
    for k, axis in enumerate("xy"):
        lo, hi = plan.area_min_m[k], plan.area_max_m[k]
        if not hi > lo:
            raise PlanError(f"area: {axis} max ({hi}) must be greater than {axis} min ({lo})")
        n = (hi - lo) / plan.step_m
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise PlanError(
                f"area: the {axis} extent {hi - lo:g} m is not a multiple of "
                f"step_m = {plan.step_m:g} m"
            )
    if not 0.0 < plan.fov_rad <= 2.0 * math.pi + 1e-12:
        raise PlanError(f"radar fov_deg must be in (0, 360], got {math.degrees(plan.fov_rad):g}")
    if not (math.isfinite(plan.reflection_loss_db) and plan.reflection_loss_db >= 0):
        raise PlanError(
            f"propagation reflection_loss_db must be finite and >= 0, got {plan.reflection_loss_db}"
        )
    for key, lo, hi in (
        ("max_bounces", 0, MAX_BOUNCES_LIMIT),
        ("max_paths", 1, 4096),
        ("n_bins", 1, 1 << 20),
        ("n_columns", 1, 64),
    ):
        v = getattr(plan, key)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
            raise PlanError(f"{key} must be an integer in [{lo}, {hi}], got {v!r}")
    if isinstance(plan.design_snr_db, bool) or not (
        isinstance(plan.design_snr_db, (int, float)) and -50.0 <= plan.design_snr_db <= 100.0
    ):
        raise PlanError(
            f"detection design_snr_db must be a number in [-50, 100] dB, got {plan.design_snr_db!r}"
        )
    if not (math.isfinite(plan.memory_budget_mb) and plan.memory_budget_mb > 0):
        raise PlanError(f"limits memory_budget_mb must be > 0, got {plan.memory_budget_mb}")
    for i, w in enumerate(plan.walls):
        if not isinstance(w, Wall):
            raise PlanError(f"walls[{i}] must be a Wall, got {type(w).__name__}")
        finite(f"{_wall_label(i, w)} coordinates", *w.start_m, *w.end_m)
        if math.hypot(w.end_m[0] - w.start_m[0], w.end_m[1] - w.start_m[1]) <= _TOL_M:
            raise PlanError(f"{_wall_label(i, w)} has zero length (start = end = {w.start_m})")
    for i, wi in enumerate(plan.walls):
        for j in range(i + 1, len(plan.walls)):
            why = _wall_contact(wi, plan.walls[j])
            if why:
                raise PlanError(f"{_wall_label(i, wi)} and {_wall_label(j, plan.walls[j])} {why}")
    for i, w in enumerate(plan.walls):
        d = _point_segment_distance(plan.radar_xy_m, w.start_m, w.end_m)
        if d < RADAR_CLEARANCE_M:
            raise PlanError(
                f"the radar at {plan.radar_xy_m} is on {_wall_label(i, w)} "
                f"({d:.3g} m from it, clearance {RADAR_CLEARANCE_M} m)"
            )
    est = estimate_bytes(plan)
    budget = plan.memory_budget_mb * 1e6
    if est["total"] > budget:
        ny, nx = plan.shape
        raise PlanError(
            f"grid {nx} x {ny} = {nx * ny} cells needs about {est['total'] / 1e6:.1f} MB "
            f"(path table {est['path_table'] / 1e6:.1f} MB for max_paths = {plan.max_paths}, "
            f"ray-tracing workspace {est['trace_workspace'] / 1e6:.1f} MB, bases "
            f"{est['bases'] / 1e6:.1f} MB for N = {plan.n_bins}, M = {plan.n_columns}), over "
            f"limits.memory_budget_mb = {plan.memory_budget_mb:g} MB; use a coarser step_m, a "
            f"smaller area, a smaller max_paths or a larger budget"
        )


def estimate_bytes(
    plan: Plan, n_bins: int | None = None, n_columns: int | None = None
) -> dict[str, int]:
    """Bytes the plan's state will take, computed before anything is allocated.

    Parameters
    ----------
    plan : Plan
    n_bins, n_columns : int, optional
        Range bins N and paths per cell M of the MPF bases (default: the plan's ``n_bins``
        and ``n_columns``).

    Returns
    -------
    dict
        ``path_table`` (the padded :class:`~avoid.multipath.raytrace.PathTable` at its largest,
        ``max_paths`` per cell), ``trace_workspace`` (the peak temporary arrays of one block of
        cells while tracing), ``bases`` (:class:`~avoid.multipath.detect.CellBases`,
        complex64) and their ``total``. ``path_table`` and ``bases`` use the byte formulas
        of the allocating code (the table's is an upper bound: it is padded to the largest
        path count found, at most ``max_paths``); ``trace_workspace`` is an estimate.
    """
    m = plan.n_columns if n_columns is None else int(n_columns)
    n = plan.n_bins if n_bins is None else int(n_bins)
    table = sizes.table_nbytes(plan.n_cells, plan.max_paths, plan.max_bounces)
    work = sizes.trace_workspace_nbytes(plan)
    bases = sizes.bases_nbytes(plan.n_cells, n, min(m, plan.max_paths), np.complex64)
    return {
        "path_table": table,
        "trace_workspace": work,
        "bases": bases,
        "total": table + work + bases,
    }


# ------------------------------------------------------------------------------- from dict

_SCHEMA: dict[str, dict[str, str]] = {
    "": {"name": "str"},
    "radar": {"position_m": "pair", "yaw_deg": "float", "fov_deg": "float"},
    "area": {"min_m": "pair", "max_m": "pair", "step_m": "float"},
    "propagation": {"reflection_loss_db": "float", "max_bounces": "int", "max_paths": "int"},
    "limits": {"memory_budget_mb": "float", "n_bins": "int", "n_columns": "int"},
    "detection": {"design_snr_db": "float"},
    "walls": {"start_m": "pair", "end_m": "pair", "name": "str"},
}
_REQUIRED = {"radar": ("position_m",), "area": ("min_m", "max_m"), "walls": ("start_m", "end_m")}


def _typed(where: str, value: Any, kind: str):
    def number(v, what):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise PlanError(f"{what} must be a number, got {type(v).__name__} {v!r}")
        return float(v)

    if kind == "str":
        if not isinstance(value, str):
            raise PlanError(f"{where} must be a string, got {type(value).__name__} {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise PlanError(f"{where} must be an integer, got {type(value).__name__} {value!r}")
        return value
    if kind == "float":
        return number(value, where)
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise PlanError(f"{where} must be a list of two numbers [x, y], got {value!r}")
    return (number(value[0], f"{where}[0]"), number(value[1], f"{where}[1]"))


def _section(data: dict, name: str, where: str) -> dict:
    keys = _SCHEMA[name]
    unknown = sorted(set(data) - set(keys))
    if unknown:
        raise PlanError(
            f"unknown key(s) in {where}: {', '.join(unknown)} (known: {', '.join(keys)})"
        )
    missing = [k for k in _REQUIRED.get(name, ()) if k not in data]
    if missing:
        raise PlanError(f"missing key(s) in {where}: {', '.join(missing)}")
    return {
        k: _typed(f"{where}.{k}" if where != "plan" else k, v, keys[k]) for k, v in data.items()
    }


def plan_from_dict(data: dict) -> Plan:
    """Build and validate a :class:`Plan` from the parsed ``plan.toml`` structure.

    Parameters
    ----------
    data : dict
        The format of the module docstring (what :func:`tomllib.loads` returns).

    Returns
    -------
    Plan

    Raises
    ------
    PlanError
        Unknown key or section, missing key, wrong type, or any validation failure.

    Examples
    --------
    >>> p = plan_from_dict({"radar": {"position_m": [0, 0]},
    ...                     "area": {"min_m": [1, -1], "max_m": [3, 1], "step_m": 0.5},
    ...                     "walls": [{"start_m": [-1, 2], "end_m": [5, 2]}]})
    >>> p.shape, p.n_cells
    ((4, 4), 16)
    """
    if not isinstance(data, dict):
        raise PlanError(f"a plan must be a table, got {type(data).__name__}")
    sections = ("radar", "area", "propagation", "limits", "detection", "walls")
    top = {k: v for k, v in data.items() if k not in sections}
    top = _section(top, "", "plan")
    for sec in ("radar", "area", "propagation", "limits", "detection"):
        if sec in data and not isinstance(data[sec], dict):
            raise PlanError(f"[{sec}] must be a table, got {type(data[sec]).__name__}")
    radar = _section(data["radar"], "radar", "radar") if "radar" in data else None
    area = _section(data["area"], "area", "area") if "area" in data else None
    for sec, val in (("radar", radar), ("area", area)):
        if val is None:
            raise PlanError(f"missing section [{sec}]")
    prop = _section(data.get("propagation", {}), "propagation", "propagation")
    limits = _section(data.get("limits", {}), "limits", "limits")
    detection = _section(data.get("detection", {}), "detection", "detection")
    raw_walls = data.get("walls", [])
    if not isinstance(raw_walls, list):
        raise PlanError(
            f"walls must be an array of tables [[walls]], got {type(raw_walls).__name__}"
        )
    walls = []
    for i, w in enumerate(raw_walls):
        if not isinstance(w, dict):
            raise PlanError(f"walls[{i}] must be a table, got {type(w).__name__}")
        w = _section(w, "walls", f"walls[{i}]")
        walls.append(Wall(w["start_m"], w["end_m"], w.get("name", "")))
    kwargs: dict[str, Any] = dict(
        walls=tuple(walls),
        radar_xy_m=radar["position_m"],
        area_min_m=area["min_m"],
        area_max_m=area["max_m"],
        name=top.get("name", ""),
    )
    if "step_m" in area:
        kwargs["step_m"] = area["step_m"]
    if "yaw_deg" in radar:
        kwargs["radar_yaw_rad"] = math.radians(radar["yaw_deg"])
    if "fov_deg" in radar:
        kwargs["fov_rad"] = math.radians(radar["fov_deg"])
    kwargs.update(prop)
    kwargs.update(limits)
    kwargs.update(detection)
    return Plan(**kwargs)


def load_plan(path) -> Plan:
    """Read and validate ``plan.toml`` at ``path`` (the format of the module docstring).

    Raises
    ------
    PlanError
        A missing or unreadable file, invalid TOML, or any error of :func:`plan_from_dict`
        (the message starts with the path).
    """
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise PlanError(f"{path}: cannot read the plan: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise PlanError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"{path}: invalid TOML: {exc}") from None
    try:
        return plan_from_dict(data)
    except PlanError as exc:
        raise PlanError(f"{path}: {exc}") from None


# --------------------------------------------------------------------------------- to dict


def plan_to_dict(plan: Plan) -> dict:
    """The ``plan.toml`` structure of ``plan``; ``plan_from_dict(plan_to_dict(p)) == p``."""
    return {
        "name": plan.name,
        "radar": {
            "position_m": list(plan.radar_xy_m),
            "yaw_deg": math.degrees(plan.radar_yaw_rad),
            "fov_deg": math.degrees(plan.fov_rad),
        },
        "area": {
            "min_m": list(plan.area_min_m),
            "max_m": list(plan.area_max_m),
            "step_m": plan.step_m,
        },
        "propagation": {
            "reflection_loss_db": plan.reflection_loss_db,
            "max_bounces": int(plan.max_bounces),
            "max_paths": int(plan.max_paths),
        },
        "limits": {
            "memory_budget_mb": plan.memory_budget_mb,
            "n_bins": int(plan.n_bins),
            "n_columns": int(plan.n_columns),
        },
        "detection": {"design_snr_db": float(plan.design_snr_db)},
        "walls": [
            {"start_m": list(w.start_m), "end_m": list(w.end_m), "name": w.name} for w in plan.walls
        ],
    }


def _toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # shortest round-trip repr: 0.25, 1e-05, 90.0
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def plan_to_toml(plan: Plan) -> str:
    """``plan`` as ``plan.toml`` text (a string; writing it to a file is the caller's job).

    The text parses back to an equal plan: ``plan_from_dict(tomllib.loads(text)) == plan``
    (degrees are converted back to the same radians up to the last bit in all tested cases;
    the round-trip test checks equality).
    """
    d = plan_to_dict(plan)
    lines = [f"name = {_toml_value(d['name'])}", ""]
    for sec in ("radar", "area", "propagation", "limits", "detection"):
        lines.append(f"[{sec}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in d[sec].items()]
        lines.append("")
    for w in d["walls"]:
        lines.append("[[walls]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in w.items()]
        lines.append("")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- example


def t_junction_plan(**overrides) -> Plan:
    """A T-junction like the paper's experiment (Fig. 11-12), for tests, benches and demos.

    A 6 m wide stem (x in [4, 10], closed at y = -2) leads north to a 10 m wide cross street
    (y in [10, 20], x in [-10, 30], closed at both ends). The radar sits in the stem at
    (6.8, 0) looking north (+y, yaw 90 deg). The area of interest is the right arm of the
    T, x in [10, 20], y in [10, 20]: 40 x 40 cells of 0.25 m, the size of the paper's Table I.
    Most of it has no line of sight to the radar (the corner at (10, 10) hides it).

    Parameters
    ----------
    **overrides
        Any :class:`Plan` field, e.g. ``max_bounces=3`` or ``step_m=0.5``.
    """
    walls = (
        Wall((4.0, -2.0), (10.0, -2.0), "stem-back"),
        Wall((4.0, -2.0), (4.0, 10.0), "stem-left"),
        Wall((10.0, -2.0), (10.0, 10.0), "stem-right"),
        Wall((-10.0, 10.0), (4.0, 10.0), "street-south-left"),
        Wall((10.0, 10.0), (30.0, 10.0), "street-south-right"),
        Wall((-10.0, 20.0), (30.0, 20.0), "street-north"),
        Wall((-10.0, 10.0), (-10.0, 20.0), "street-west-end"),
        Wall((30.0, 10.0), (30.0, 20.0), "street-east-end"),
    )
    base = Plan(
        walls=walls,
        radar_xy_m=(6.8, 0.0),
        area_min_m=(10.0, 10.0),
        area_max_m=(20.0, 20.0),
        step_m=0.25,
        radar_yaw_rad=math.pi / 2,
        name="t-junction",
    )
    return replace(base, **overrides) if overrides else base
