"""The NLOS tracker (avoid.multipath.tracker): a constant-velocity Kalman filter per track,
M-of-N confirmation on the track, and the opening rule on confirmed tracks heading for an
opening."""

import math

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import NlosTarget, NlosTargets
from avoid.multipath.plan import t_junction_plan
from avoid.multipath.tracker import CvTracker, heading_for, opening_detections, target_of

DT_NS = 100_000_000  # 10 frames/s
STEP = 0.25  # the located cell's side [m]
SIGMA = 0.3  # localisation noise per axis [m]
R = SIGMA**2 + STEP**2 / 12
Q = 0.2  # accel sigma [m/s^2 / sqrt(Hz)]


def _quantise(xy):
    return (np.floor(np.asarray(xy) / STEP) + 0.5) * STEP  # the centre of the located cell


def _walk(rng, n, tracker):
    """A walk drawn from the filter's own model (constant velocity + white acceleration
    of density Q^2), measured as located cells; returns the truth and the tracks."""
    dt = DT_NS * 1e-9
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    q1 = Q**2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    chol = np.linalg.cholesky(q1)
    x = np.array([2.0, 3.0, 1.0, 0.4])  # walking at 1.08 m/s
    truth, tracks = [], []
    for k in range(n):
        if k:
            x = f @ x
            for i in (0, 1):
                w = chol @ rng.standard_normal(2)
                x[i] += w[0]
                x[i + 2] += w[1]
        z = _quantise(x[:2] + SIGMA * rng.standard_normal(2))
        (track,) = tracker.step(k * DT_NS, [z])
        truth.append(x.copy())
        tracks.append((track.state.copy(), track.cov.copy(), track.track_id))
    return truth, tracks


def _tracker(**kw):
    kw.setdefault("accel_sigma_mps2", Q)
    return CvTracker(R, **kw)


class TestFilter:
    def test_a_noisy_straight_walk_converges_and_its_sigma_is_consistent(self):
        # Given 400 independent walks of 60 frames (6 s) drawn from the filter's model, when
        # each is tracked, then at the last frame the position error is well under the raw
        # measurement's, one track followed each walk, and the normalised estimation error
        # squared (2 degrees of freedom) averages 2: the mean of 400 chi-square(2) draws has
        # a standard deviation of sqrt(4 / 400) = 0.1, the tolerance is 3 of them (here 1.88,
        # 2.05, 1.93 on other seeds; with R / 4 in the filter 6.4, with 5 Q 1.58: both fail).
        rng = np.random.default_rng(0)
        nees, err2, vel_err2 = [], [], []
        for _ in range(400):
            # a wide gate: this tests the filter, not the gating (a 3-sigma gate drops 1.1 %
            # of a track's own detections, which then start tracks of their own)
            truth, tracks = _walk(rng, 60, _tracker(gate_sigma=10.0, gate_m=10.0))
            assert len({tid for _, _, tid in tracks}) == 1
            state, cov, _ = tracks[-1]
            e = state[:2] - truth[-1][:2]
            nees.append(float(e @ np.linalg.solve(cov[:2, :2], e)))
            err2.append(float(e @ e) / 2)
            vel_err2.append(float(np.sum((state[2:] - truth[-1][2:]) ** 2)) / 2)
        assert np.mean(nees) == pytest.approx(2.0, abs=3 * math.sqrt(4 / 400))
        assert math.sqrt(np.mean(err2)) < 0.6 * math.sqrt(R)  # filtering beats one cell
        assert math.sqrt(np.mean(vel_err2)) < 0.3  # the velocity is known, to 0.3 m/s

    def test_the_reported_sigma_shrinks_from_the_measurement_noise(self):
        tracker = _tracker()
        (t,) = tracker.step(0, [(1.0, 1.0)])
        assert t.sigma_xy_m == pytest.approx((math.sqrt(R), math.sqrt(R)))
        for k in range(1, 20):
            (t,) = tracker.step(k * DT_NS, [(1.0 + 0.1 * k, 1.0)])
        assert t.sigma_xy_m[0] < 0.7 * math.sqrt(R)
        target = target_of(t, 30.0, 10.0)
        assert target.track_id == t.track_id and target.confirmed
        assert target.vx_mps == pytest.approx(1.0, abs=0.2)
        assert target.sigma_x_m == pytest.approx(t.sigma_xy_m[0])

    def test_bad_parameters_are_refused(self):
        with pytest.raises(InputError, match="confirm_m"):
            CvTracker(R, confirm_m=6, confirm_n=5)
        with pytest.raises(InputError, match="gate_sigma"):
            CvTracker(R, gate_sigma=0.0)


