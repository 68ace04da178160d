"""Input checks and sliding-window helpers shared by every detector family."""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from avoid.errors import InputError, SpecError


def as_profiles(profiles) -> np.ndarray:
    """Check a [frames, bins] array of linear magnitudes and normalise each frame to max 1.

    Raises `InputError` for anything but a finite, non-negative, non-empty 2-D array with
    at least one non-zero value per frame.
    """
    try:
        x = np.asarray(profiles, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"profiles must be a numeric array: {exc}") from None
    if x.ndim != 2:
        raise InputError(f"profiles must be a 2-D array [frames, bins], got {x.ndim}-D shape {x.shape}")
    if x.size == 0:
        raise InputError(f"profiles must not be empty, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise InputError(f"profiles contain NaN or inf (first at frame {bad[0]}, bin {bad[1]})")
    if np.any(x < 0):
        bad = np.argwhere(x < 0)[0]
        raise InputError(
            f"profiles are linear magnitudes and must be >= 0 (first negative at frame {bad[0]}, "
            f"bin {bad[1]})"
        )
    peak = x.max(axis=1, keepdims=True)
    if np.any(peak == 0):
        raise InputError(f"frame {int(np.argmin(peak[:, 0]))} is all zeros: nothing to normalise")
    return x / peak


def check_window(n_bins: int, train: int, guard: int) -> None:
    """Check that ``train`` training and ``guard`` guard cells per side fit the profile."""
    if train < 1:
        raise SpecError(f"train must be >= 1 training cell per side, got {train}")
    if guard < 0:
        raise SpecError(f"guard must be >= 0 guard cells per side, got {guard}")
    half = train + guard
    if half >= n_bins:
        raise InputError(
            f"window of {2 * half + 1} bins (train={train}, guard={guard} per side) is longer than "
            f"the profile of {n_bins} bins: mirrored borders need train + guard < bins"
        )


def mirror_pad(x: np.ndarray, half: int) -> np.ndarray:
    """Pad the bin axis by ``half`` bins on each side, mirrored about the edge bins.

    The mirror excludes the edge bin itself (numpy's ``reflect``): bin -1 is bin 1.
    """
    return np.pad(x, ((0, 0), (half, half)), mode="reflect")


def training_cells(x: np.ndarray, train: int, guard: int) -> tuple[np.ndarray, np.ndarray]:
    """Left and right training cells of every cell under test, each [frames, bins, train].

    Views into a mirrored copy; the left block holds bins n-guard-train .. n-guard-1 and the
    right block bins n+guard+1 .. n+guard+train of the cell under test n.
    """
    half = train + guard
    padded = mirror_pad(x, half)
    windows = sliding_window_view(padded, 2 * half + 1, axis=1)
    return windows[..., :train], windows[..., train + 2 * guard + 1 :]


def window_sums(a: np.ndarray, train: int, guard: int) -> tuple[np.ndarray, np.ndarray]:
    """Sums of ``a`` over the left and right training cells of each bin, by prefix sums.

    ``a`` is [..., bins] (the bin axis last); O(bins) whatever the window, which is what makes
    the CA family and the paper's detector O(L) and O(L D).
    """
    half = train + guard
    pad = [(0, 0)] * (a.ndim - 1) + [(half, half)]
    padded = np.pad(a, pad, mode="reflect")
    c = np.concatenate([np.zeros(a.shape[:-1] + (1,), dtype=a.dtype), np.cumsum(padded, axis=-1)], axis=-1)
    n = a.shape[-1]
    # In padded coordinates the CUT n sits at n + half; its left block is [n, n + train).
    left = c[..., train : train + n] - c[..., :n]
    start_r = half + guard + 1
    right = c[..., start_r + train : start_r + train + n] - c[..., start_r : start_r + n]
    return left, right


def sorted_training_cells(x: np.ndarray, train: int, guard: int) -> np.ndarray:
    """All 2*train training cells of each bin, sorted ascending: [frames, bins, 2*train]."""
    left, right = training_cells(x, train, guard)
    cells = np.concatenate([left, right], axis=-1)
    cells.sort(axis=-1)
    return cells


TINY = 1e-12  # floor for magnitudes that enter a logarithm or a reciprocal
