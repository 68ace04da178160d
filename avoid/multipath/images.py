"""Image-method specular paths between a monostatic radar and point scatterers.

Pure geometry, no I/O. Walls are vertical planes whose footprint is a finite 2-D segment in
the floor plan (x, y); points may carry a third coordinate z, which a vertical wall leaves
unchanged, so every length below is 3-D when the points are 3-D.

A *leg* joins the radar to a scatterer through an ordered sequence of at most two walls (the
image method: mirror the radar across the walls in turn, the unfolded leg is the straight line
from the last image to the scatterer). A round-trip *path* is an outbound leg (radar ->
scatterer) and a return leg (scatterer -> radar); a specular leg is reversible, so a return
leg through walls (B, A) is the outbound leg through (A, B) travelled backwards.

Orders covered by :func:`specular_paths` with ``max_order=2``:

- 0: direct, radar -> target -> radar;
- 1: one bounce on the way out or on the way back, radar -> A -> target -> radar and
  radar -> target -> A -> radar;
- 2: mixed, radar -> A -> target -> B -> radar (A == B allowed), and double bounces on one
  leg, radar -> A -> B -> target -> radar and radar -> target -> B -> A -> radar (A != B).

A path is valid when every reflection point lies on its finite wall segment and on the right
side of travel (the unfolded line crosses the wall between its two end points); occlusion of
any sub-segment by another wall is optionally checked.

Azimuths are in the floor-plan frame, ``atan2(dy, dx)``; in a frame with x forward, y right
and z down this is the clockwise-positive azimuth of DESIGN.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import numpy as np

from avoid.errors import InputError

__all__ = [
    "Wall",
    "Leg",
    "PathSet",
    "walls_to_arrays",
    "mirror_points",
    "wall_sequences",
    "leg_geometry",
    "specular_paths",
]

_EPS = 1e-9


@dataclass(frozen=True)
class Wall:
    """A vertical wall whose floor-plan footprint is the segment ``start_m`` -> ``end_m`` [m]."""

    start_m: tuple[float, float]
    end_m: tuple[float, float]
    name: str = ""


@dataclass(frozen=True)
class Leg:
    """One leg (radar -> scatterer, through ``walls`` in order) for N scatterers.

    Attributes
    ----------
    walls : tuple of int
        Wall indexes in propagation order from the radar; ``()`` for the direct leg.
    length_m : ndarray, float[N]
        Unfolded leg length [m].
    valid : ndarray, bool[N]
        Every reflection point on its wall segment (and, if checked, no occlusion).
    radar_dir : ndarray, float[N, D]
        Unit vector at the radar, pointing along the leg (toward the first reflection point
        or, for the direct leg, the scatterer); D = 2 or 3 as the input points.
    target_dir : ndarray, float[N, D]
        Unit vector at the scatterer, pointing from the last reflection point (or the radar)
        toward the scatterer; ``d length / dt = target_dir . v_target - radar_dir . v_radar``.
    points_m : ndarray, float[N, n_walls, D]
        Reflection points in propagation order from the radar.
    """

    walls: tuple[int, ...]
    length_m: np.ndarray
    valid: np.ndarray
    radar_dir: np.ndarray
    target_dir: np.ndarray
    points_m: np.ndarray


@dataclass(frozen=True)
class PathSet:
    """Round-trip specular paths, flattened over (scatterer, outbound leg, return leg).

    Attributes
    ----------
    scatterer : ndarray, int[P]
        Index of the scatterer of each path.
    length_m : ndarray, float[P]
        Round-trip length [m], outbound plus return leg.
    out_length_m, back_length_m : ndarray, float[P]
        Lengths of the outbound and return legs [m] (equal for the direct path).
    n_reflections : ndarray, int[P]
        Wall reflections on the whole path.
    out_walls, back_walls : ndarray, int[P, max_order]
        Wall indexes in propagation order (outbound: radar -> target, return:
        target -> radar), padded with -1.
    departure_az_rad, arrival_az_rad : ndarray, float[P]
        Floor-plan azimuth [rad] of the outbound leg leaving the radar and of the direction
        the return leg arrives from, seen at the radar.
    departure_dir, arrival_dir : ndarray, float[P, D]
        The same directions as unit vectors (3-D when the points are 3-D), pointing away from
        the radar.
    out_target_dir, back_target_dir : ndarray, float[P, D]
        Unit vectors at the scatterer along the outbound leg's arrival and the reversed return
        leg (both pointing toward the scatterer), for Doppler:
        ``d length / dt = (out_target_dir + back_target_dir) . v_target
        - (departure_dir + arrival_dir) . v_radar``.
    valid : ndarray, bool[P]
        Both legs valid.
    """

    scatterer: np.ndarray
    length_m: np.ndarray
    out_length_m: np.ndarray
    back_length_m: np.ndarray
    n_reflections: np.ndarray
    out_walls: np.ndarray
    back_walls: np.ndarray
    departure_az_rad: np.ndarray
    arrival_az_rad: np.ndarray
    departure_dir: np.ndarray
    arrival_dir: np.ndarray
    out_target_dir: np.ndarray
    back_target_dir: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return int(self.length_m.shape[0])

    def select(self, mask: np.ndarray) -> PathSet:
        """Return the paths where ``mask`` (bool[P] or an index array) selects them."""
        return PathSet(**{k: v[mask] for k, v in self.__dict__.items()})

    @property
    def is_direct(self) -> np.ndarray:
        """bool[P], the path has no reflection."""
        return self.n_reflections == 0


def walls_to_arrays(walls) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points of the walls as two float[W, 2] arrays [m].

    Parameters
    ----------
    walls : sequence of Wall, or array-like float[W, 2, 2]
        The walls, as :class:`Wall` objects or as ``[[x0, y0], [x1, y1]]`` pairs.

    Returns
    -------
    starts, ends : ndarray, float[W, 2]

    Raises
    ------
    InputError
        A wall of zero length or a malformed array.
    """
    if len(walls) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    if isinstance(walls[0], Wall):
        arr = np.array([[w.start_m, w.end_m] for w in walls], dtype=float)
    else:
        arr = np.asarray(walls, dtype=float)
    if arr.ndim != 3 or arr.shape[1:] != (2, 2):
        raise InputError(f"walls must be [W, 2, 2] segments, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError("walls contain non-finite coordinates")
    if np.any(np.hypot(*(arr[:, 1] - arr[:, 0]).T) < _EPS):
        raise InputError("a wall has zero length")
    return arr[:, 0].copy(), arr[:, 1].copy()


def mirror_points(points_m: np.ndarray, start_m: np.ndarray, end_m: np.ndarray) -> np.ndarray:
    """Mirror points across the (infinite) line of a wall; z, if present, is unchanged.

    Parameters
    ----------
    points_m : ndarray, float[..., D], D = 2 or 3
    start_m, end_m : array-like, float[2]
        Two points of the wall line.

    Returns
    -------
    ndarray, float[..., D]
        The image points.
    """
    p = np.array(points_m, dtype=float, copy=True)
    a = np.asarray(start_m, dtype=float)
    u = np.asarray(end_m, dtype=float) - a
    u = u / np.hypot(u[0], u[1])
    d = p[..., :2] - a
    along = d @ u
    foot = a + along[..., None] * u
    p[..., :2] = 2.0 * foot - p[..., :2]
    return p


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _intersect(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Intersection of segments p->q (float[N, D]) and wall a->b (float[2]).

    Returns (s, t, point): s along p->q, t along a->b (both in [0, 1] when they cross) and the
    point on p->q (float[N, D], z interpolated).
    """
    r = q[:, :2] - p[:, :2]
    e = b - a
    denom = _cross2(r, e[None, :])
    safe = np.where(np.abs(denom) < _EPS, np.nan, denom)
    ap = a[None, :] - p[:, :2]
    s = _cross2(ap, e[None, :]) / safe
    t = _cross2(ap, r) / safe
    point = p + s[:, None] * (q - p)
    return s, t, point


def wall_sequences(n_walls: int, max_order: int = 2) -> list[tuple[int, ...]]:
    """Every ordered wall sequence of one leg with at most ``max_order`` reflections.

    Consecutive walls differ (a flat wall cannot reflect a ray twice in a row). The direct leg
    ``()`` comes first, then the single walls, then the ordered pairs.
    """
    if max_order not in (0, 1, 2):
        raise InputError(f"max_order must be 0, 1 or 2, got {max_order}")
    seqs: list[tuple[int, ...]] = [()]
    if max_order >= 1:
        seqs += [(w,) for w in range(n_walls)]
    if max_order >= 2:
        seqs += list(permutations(range(n_walls), 2))
    return seqs


def _as_points(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise InputError(f"{name} must be float[N, 2] or float[N, 3], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains non-finite coordinates")
    return arr


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n < _EPS, 1.0, n)


def _occluded(p: np.ndarray, q: np.ndarray, starts, ends, skip: set[int]) -> np.ndarray:
    """bool[N]: segment p->q (float[N, D]) strictly crosses a wall not in ``skip``."""
    hit = np.zeros(p.shape[0], dtype=bool)
    for w in range(starts.shape[0]):
        if w in skip:
            continue
        s, t, _ = _intersect(p, q, starts[w], ends[w])
        with np.errstate(invalid="ignore"):
            hit |= (s > 1e-6) & (s < 1 - 1e-6) & (t >= 0) & (t <= 1)
    return hit


def leg_geometry(
    radar_m, targets_m, walls, sequence: tuple[int, ...], check_occlusion: bool = False
) -> Leg:
    """Unfolded geometry of one leg radar -> walls[sequence] -> target, for N targets.

    Parameters
    ----------
    radar_m : array-like, float[D]
        Radar position [m]; D = 2, or 3 with z unchanged by the vertical walls.
    targets_m : array-like, float[N, D]
        Scatterer positions [m].
    walls : sequence of Wall or array-like float[W, 2, 2]
    sequence : tuple of int
        Wall indexes in propagation order from the radar (empty = direct leg).
    check_occlusion : bool, optional
        Also invalidate legs whose sub-segments cross another wall (default False).

    Returns
    -------
    Leg
    """
    starts, ends = walls_to_arrays(walls)
    tgt = _as_points(targets_m, "targets_m")
    rad = _as_points(radar_m, "radar_m")[0]
    if rad.shape[0] != tgt.shape[1]:
        raise InputError("radar_m and targets_m must have the same dimension (2 or 3)")
    n, dim = tgt.shape
    for w in sequence:
        if not 0 <= w < starts.shape[0]:
            raise InputError(f"wall index {w} out of range for {starts.shape[0]} walls")
    # Images of the radar through the walls in order: img[0] = radar, img[i] = mirror of
    # img[i-1] across sequence[i-1].
    images = [rad]
    for w in sequence:
        images.append(mirror_points(images[-1], starts[w], ends[w]))
    last = np.broadcast_to(images[-1], (n, dim))
    length = np.linalg.norm(tgt - last, axis=1)
    valid = np.ones(n, dtype=bool)
    points = np.zeros((n, len(sequence), dim))
    # Walk back from the target: the segment image[i] -> next point must cross wall seq[i-1].
    nxt = tgt
    for i in range(len(sequence), 0, -1):
        w = sequence[i - 1]
        img = np.broadcast_to(images[i], (n, dim))
        s, t, pt = _intersect(img, nxt, starts[w], ends[w])
        with np.errstate(invalid="ignore"):
            ok = (s > _EPS) & (s < 1.0 - _EPS) & (t >= 0.0) & (t <= 1.0)
        valid &= ok
        # A point on the wall line is its own mirror image, so the crossing of the unfolded
        # line is already the real reflection point.
        points[:, i - 1] = np.where(ok[:, None], pt, np.nan)
        nxt = points[:, i - 1]
    first = points[:, 0] if sequence else tgt
    last_pt = points[:, -1] if sequence else np.broadcast_to(rad, (n, dim))
    radar_dir = _unit(np.where(np.isfinite(first), first, tgt) - rad)
    target_dir = _unit(tgt - np.where(np.isfinite(last_pt), last_pt, rad))
    if check_occlusion and starts.shape[0]:
        chain = [np.broadcast_to(rad, (n, dim))] + [points[:, i] for i in range(len(sequence))]
        chain.append(tgt)
        for i in range(len(chain) - 1):
            skip = set()
            if i > 0:
                skip.add(sequence[i - 1])
            if i < len(sequence):
                skip.add(sequence[i])
            p = np.nan_to_num(chain[i])
            q = np.nan_to_num(chain[i + 1])
            valid &= ~_occluded(p, q, starts, ends, skip)
    return Leg(tuple(sequence), length, valid, radar_dir, target_dir, points)


def specular_paths(
    radar_m,
    targets_m,
    walls,
    max_order: int = 2,
    check_occlusion: bool = False,
    valid_only: bool = True,
) -> PathSet:
    """All round-trip specular paths radar -> target -> radar up to ``max_order`` reflections.

    The image method is applied per leg (:func:`leg_geometry`) and the legs are paired, so
    each path of order <= 2 listed in the module docstring appears once per scatterer:
    1 direct, 2 W first-order, W^2 mixed and 2 W (W - 1) double-bounce paths for W walls. The
    outbound leg through (A) with a direct return and the direct outbound leg with a return
    through (A) have the same length but different departure and arrival directions, so both
    are kept. Vectorised over the scatterers; the loop runs over wall sequences only.

    Parameters
    ----------
    radar_m : array-like, float[D]
        Monostatic radar position [m] (D = 2 or 3).
    targets_m : array-like, float[N, D]
        Scatterer positions [m].
    walls : sequence of Wall or array-like float[W, 2, 2]
        Finite walls (segments in the floor plan).
    max_order : {0, 1, 2}
        Maximum number of reflections on the whole path.
    check_occlusion : bool, optional
        Invalidate paths whose sub-segments cross another wall (default False).
    valid_only : bool, optional
        Drop invalid paths (default True); otherwise keep them with ``valid`` False.

    Returns
    -------
    PathSet
        Ordered by scatterer-major blocks of (outbound sequence, return sequence).

    Examples
    --------
    A wall along y = 2, radar at the origin, target at (4, 0): the one-bounce leg is
    sqrt(4^2 + 4^2) long, so the path out via the wall and back direct is 4 + 5.657 m.

    >>> ps = specular_paths([0.0, 0.0], [[4.0, 0.0]], [Wall((-10.0, 2.0), (10.0, 2.0))], 1)
    >>> np.round(ps.length_m, 3).tolist()
    [8.0, 9.657, 9.657]
    """
    tgt = _as_points(targets_m, "targets_m")
    starts, ends = walls_to_arrays(walls)
    n_walls = starts.shape[0]
    seqs = wall_sequences(n_walls, max_order)
    wall_array = np.stack([starts, ends], axis=1)  # checked once, reused by every leg
    legs = [leg_geometry(radar_m, tgt, wall_array, s, check_occlusion) for s in seqs]
    orders = np.array([len(s) for s in seqs])
    i_out, i_back = np.nonzero(orders[:, None] + orders[None, :] <= max_order)
    n = tgt.shape[0]
    n_pairs = i_out.size
    width = max(max_order, 1)

    def stack(attr: str) -> np.ndarray:
        return np.stack([getattr(leg, attr) for leg in legs])  # [S, N, ...]

    length = stack("length_m")
    valid = stack("valid")
    rdir = stack("radar_dir")
    tdir = stack("target_dir")
    seq_arr = -np.ones((len(seqs), width), dtype=np.int64)
    for k, s in enumerate(seqs):
        seq_arr[k, : len(s)] = s
    # Propagation order of a return leg is the reverse of its radar-ordered sequence.
    back_seq = -np.ones_like(seq_arr)
    for k, s in enumerate(seqs):
        back_seq[k, : len(s)] = s[::-1]

    # Flatten scatterer-major: index [n, pair].
    def pairs(arr: np.ndarray, idx: np.ndarray) -> np.ndarray:
        sel = arr[idx]  # [n_pairs, N, ...]
        return np.swapaxes(sel, 0, 1).reshape((n * n_pairs,) + sel.shape[2:])

    out_len = pairs(length, i_out)
    back_len = pairs(length, i_back)
    dep = pairs(rdir, i_out)
    arr = pairs(rdir, i_back)
    ps = PathSet(
        scatterer=np.repeat(np.arange(n), n_pairs),
        length_m=out_len + back_len,
        out_length_m=out_len,
        back_length_m=back_len,
        n_reflections=np.tile(orders[i_out] + orders[i_back], n),
        out_walls=np.tile(seq_arr[i_out], (n, 1)),
        back_walls=np.tile(back_seq[i_back], (n, 1)),
        departure_az_rad=np.arctan2(dep[:, 1], dep[:, 0]),
        arrival_az_rad=np.arctan2(arr[:, 1], arr[:, 0]),
        departure_dir=dep,
        arrival_dir=arr,
        out_target_dir=pairs(tdir, i_out),
        back_target_dir=pairs(tdir, i_back),
        valid=pairs(valid, i_out) & pairs(valid, i_back),
    )
    return ps.select(ps.valid) if valid_only else ps
