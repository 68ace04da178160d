"""Around the corner in the service: frames in, confirmed NLOS targets and opening obstacles out.

`NlosNode` keeps the complex range bins of the last ``block`` frames of one antenna, removes
fixed echoes by subtracting their mean (a sliding version of `zero_doppler_reject`), and
localises the newest frame with the precomputed MPF (or SLC) bases of a floor plan
(`avoid.multipath.detect`, `avoid.multipath.localize`). A detected local maximum is a
*candidate*; it is *confirmed* once candidates within ``gate_m`` of each other were found in
``confirm_m`` of the last ``confirm_n`` frames (the M-of-N rule of the sector map, here per
target track).

`opening_detections` is the configurable rule that lets the avoidance act on what it cannot
see: a confirmed target within ``radius_m`` of an opening (a doorway, a junction; points of the
plan) becomes an obstacle at the opening's bearing and range from the radar, as a detection in
the radar's own frame, so the sector map treats it as any other (mount, persistence, hold).

The plan's frame is the radar's world: a static or hovering radar at the plan's pose. Frames
follow the convention of `replay.locate` (``z = conj(bins[0])``, Hann-windowed range FFT). The
bases use each cell's M(x, y) of eqs. 18-19 (`plan_bases`); the threshold of a cell is the
generalised chi-square of the window's coloured noise (`cell_threshold`), computed once per
radar config for unit noise and scaled by `estimate_noise_var` of the block's residuals (every
frame of the block minus the block mean: each has the variance of the newest, ``1 - 1/block``
times that before the rejection). Pooling the block matters: one frame's estimate spreads by
about 10 %, which raises the false-alarm rate by about 20 % at 1e-3; the block's, by 3 to 4 %
(the Monte Carlo of ``tests/unit/test_multipath_noise.py``). Consecutive frames share their mean, so their statistics are correlated, which does not
change the rate per frame.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from avoid.errors import InputError
from avoid.frames import Detection, NlosTarget, NlosTargets, RadarConfig, RadarFrame
from avoid.multipath.detect import cell_threshold, mpf_statistic, plan_bases, slc_statistic
from avoid.multipath.localize import localize
from avoid.multipath.received import RangeModel, estimate_noise_var
from avoid.nodes import Node


class NlosNode(Node):
    """Frames -> `NlosTargets` with an M-of-N confirmation (module docstring).

    Parameters
    ----------
    plan : avoid.multipath.plan.Plan
    method : {"mpf", "slc"}
    pfa : float
        False-alarm rate per cell of the threshold.
    block : int
        Frames whose mean is the fixed echo removed from the newest one (>= 2).
    confirm_m, confirm_n : int
        A target is confirmed when found in ``confirm_m`` of the last ``confirm_n`` frames.
    gate_m : float
        Candidates of two frames closer than this are the same target [m].
    n_peaks : int
        Local maxima examined per frame.
    """

    def __init__(
        self,
        plan,
        *,
        method: str = "mpf",
        pfa: float = 1e-3,
        block: int = 8,
        confirm_m: int = 3,
        confirm_n: int = 5,
        gate_m: float = 1.0,
        n_peaks: int = 3,
    ):
        if method not in ("mpf", "slc"):
            raise InputError(f"nlos method must be mpf or slc, got {method!r}")
        if block < 2:
            raise InputError(f"nlos block must be >= 2 frames, got {block}")
        if not 1 <= confirm_m <= confirm_n:
            raise InputError(f"need 1 <= confirm_m <= confirm_n, got {confirm_m}, {confirm_n}")
        self.plan, self.method, self.pfa, self.block = plan, method, float(pfa), int(block)
        self.confirm_m, self.confirm_n, self.gate_m = int(confirm_m), int(confirm_n), gate_m
        self.n_peaks = int(n_peaks)
        self._bases = None
        self._unit_threshold: np.ndarray | None = None
        self._config: RadarConfig | None = None
        self._history: deque[np.ndarray] = deque(maxlen=self.block)
        self._candidates: deque[list[tuple[float, float]]] = deque(maxlen=self.confirm_n)

    def _prepare(self, config: RadarConfig) -> None:

        model = RangeModel.from_radar_config(config, window="hann")
        self._bases = plan_bases(self.plan, model, self.pfa)
        self._unit_threshold = cell_threshold(self._bases, self.pfa, self.method)
        self._config = config
        self._history.clear()
        self._candidates.clear()

    def update(self, frame: RadarFrame, now_ns: int) -> NlosTargets | None:
        """The targets of ``frame``; None until ``block`` frames with bins have arrived."""

        if frame.bins is None:
            return None
        if (
            self._config is None
            or frame.config.n_samples != self._config.n_samples
            or frame.config.range_resolution_m != self._config.range_resolution_m
        ):
            self._prepare(frame.config)
        self._history.append(np.conj(np.asarray(frame.bins[0], dtype=np.complex128)))
        if len(self._history) < self.block:
            return None
        stack = np.stack(self._history)
        residuals = stack - stack.mean(axis=0)
        z = residuals[-1]
        statistic = mpf_statistic if self.method == "mpf" else slc_statistic
        noise_var = estimate_noise_var(residuals)  # the block's: 8x the samples of z's
        loc = localize(
            statistic(self._bases, z),
            self._unit_threshold * noise_var,
            self._bases,
            n_peaks=self.n_peaks,
        )
        found = [p for p in loc.peaks if p.detected]
        self._candidates.append([(p.x_m, p.y_m) for p in found])
        targets = tuple(
            NlosTarget(p.x_m, p.y_m, p.t_level, p.threshold, self._confirmed(p.x_m, p.y_m))
            for p in found
        )
        return NlosTargets(frame.seq, frame.t_sample_ns, now_ns, self.method, targets)

    def _confirmed(self, x: float, y: float) -> bool:
        hits = sum(
            any(math.hypot(x - cx, y - cy) <= self.gate_m for cx, cy in frame)
            for frame in self._candidates
        )
        return hits >= self.confirm_m


def opening_detections(targets: NlosTargets, openings_m, radius_m: float, plan) -> list[Detection]:
    """Obstacles of the opening rule (module docstring) as radar-frame detections.

    Parameters
    ----------
    targets : NlosTargets
    openings_m : sequence of (x, y)
        Openings in the plan frame [m].
    radius_m : float
        A confirmed target this close to an opening puts an obstacle there [m].
    plan : Plan
        Its radar position and boresight turn plan positions into range and azimuth.

    Returns
    -------
    list of Detection
        One per opening with a confirmed target near it: range and azimuth of the opening
        from the radar (azimuth from the boresight, positive from +x toward +y of the plan,
        the radar frame's clockwise convention), score = the target's T / threshold.
    """
    out = []
    rx, ry = plan.radar_xy_m
    for ox, oy in openings_m:
        near = [
            t
            for t in targets.targets
            if t.confirmed and math.hypot(t.x_m - ox, t.y_m - oy) <= radius_m
        ]
        if not near:
            continue
        best = max(near, key=lambda t: t.t_level / t.threshold)
        az = math.atan2(oy - ry, ox - rx) - plan.radar_yaw_rad
        az = (az + math.pi) % (2 * math.pi) - math.pi
        out.append(
            Detection(0, math.hypot(ox - rx, oy - ry), az, best.t_level / best.threshold, 1.0)
        )
    return out