class TestConfirmation:
    def test_a_clutter_detection_that_appears_once_never_confirms(self):
        # Given a walking target and, in frame 3 only, a clutter detection 1.5 m away
        tracker = _tracker(confirm_m=3, confirm_n=5, max_misses=3)
        seen = {}
        for k in range(15):
            meas = [(1.0 + 0.1 * k, 2.0)]
            if k == 3:
                meas.append((1.3, 3.5))
            for t in tracker.step(k * DT_NS, meas):
                seen.setdefault(t.track_id, []).append(t.confirmed)
        # Then the target's track confirms at its third frame and the clutter's never does
        # and is deleted after max_misses frames
        (walk_id,) = [i for i, c in seen.items() if len(c) == 15]
        assert seen[walk_id][:3] == [False, False, True] and all(seen[walk_id][2:])
        (clutter_id,) = [i for i in seen if i != walk_id]
        assert seen[clutter_id] == [False]
        assert [t.track_id for t in tracker.tracks] == [walk_id]

    def test_a_detection_outside_the_gate_starts_its_own_track(self):
        tracker = _tracker(gate_sigma=3.0)
        for k in range(10):
            (t,) = tracker.step(k * DT_NS, [(1.0 + 0.1 * k, 2.0)])
        first = t.track_id
        (jump,) = tracker.step(10 * DT_NS, [(1.0 + 0.1 * 10 + 1.5, 2.0)])  # 1.5 m off
        assert jump.track_id != first and not jump.confirmed
        # and within the gate it would have updated the track
        tracker2 = _tracker(gate_sigma=3.0)
        for k in range(10):
            tracker2.step(k * DT_NS, [(1.0 + 0.1 * k, 2.0)])
        (near,) = tracker2.step(10 * DT_NS, [(1.0 + 0.1 * 10 + 0.2, 2.0)])
        assert near.confirmed and near.track_id == first


PLAN = t_junction_plan()  # radar at (6.8, 0), boresight +y
OPENING = (10.0, 12.0)  # the corner's mouth, seen from the radar
OTHER = (10.0, 18.0)


def _target(x, y, vx, vy, confirmed=True):
    return NlosTarget(x, y, 30.0, 10.0, confirmed, 7, vx, vy, 0.2, 0.2)


def _rule(*targets):
    return opening_detections(
        NlosTargets(1, 0, 0, "mpf", targets), (OPENING, OTHER), 1.5, PLAN, horizon_s=1.5
    )


class TestOpeningRule:
    def test_a_confirmed_track_heading_for_the_opening_raises_it_alone(self):
        # Given a track 2.5 m east of the opening walking west at 1.2 m/s (there in 2.1 s:
        # within 1.5 m of it after 0.8 s), when the rule runs, then the opening's sector gets
        # an obstacle at the opening's range and azimuth, and the other opening none
        (d,) = _rule(_target(12.5, 12.0, -1.2, 0.0))
        rx, ry = PLAN.radar_xy_m
        assert d.range_m == pytest.approx(math.hypot(OPENING[0] - rx, OPENING[1] - ry))
        want = math.atan2(OPENING[1] - ry, OPENING[0] - rx) - PLAN.radar_yaw_rad
        assert d.azimuth_rad == pytest.approx(want)
        assert d.score == pytest.approx(3.0)

    def test_a_track_walking_away_raises_nothing(self):
        # the same place, walking east: near the opening but leaving it
        assert _rule(_target(11.0, 12.0, 1.2, 0.0)) == []

    def test_a_tentative_track_raises_nothing(self):
        assert _rule(_target(12.5, 12.0, -1.2, 0.0, confirmed=False)) == []

    def test_a_track_passing_far_or_too_slow_raises_nothing(self):
        assert _rule(_target(12.5, 15.0, -1.2, 0.0)) == []  # passes 3 m from both
        assert _rule(_target(15.0, 12.0, -1.2, 0.0)) == []  # 5 m away: not within 1.5 s
        # heading north-west for the other opening: that one only
        (d,) = _rule(_target(12.0, 16.0, -1.0, 1.0))
        rx, ry = PLAN.radar_xy_m
        assert d.range_m == pytest.approx(math.hypot(OTHER[0] - rx, OTHER[1] - ry))

    def test_heading_for_uses_the_closest_approach_within_the_horizon(self):
        t = _target(12.0, 13.0, -2.0, 0.0)  # passes 1 m north of the opening after 1 s
        assert heading_for(t, OPENING, 1.5, 1.5) and not heading_for(t, OPENING, 0.9, 1.5)
        assert not heading_for(t, OPENING, 1.5, 0.2)  # at 0.2 s it is still 1.9 m away
