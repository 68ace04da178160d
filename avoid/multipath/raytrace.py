"""Specular ray tracing of a floor plan: the round-trip paths of every cell (Thai et al. 2019,
section II).

Each *leg* (radar -> target) goes through an ordered sequence of at most
``plan.max_bounces`` walls, consecutive walls distinct; its geometry is the image method of
:func:`avoid.multipath.images.leg_geometry` (mirror the radar across the walls in turn; every
reflection point must lie on its finite wall, on the side the ray comes from), with the
visibility of every sub-segment checked against every wall. A round-trip *path* pairs an
outbound leg with a return leg; a specular leg is reversible, so the return leg through walls
(B, A) is the outbound leg through (A, B) travelled backwards, and with two bounces per leg the
paths include single, double and mixed ones such as radar-W1-target-W5-radar.

Propagation losses (section II): amplitude ``1 / (R_out R_back)`` (power falls as the square
of the distance on each leg, the radar equation) times ``10 ** (-L_dB n / 20)`` for ``n`` wall
reflections of ``L_dB`` each (default 3 dB).

Reciprocal pairs
    The paths (out = a, back = b) and (out = b, back = a) with a != b have the same length,
    the same losses and, by reciprocity of the target's bistatic scattering, the same phase:
    they arrive together and add coherently. The table stores them once, as an unordered pair
    with ``multiplicity`` 2 and gain ``2 / (R_a R_b) 10 ** (-L_dB n / 20)``; a path with
    a == b has multiplicity 1. The stored ``out_walls`` is the stronger leg of the pair.

Kept paths
    Only the ``plan.max_paths`` strongest paths (by gain) of each cell are kept, in decreasing
    gain. This is exact: the strongest P unordered pairs only use the P + 1 strongest legs of a
    cell, so the tracer keeps those legs before pairing.

Pruning of wall sequences (beam tracing)
    Before a leg is traced for every cell, its wall sequence must be able to reach the area
    at all (:func:`reachable_sequences`). The part of each wall the leg can reflect from is
    an interval, the *window*: the whole first wall; on wall ``k + 1``, the points inside the
    cone from the image ``I_k`` through the window on wall ``k`` and beyond wall ``k``'s line
    (the image method without occlusion: every valid reflection point lies in it). A sequence
    whose next window is empty is dropped with all its extensions; a sequence whose last
    cone misses the area's bounding box is not traced (its extensions still may be). Both
    tests are the exact constraints of :func:`avoid.multipath.images.leg_geometry` minus the
    occlusion, widened by 1 um, so the pruned table equals the exhaustive one
    (``prune=False``); the test compares them.

Field of view
    A leg is dropped when its direction at the radar is more than ``plan.fov_rad / 2`` from the
    boresight ``plan.radar_yaw_rad`` (no limit with the default 360 deg).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avoid.errors import InputError
from avoid.frames import SPEED_OF_LIGHT_M_S
from avoid.multipath.images import leg_geometry, mirror_points
from avoid.multipath.plan import Plan
from avoid.multipath.sizes import BLOCK_CELLS, table_nbytes, trace_workspace_nbytes

__all__ = [
    "PathTable",
    "leg_sequences",
    "reachable_sequences",
    "trace_points",
    "trace_grid",
    "table_nbytes",
    "trace_workspace_nbytes",
    "BLOCK_CELLS",
]

_MIN_LEG_M = 1e-6
_BEAM_TOL_M = 1e-6  # the pruning's half-planes are widened by this much [m]


def leg_sequences(n_walls: int, max_bounces: int) -> list[tuple[int, ...]]:
    """Every wall sequence of one leg with at most ``max_bounces`` reflections.

    Consecutive walls differ (a flat wall cannot reflect a ray twice in a row); a wall may be
    met again later (A, B, A). Order: the direct leg ``()``, then by number of reflections.

    Examples
    --------
    >>> leg_sequences(2, 3)
    [(), (0,), (1,), (0, 1), (1, 0), (0, 1, 0), (1, 0, 1)]
    """
    if max_bounces < 0:
        raise InputError(f"max_bounces must be >= 0, got {max_bounces}")
    seqs: list[tuple[int, ...]] = [()]
    level: list[tuple[int, ...]] = [()]
    for _ in range(max_bounces):
        level = [s + (w,) for s in level for w in range(n_walls) if not s or s[-1] != w]
        seqs += level
    return seqs


def _half_planes(image: np.ndarray, a: np.ndarray, b: np.ndarray):
    """The cone from ``image`` through the window a-b, beyond the window's line, as three
    half-planes ``n . x >= c`` (n unit); None when the image is on the window's line (a
    degenerate cone: no pruning)."""
    ua, ub = a - image, b - image
    la, lb = np.hypot(*ua), np.hypot(*ub)
    e = b - a
    le = np.hypot(*e)
    if la < _BEAM_TOL_M or lb < _BEAM_TOL_M:
        return None
    ua, ub = ua / la, ub / lb
    if le > _BEAM_TOL_M:
        m = np.array([-e[1], e[0]]) / le
        side = m @ (image - a)
        if abs(side) < _BEAM_TOL_M:
            return None
    else:  # a window shrunk to a point: the line is the wall's, through the point
        return None
    if ua[0] * ub[1] - ua[1] * ub[0] < 0:
        ua, ub = ub, ua
    planes = []
    for n in (np.array([-ua[1], ua[0]]), np.array([ub[1], -ub[0]])):
        planes.append((n, float(n @ image)))
    n = -np.sign(side) * m
    planes.append((n, float(n @ a)))
    return planes


def _window(planes, p0: np.ndarray, p1: np.ndarray):
    """The part (q0, q1) of the segment p0-p1 inside the half-planes (widened), or None."""
    lo, hi = 0.0, 1.0
    d = p1 - p0
    for n, c in planes:
        f0, f1 = float(n @ p0) - c + _BEAM_TOL_M, float(n @ d)
        if abs(f1) < 1e-15:
            if f0 < 0:
                return None
        elif f1 > 0:
            lo = max(lo, -f0 / f1)
        else:
            hi = min(hi, -f0 / f1)
        if lo > hi:
            return None
    return p0 + lo * d, p0 + hi * d


def _meets_polygon(planes, poly: list[np.ndarray]) -> bool:
    """Whether the convex polygon ``poly`` meets the half-planes (widened): clipping."""
    for n, c in planes:
        out: list[np.ndarray] = []
        k = len(poly)
        for i in range(k):
            p, q = poly[i], poly[(i + 1) % k]
            fp, fq = float(n @ p) - c + _BEAM_TOL_M, float(n @ q) - c + _BEAM_TOL_M
            if fp >= 0:
                out.append(p)
            if (fp >= 0) != (fq >= 0):
                out.append(p + fp / (fp - fq) * (q - p))
        if not out:
            return False
        poly = out
    return True


def reachable_sequences(plan: Plan, area_min_m=None, area_max_m=None) -> list[tuple[int, ...]]:
    """The wall sequences of :func:`leg_sequences` whose leg can reach the box
    ``[area_min_m, area_max_m]`` (default the plan's area), in the same order (module
    docstring, "Pruning of wall sequences").

    Examples
    --------
    A wall along y = 2 and a box below it: the leg through the wall reaches it, but nothing
    can reflect twice with one wall; a box above the wall (behind it) is reached by no
    reflection.

    >>> from avoid.multipath.images import Wall
    >>> p = Plan((Wall((-10, 2), (10, 2)),), (0.0, 0.0), (3.0, -1.0), (5.0, 1.0), 2.0)
    >>> reachable_sequences(p), reachable_sequences(p, (0.0, 3.0), (2.0, 5.0))
    ([(), (0,)], [()])
    """
    lo = np.asarray(plan.area_min_m if area_min_m is None else area_min_m, dtype=float)
    hi = np.asarray(plan.area_max_m if area_max_m is None else area_max_m, dtype=float)
    box = [lo, np.array([hi[0], lo[1]]), hi, np.array([lo[0], hi[1]])]
    walls = plan.wall_array()
    radar = np.asarray(plan.radar_xy_m, dtype=float)
    keep: set[tuple[int, ...]] = {()}

    def visit(seq, image, window):
        planes = _half_planes(image, *window)
        if planes is None or _meets_polygon(planes, box):
            keep.add(seq)
        if len(seq) == plan.max_bounces:
            return
        for w in range(len(walls)):
            if w == seq[-1]:
                continue
            nxt = (walls[w, 0], walls[w, 1]) if planes is None else _window(planes, *walls[w])
            if nxt is not None:
                visit(seq + (w,), mirror_points(image, walls[w, 0], walls[w, 1]), nxt)

    if plan.max_bounces >= 1:
        for w in range(len(walls)):
            visit((w,), mirror_points(radar, walls[w, 0], walls[w, 1]), (walls[w, 0], walls[w, 1]))
    return [s for s in leg_sequences(len(walls), plan.max_bounces) if s in keep]


@dataclass(frozen=True)
class PathTable:
    """The strongest round-trip paths of every cell (or point), padded to a common width.

    Paths of a cell are sorted by decreasing ``gain``; entries at ``p >= count[c]`` are
    padding (``length_m`` nan, ``gain`` 0, walls -1, ``n_reflections`` -1).

    Attributes
    ----------
    cells_m : ndarray, float[C, 2]
        Cell centres (or traced points) [m].
    shape : tuple of int
        Map shape, ``(ny, nx)`` for a grid (``C = ny * nx``, cell ``iy * nx + ix``), ``(C,)``
        for points.
    count : ndarray, int32[C]
        Number of paths of each cell.
    length_m : ndarray, float64[C, P]
        Round-trip length [m] (outbound + return leg).
    gain : ndarray, float64[C, P]
        Geometric amplitude (multiplicity / (R_out R_back)) times the reflection losses [1/m^2].
    n_reflections : ndarray, int16[C, P]
        Wall reflections on the whole path.
    multiplicity : ndarray, int8[C, P]
        1 for a path whose two legs are the same, 2 for a reciprocal pair (module docstring).
    out_walls, back_walls : ndarray, int16[C, P, max(B, 1)]
        Wall indexes in propagation order (outbound: radar -> target; return: target ->
        radar), padded with -1.
    departure_az_rad, arrival_az_rad : ndarray, float64[C, P]
        Azimuth [rad] of the outbound leg leaving the radar and of the direction the return
        leg arrives from, seen at the radar (plan frame, from +x toward +y).
    max_bounces : int
    reflection_loss_db : float
    """

    cells_m: np.ndarray
    shape: tuple[int, ...]
    count: np.ndarray
    length_m: np.ndarray
    gain: np.ndarray
    n_reflections: np.ndarray
    multiplicity: np.ndarray
    out_walls: np.ndarray
    back_walls: np.ndarray
    departure_az_rad: np.ndarray
    arrival_az_rad: np.ndarray
    max_bounces: int
    reflection_loss_db: float

    @property
    def delay_s(self) -> np.ndarray:
        """Round-trip delay [s], float[C, P] (``length_m / c``)."""
        return self.length_m / SPEED_OF_LIGHT_M_S

    @property
    def n_cells(self) -> int:
        return int(self.count.shape[0])

    @property
    def width(self) -> int:
        """Padded number of paths per cell, P."""
        return int(self.length_m.shape[1])

    @property
    def nbytes(self) -> int:
        return int(
            sum(
                getattr(self, k).nbytes
                for k in (
                    "cells_m",
                    "count",
                    "length_m",
                    "gain",
                    "n_reflections",
                    "multiplicity",
                    "out_walls",
                    "back_walls",
                    "departure_az_rad",
                    "arrival_az_rad",
                )
            )
        )

    def paths(self, cell: int) -> list[dict]:
        """The paths of one cell as a list of plain dicts (for reports and debugging)."""
        out = []
        for p in range(int(self.count[cell])):
            out.append(
                {
                    "length_m": float(self.length_m[cell, p]),
                    "delay_s": float(self.length_m[cell, p] / SPEED_OF_LIGHT_M_S),
                    "gain": float(self.gain[cell, p]),
                    "n_reflections": int(self.n_reflections[cell, p]),
                    "multiplicity": int(self.multiplicity[cell, p]),
                    "out_walls": tuple(int(w) for w in self.out_walls[cell, p] if w >= 0),
                    "back_walls": tuple(int(w) for w in self.back_walls[cell, p] if w >= 0),
                    "departure_az_rad": float(self.departure_az_rad[cell, p]),
                    "arrival_az_rad": float(self.arrival_az_rad[cell, p]),
                }
            )
        return out


def _trace_block(plan: Plan, targets: np.ndarray, seqs, orders, walls, k_keep, max_paths):
    """Paths of one block of targets: (count, length, gain, nref, mult, i_out, i_back, az)."""
    n = targets.shape[0]
    s_count = len(seqs)
    radar = np.asarray(plan.radar_xy_m, dtype=float)
    length = np.empty((s_count, n))
    gain = np.zeros((s_count, n))
    az = np.empty((s_count, n))
    half_fov = plan.fov_rad / 2.0
    amp_loss = 10.0 ** (-plan.reflection_loss_db / 20.0)
    for j, seq in enumerate(seqs):
        leg = leg_geometry(radar, targets, walls, seq, check_occlusion=True)
        ok = leg.valid & (leg.length_m > _MIN_LEG_M)
        a = np.arctan2(leg.radar_dir[:, 1], leg.radar_dir[:, 0])
        if half_fov < np.pi:
            ok &= np.abs(np.angle(np.exp(1j * (a - plan.radar_yaw_rad)))) <= half_fov
        length[j] = leg.length_m
        az[j] = a
        gain[j] = np.where(ok, amp_loss ** len(seq) / np.maximum(leg.length_m, _MIN_LEG_M), 0.0)
    # the k_keep strongest legs of each cell (exact for the strongest max_paths pairs)
    top = np.argsort(-gain, axis=0, kind="stable")[:k_keep]  # [K, n]
    cols = np.arange(n)[None, :]
    g_top, l_top = gain[top, cols], length[top, cols]
    iu, ju = np.triu_indices(top.shape[0])
    mult = np.where(iu == ju, 1, 2)
    pg = g_top[iu] * g_top[ju] * mult[:, None]  # [pairs, n]
    pl = l_top[iu] + l_top[ju]
    order = np.argsort(-pg, axis=0, kind="stable")[:max_paths]  # [P, n]
    pg = np.take_along_axis(pg, order, axis=0)
    pl = np.take_along_axis(pl, order, axis=0)
    i_out = top[iu[order], cols]  # leg sequence index of the outbound (stronger) leg
    i_back = top[ju[order], cols]
    good = pg > 0
    count = good.sum(axis=0).astype(np.int32)
    nref = orders[i_out] + orders[i_back]
    return (
        count,
        np.where(good, pl, np.nan).T,
        np.where(good, pg, 0.0).T,
        np.where(good, nref, -1).T,
        np.where(good, mult[order], 0).T,
        np.where(good, i_out, -1).T,
        np.where(good, i_back, -1).T,
        np.where(good, az[i_out, cols], np.nan).T,
        np.where(good, az[i_back, cols], np.nan).T,
    )


def trace_points(
    plan: Plan,
    points_m,
    max_paths: int | None = None,
    shape: tuple[int, ...] | None = None,
    prune: bool = True,
) -> PathTable:
    """Round-trip specular paths between the plan's radar and arbitrary points.

    Parameters
    ----------
    plan : Plan
        Walls, radar pose, losses, ``max_bounces`` and (by default) ``max_paths``.
    points_m : array-like, float[C, 2]
        Target positions [m] (need not be cell centres).
    max_paths : int, optional
        Paths kept per point (default ``plan.max_paths``).
    shape : tuple of int, optional
        Map shape recorded in the table (default ``(C,)``).
    prune : bool, optional
        Trace only the wall sequences that can reach the points' bounding box
        (:func:`reachable_sequences`; default True); False traces every sequence (the
        exhaustive search, the same table, slower).

    Returns
    -------
    PathTable
        Padded to the largest path count found (at most ``max_paths``).

    Examples
    --------
    One wall along y = 2, radar at the origin, target at (4, 0). By decreasing gain: the
    reciprocal pair out via the wall / back direct (4 + sqrt(32) m, multiplicity 2, gain
    2 / (4 sqrt(32)) 10 ** (-3 / 20)), the direct path (8 m, gain 1 / 16) and the wall both
    ways (2 sqrt(32) m).

    >>> from avoid.multipath.images import Wall
    >>> p = Plan((Wall((-10, 2), (10, 2)),), (0.0, 0.0), (3.0, -1.0), (5.0, 1.0), 2.0)
    >>> t = trace_points(p, [[4.0, 0.0]])
    >>> np.round(t.length_m[0], 3).tolist(), t.multiplicity[0].tolist()
    ([9.657, 8.0, 11.314], [2, 1, 1])
    >>> np.round(t.gain[0], 4).tolist()
    [0.0626, 0.0625, 0.0157]
    """
    pts = np.asarray(points_m, dtype=float)
    if pts.ndim == 1:
        pts = pts[None, :]
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise InputError(f"points_m must be finite float[C, 2], got shape {pts.shape}")
    max_paths = plan.max_paths if max_paths is None else int(max_paths)
    if max_paths < 1:
        raise InputError(f"max_paths must be >= 1, got {max_paths}")
    n = pts.shape[0]
    walls = plan.wall_array()
    if prune and n:
        seqs = reachable_sequences(plan, pts.min(axis=0), pts.max(axis=0))
    else:
        seqs = leg_sequences(len(plan.walls), plan.max_bounces)
    width = max(plan.max_bounces, 1)
    seq_walls = -np.ones((len(seqs), width), dtype=np.int16)
    back_walls = -np.ones((len(seqs), width), dtype=np.int16)
    for j, s in enumerate(seqs):
        seq_walls[j, : len(s)] = s
        back_walls[j, : len(s)] = s[::-1]
    orders = np.array([len(s) for s in seqs], dtype=np.int16)
    k_keep = min(len(seqs), max_paths + 1)
    p_max = min(max_paths, k_keep * (k_keep + 1) // 2)
    count = np.zeros(n, dtype=np.int32)
    length = np.full((n, p_max), np.nan)
    gain = np.zeros((n, p_max))
    nref = -np.ones((n, p_max), dtype=np.int16)
    mult = np.zeros((n, p_max), dtype=np.int8)
    i_out = -np.ones((n, p_max), dtype=np.int64)
    i_back = -np.ones((n, p_max), dtype=np.int64)
    dep = np.full((n, p_max), np.nan)
    arr = np.full((n, p_max), np.nan)
    for b0 in range(0, n, BLOCK_CELLS):
        sl = slice(b0, min(n, b0 + BLOCK_CELLS))
        res = _trace_block(plan, pts[sl], seqs, orders, walls, k_keep, p_max)
        count[sl] = res[0]
        w = res[1].shape[1]
        length[sl, :w], gain[sl, :w], nref[sl, :w], mult[sl, :w] = res[1:5]
        i_out[sl, :w], i_back[sl, :w], dep[sl, :w], arr[sl, :w] = res[5:9]
    p = int(count.max()) if n else 0
    pad = i_out[:, :p] < 0
    out_w = np.where(pad[..., None], -1, seq_walls[np.maximum(i_out[:, :p], 0)])
    back_w = np.where(pad[..., None], -1, back_walls[np.maximum(i_back[:, :p], 0)])
    return PathTable(
        cells_m=pts.copy(),
        shape=tuple(shape) if shape is not None else (n,),
        count=count,
        length_m=length[:, :p].copy(),
        gain=gain[:, :p].copy(),
        n_reflections=nref[:, :p].copy(),
        multiplicity=mult[:, :p].copy(),
        out_walls=out_w.astype(np.int16),
        back_walls=back_w.astype(np.int16),
        departure_az_rad=dep[:, :p].copy(),
        arrival_az_rad=arr[:, :p].copy(),
        max_bounces=int(plan.max_bounces),
        reflection_loss_db=float(plan.reflection_loss_db),
    )


def trace_grid(plan: Plan, prune: bool = True) -> PathTable:
    """The :class:`PathTable` of every cell centre of the plan's grid (``shape = plan.shape``).

    Traced in blocks of :data:`BLOCK_CELLS` cells, vectorised over the cells of a block; the
    Python loop runs over the leg sequences that can reach the area
    (:func:`reachable_sequences`; all ``1 + W + W (W - 1) + ...`` with ``prune=False``) only. The memory
    it takes was checked against the plan's budget when the plan was made
    (:func:`avoid.multipath.plan.estimate_bytes`).
    """
    return trace_points(plan, plan.cell_centres_m(), shape=plan.shape, prune=prune)
