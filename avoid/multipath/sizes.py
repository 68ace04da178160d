"""Bytes of the multipath state, computed before anything is allocated: the byte formulas of
the allocating code (`avoid.multipath.raytrace`, `avoid.multipath.detect`), apart so that the
plan's memory check (`avoid.multipath.plan.estimate_bytes`) needs neither module."""

from __future__ import annotations

import numpy as np

BLOCK_CELLS = 2048  # cells traced at once: bounds the ray-tracing workspace

# bytes per stored path: length_m f8, gain f8, n_reflections i2, multiplicity i1,
# departure_az_rad f8, arrival_az_rad f8, and out_walls, back_walls i2[max(B, 1)] each
_PATH_FIXED_BYTES = 8 + 8 + 2 + 1 + 8 + 8
# bytes per cell: count i4 and the cell centre f8[2]
_CELL_BYTES = 4 + 16


def _n_sequences(n_walls: int, max_bounces: int) -> int:
    total, level = 1, 1
    for k in range(max_bounces):
        level = level * (n_walls if k == 0 else n_walls - 1)
        total += level
    return total


def table_nbytes(n_cells: int, max_paths: int, max_bounces: int) -> int:
    """Bytes of a :class:`~avoid.multipath.raytrace.PathTable` of ``n_cells`` cells padded to
    ``max_paths`` paths."""
    width = max(int(max_bounces), 1)
    per_path = _PATH_FIXED_BYTES + 2 * 2 * width
    return int(n_cells) * (int(max_paths) * per_path + _CELL_BYTES)


def trace_workspace_nbytes(plan) -> int:
    """Peak bytes of the temporary arrays of :func:`~avoid.multipath.raytrace.trace_grid` for
    one block of cells of ``plan`` (an `avoid.multipath.plan.Plan`).

    Per leg sequence and cell: length, gain, azimuth (f8 each) and validity (bool), plus the
    reflection points of one leg; per kept pair and cell: gain, length, indexes (about 48 B).
    """
    b = min(plan.n_cells, BLOCK_CELLS)
    s = _n_sequences(len(plan.walls), plan.max_bounces)
    k = min(s, plan.max_paths + 1)
    n_pairs = k * (k + 1) // 2
    leg = s * b * (8 + 8 + 8 + 1) + b * (plan.max_bounces + 2) * 2 * 8 * 4
    return int(leg + b * n_pairs * 48 + b * s * 8)


def bases_nbytes(n_cells: int, n_bins: int, m: int, dtype=np.complex64) -> int:
    """Bytes of the :class:`~avoid.multipath.detect.CellBases` of ``n_cells`` cells, N = ``n_bins``, M = ``m``."""
    isz = np.dtype(dtype).itemsize
    c, n, m = int(n_cells), int(n_bins), max(int(m), 1)
    return c * (n * m * isz + m * m * isz + m * (8 + 8 + 8 + 8 + 8) + 4 + 16)
