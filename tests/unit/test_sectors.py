"""Sector map: geometry, ground rejection, M-of-N and hold, bad input (avoid/sectors.py)."""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import Detection, Detections, Mount, RadarConfig, VehicleState
from avoid.sectors import (
    SectorMapper,
    SectorParams,
    fov_sectors,
    ground_mask,
    m_of_n_probability,
    project_detections,
    sector_index,
    sector_ranges,
)

RANGE_TOL_M = 1e-6
PERIOD_NS = 100_000_000  # 10 Hz cycles
NO_PERSISTENCE = dict(confirm_m=1, confirm_n=1, hold_s=0.0)


def cfg(radar_id="front", yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0, position_m=(0.0, 0.0, 0.0)):
    mount = Mount(np.deg2rad(yaw_deg), np.deg2rad(pitch_deg), np.deg2rad(roll_deg), position_m)
    return RadarConfig(radar_id=radar_id, mount=mount)


def dets(radar_id, points, t_ns=0, seq=0):
    """Detections of ``points`` = [(range_m, azimuth_deg), ...] (azimuth may be nan)."""
    ds = tuple(Detection(10, float(r), float(np.deg2rad(a)), 1.0, 1.0) for r, a in points)
    return Detections(radar_id, seq, t_ns, t_ns, "safa", ds)


def vehicle(roll_deg=0.0, pitch_deg=0.0, altitude_agl_m=None):
    return VehicleState(0, 0, 0, np.deg2rad(roll_deg), np.deg2rad(pitch_deg), 0.0, altitude_agl_m)


def one_cycle(configs, detections, params=SectorParams(**NO_PERSISTENCE), veh=None, now_ns=5):
    mapper = SectorMapper(params)
    by_id = {c.radar_id: c for c in configs}
    return mapper.update({d.radar_id: d for d in detections}, by_id, veh, now_ns).distances_m


class TestSectorBinning:
    def test_sectors_are_centred_on_multiples_of_the_increment(self):
        # Given bearings either side of the half-increment edges (OBSTACLE_DISTANCE element j
        # is centred on j * 5 deg for ArduPilot and PX4)
        b = np.deg2rad([0.0, 2.49, 2.51, 12.0, 12.6, 90.0, 179.9, -2.51, 357.6])
        # Then
        assert sector_index(b).tolist() == [0, 0, 1, 2, 3, 18, 36, 71, 0]

    def test_offset_and_partial_map(self):
        b = np.deg2rad([-30.0, 0.0, 40.0])
        idx = sector_index(
            b, n_sectors=7, increment_rad=np.deg2rad(10.0), angle_offset_rad=np.deg2rad(-30.0)
        )
        assert idx.tolist() == [0, 3, -1]

    def test_sector_ranges_min_per_sector_vectorised(self):
        rng = np.random.default_rng(7)
        b = rng.uniform(-np.pi, np.pi, 5000)
        r = rng.uniform(0.5, 15.0, 5000)
        out = sector_ranges(b, r)
        idx = sector_index(b)
        for s in (0, 17, 71):
            assert out[s] == pytest.approx(r[idx == s].min())
        assert np.all(np.isfinite(out))
        assert np.all(np.isinf(sector_ranges([], [])))

    def test_sector_ranges_rejects_nan(self):
        with pytest.raises(InputError, match="NaN bearing or range"):
            sector_ranges([0.0], [np.nan])


class TestGeometry:
    def test_forward_radar_azimuth_12_deg_lands_in_sector_2(self):
        # Given a forward radar and one obstacle at 5 m, azimuth +12 deg
        d = one_cycle([cfg()], [dets("front", [(5.0, 12.0)])])
        # Then sector 2 holds 5 m, the rest of the +-60 deg fov is free, the back is not seen
        assert d[2] == pytest.approx(5.0, abs=RANGE_TOL_M)
        free = [s for s in list(range(0, 13)) + list(range(60, 72)) if s != 2]
        assert np.all(np.isinf(d[free]))
        assert np.all(np.isnan(d[13:60]))

    def test_right_facing_radar_maps_azimuth_0_to_sector_18(self):
        d = one_cycle([cfg("right", yaw_deg=90.0)], [dets("right", [(3.0, 0.0)])])
        assert d[18] == pytest.approx(3.0, abs=RANGE_TOL_M)
        assert np.all(np.isinf(d[6:31][np.arange(25) != 12]))
        assert np.isnan(d[0]) and np.isnan(d[36])

    def test_front_and_back_radars_leave_the_sides_unseen(self):
        # Given radars facing 0 and 180 deg with +-60 deg fov, and nothing detected
        configs = [cfg("front"), cfg("back", yaw_deg=180.0)]
        d = one_cycle(configs, [dets("front", []), dets("back", [(4.0, 0.0)])])
        # Then 300..60 deg and 120..240 deg are seen, the sectors between are nan
        assert d[36] == pytest.approx(4.0, abs=RANGE_TOL_M)
        assert np.all(np.isnan(d[13:24])) and np.all(np.isnan(d[49:60]))
        seen = np.r_[0:13, 24:36, 37:49, 60:72]
        assert np.all(np.isinf(d[seen]))

    def test_radar_without_a_message_sees_nothing(self):
        configs = [cfg("front"), cfg("back", yaw_deg=180.0)]
        d = one_cycle(configs, [dets("front", [])])
        assert np.all(np.isnan(d[24:49]))

    def test_vehicle_pitch_gives_r_cos_pitch(self):
        # Given a forward radar and the vehicle pitched 20 deg nose down (accelerating)
        veh = vehicle(pitch_deg=-20.0, altitude_agl_m=5.0)
        d = one_cycle([cfg()], [dets("front", [(6.0, 0.0)])], veh=veh)
        # Then the obstacle's horizontal range is r cos(pitch)
        assert d[0] == pytest.approx(6.0 * np.cos(np.deg2rad(20.0)), abs=RANGE_TOL_M)

    def test_vehicle_roll_shortens_a_side_radar(self):
        veh = vehicle(roll_deg=15.0, altitude_agl_m=5.0)
        d = one_cycle([cfg("right", yaw_deg=90.0)], [dets("right", [(6.0, 0.0)])], veh=veh)
        assert d[18] == pytest.approx(6.0 * np.cos(np.deg2rad(15.0)), abs=RANGE_TOL_M)

    def test_vehicle_pitch_cancels_mount_pitch(self):
        h, b, z = project_detections(
            [5.0], [0.3], Mount(pitch_rad=np.deg2rad(-10.0)), 0.0, np.deg2rad(10.0)
        )
        assert h[0] == pytest.approx(5.0, abs=RANGE_TOL_M)
        assert b[0] == pytest.approx(0.3, abs=1e-9)
        assert z[0] == pytest.approx(0.0, abs=RANGE_TOL_M)

    def test_pitched_radar_azimuth_and_height(self):
        # boresight pitched down 30 deg, azimuth 90 deg in its plane: still horizontal, right
        h, b, z = project_detections([2.0], [np.pi / 2], Mount(pitch_rad=np.deg2rad(-30.0)))
        assert (h[0], b[0], z[0]) == pytest.approx((2.0, np.pi / 2, 0.0), abs=RANGE_TOL_M)

    def test_mount_position_is_added(self):
        # Given a forward radar 0.3 m ahead of and 0.2 m right of the vehicle origin
        c = cfg(position_m=(0.3, 0.2, 0.0))
        h, b, _ = project_detections([4.0], [0.0], c.mount)
        assert h[0] == pytest.approx(np.hypot(4.3, 0.2), abs=RANGE_TOL_M)
        assert b[0] == pytest.approx(np.arctan2(0.2, 4.3), abs=1e-9)

    def test_fov_of_a_pitched_radar_is_wider_in_bearing(self):
        # a +-60 deg fan pitched down 60 deg spans atan2(sin 60, cos 60 cos 60) = 73.9 deg
        seen = fov_sectors(Mount(pitch_rad=np.deg2rad(-60.0)), np.deg2rad(60.0))
        assert seen[14] and not seen[15]

    def test_fov_override(self):
        p = SectorParams(fov_rad_by_radar={"front": np.deg2rad(20.0)}, **NO_PERSISTENCE)
        d = one_cycle([cfg()], [dets("front", [])], params=p)
        assert np.all(np.isinf(d[np.r_[0:5, 68:72]])) and np.isnan(d[5]) and np.isnan(d[67])


class TestGroundRejection:
    # Given a radar pitched 30 deg down at 1.5 m above the floor: its boresight meets the
    # floor at 1.5 / sin(30 deg) = 3.0 m
    PITCH_DEG, ALT_M = -30.0, 1.5
    FLOOR_RANGE_M = ALT_M / np.sin(np.deg2rad(30.0))

    def map_of(self, ranges_m, altitude_agl_m, **kw):
        c = cfg(pitch_deg=self.PITCH_DEG)
        p = SectorParams(ground_margin_m=0.2, **NO_PERSISTENCE, **kw)
        veh = vehicle(altitude_agl_m=altitude_agl_m)
        return one_cycle([c], [dets("front", [(r, 0.0) for r in ranges_m])], params=p, veh=veh)

    def test_floor_at_the_boresight_range_is_rejected(self):
        d = self.map_of([self.FLOOR_RANGE_M], self.ALT_M)
        assert np.isinf(d[0])

    def test_floor_within_the_margin_is_rejected(self):
        # 0.1 m above the floor (range error of a bin) is still floor with a 0.2 m margin
        r = (self.ALT_M - 0.1) / np.sin(np.deg2rad(30.0))
        assert np.isinf(self.map_of([r], self.ALT_M)[0])

    def test_obstacle_above_the_margin_is_kept(self):
        # 2.0 m slant: 1.0 m below the vehicle, 0.5 m above the floor
        d = self.map_of([2.0], self.ALT_M)
        assert d[0] == pytest.approx(2.0 * np.cos(np.deg2rad(30.0)), abs=RANGE_TOL_M)

    def test_ground_rejection_off_keeps_the_floor(self):
        d = self.map_of([self.FLOOR_RANGE_M], self.ALT_M, ground_reject=False)
        assert d[0] == pytest.approx(self.FLOOR_RANGE_M * np.cos(np.deg2rad(30.0)), abs=1e-6)

    def test_vehicle_pitch_up_lifts_the_beam_off_the_floor(self):
        # the same echo with the vehicle pitched 30 deg nose up is level: kept
        c = cfg(pitch_deg=self.PITCH_DEG)
        veh = vehicle(pitch_deg=30.0, altitude_agl_m=self.ALT_M)
        d = one_cycle([c], [dets("front", [(3.0, 0.0)])], veh=veh)
        assert d[0] == pytest.approx(3.0, abs=RANGE_TOL_M)

    def test_without_altitude_the_drop_rule_applies(self):
        # no altitude: ground when >= 1.0 m below the vehicle (no_agl_min_drop_m)
        d = self.map_of([self.FLOOR_RANGE_M, 1.6], None, no_agl_min_drop_m=1.0)
        assert d[0] == pytest.approx(1.6 * np.cos(np.deg2rad(30.0)), abs=RANGE_TOL_M)
        # and without a vehicle state at all (level assumed, altitude unknown)
        c = cfg(pitch_deg=self.PITCH_DEG)
        p = SectorParams(no_agl_min_drop_m=1.0, **NO_PERSISTENCE)
        d = one_cycle([c], [dets("front", [(self.FLOOR_RANGE_M, 0.0)])], params=p)
        assert np.isinf(d[0])

    def test_without_altitude_nothing_is_rejected_by_default(self):
        d = self.map_of([self.FLOOR_RANGE_M], None)
        assert d[0] == pytest.approx(self.FLOOR_RANGE_M * np.cos(np.deg2rad(30.0)), abs=1e-6)

    def test_without_altitude_the_depression_rule_applies(self):
        p = dict(no_agl_min_drop_m=None, no_agl_max_depression_rad=np.deg2rad(20.0))
        assert np.isinf(self.map_of([0.5], None, **p)[0])  # 30 deg below the horizontal
        # a level radar's echo is 0 deg below the horizontal: kept
        veh = vehicle()
        params = SectorParams(**p, **NO_PERSISTENCE)
        d = one_cycle([cfg()], [dets("front", [(5.0, 0.0)])], params, veh)
        assert d[0] == pytest.approx(5.0, abs=RANGE_TOL_M)

    def test_without_altitude_and_rules_off_nothing_is_ground(self):
        p = SectorParams(no_agl_min_drop_m=None, no_agl_max_depression_rad=None)
        assert not ground_mask([1.0], [-5.0], None, p).any()
        assert ground_mask([1.0], [-5.0], 6.0, p).tolist() == [False]
        assert ground_mask([1.0], [-5.0], 5.1, p).tolist() == [True]


class TestNanAzimuth:
    def test_spread_over_the_fov(self):
        # Given a right-facing radar without antenna data and an echo at 4 m
        d = one_cycle([cfg("right", yaw_deg=90.0)], [dets("right", [(4.0, np.nan)])])
        # Then every sector of its fov (30..150 deg) holds 4 m
        assert np.allclose(d[6:31], 4.0, atol=RANGE_TOL_M)
        assert np.isnan(d[5]) and np.isnan(d[31])

    def test_spread_is_ground_tested_per_azimuth(self):
        # pitched 30 deg down at 1.5 m: on the boresight a 3 m echo is the floor; at +-60 deg
        # azimuth it is only 3 cos(60) sin(30) = 0.75 m below the vehicle: kept there, at
        # bearing atan2(sin 60, cos 60 cos 30) = +-63.4 deg (sectors 13 and 59)
        c = cfg(pitch_deg=-30.0)
        veh = vehicle(altitude_agl_m=1.5)
        d = one_cycle([c], [dets("front", [(3.0, np.nan)])], veh=veh)
        assert np.all(np.isinf(d[np.r_[0:6, 67:72]]))
        c60, s60, c30 = np.cos(np.pi / 3), np.sin(np.pi / 3), np.cos(np.pi / 6)
        edge_m = 3.0 * np.hypot(c60 * c30, s60)  # horizontal range at azimuth +-60 deg
        for s in (13, 59):  # the minimum over the azimuths that fall in the sector
            assert 3.0 * c30 < d[s] <= edge_m + RANGE_TOL_M

    def test_boresight_choice(self):
        p = SectorParams(nan_azimuth="boresight", **NO_PERSISTENCE)
        d = one_cycle([cfg("right", yaw_deg=90.0)], [dets("right", [(4.0, np.nan)])], params=p)
        assert d[18] == pytest.approx(4.0, abs=RANGE_TOL_M)
        assert np.isinf(d[17]) and np.isinf(d[19])


class TestMinAndRange:
    def test_min_per_sector_among_obstacles_and_radars(self):
        # Given two radars that both see the nose sector, and several obstacles
        configs = [cfg("a", yaw_deg=-30.0), cfg("b", yaw_deg=30.0)]
        d = one_cycle(
            configs,
            [dets("a", [(7.0, 30.0), (5.0, 31.0), (9.0, 0.0)]), dets("b", [(6.0, -30.0)])],
        )
        # Then each sector keeps its nearest obstacle
        assert d[0] == pytest.approx(5.0, abs=RANGE_TOL_M)
        assert d[66] == pytest.approx(9.0, abs=RANGE_TOL_M)

    def test_beyond_max_range_ignored(self):
        p = SectorParams(max_range_m=10.0, **NO_PERSISTENCE)
        d = one_cycle([cfg()], [dets("front", [(10.5, 0.0), (9.5, 20.0)])], params=p)
        assert np.isinf(d[0]) and d[4] == pytest.approx(9.5, abs=RANGE_TOL_M)

    def test_map_max_range_is_the_shortest_radar(self):
        mapper = SectorMapper(SectorParams(max_range_m=50.0))
        c = cfg()
        out = mapper.update(
            {"front": dets("front", [(c.max_range_m + 1.0, 0.0)])}, {"front": c}, None, 0
        )
        assert out.max_range_m == pytest.approx(c.max_range_m)
        assert np.isinf(out.distances_m[0])

    def test_below_min_range_ignored(self):
        p = SectorParams(min_range_m=0.3, **NO_PERSISTENCE)
        d = one_cycle([cfg()], [dets("front", [(0.2, 0.0)])], params=p)
        assert np.isinf(d[0])


class TestStamps:
    def test_seq_and_stamps(self):
        mapper = SectorMapper()
        configs = {"a": cfg("a"), "b": cfg("b", yaw_deg=180.0)}
        m0 = mapper.update({"a": dets("a", [], 1000), "b": dets("b", [], 1500)}, configs, None, 9)
        m1 = mapper.update({"a": dets("a", [], 2000)}, configs, None, 19)
        m2 = mapper.update({}, configs, None, 29)
        assert (m0.seq, m1.seq, m2.seq) == (0, 1, 2)
        assert (m0.t_sample_ns, m1.t_sample_ns, m2.t_sample_ns) == (1500, 2000, 2000)
        assert (m0.t_publish_ns, m1.t_publish_ns, m2.t_publish_ns) == (9, 19, 29)
        assert np.all(np.isnan(m2.distances_m))
        assert m0.increment_rad == pytest.approx(np.deg2rad(5.0)) and m0.angle_offset_rad == 0.0


def run_cycles(mapper, hits_per_cycle, radar="front", range_m=4.0, azimuth_deg=0.0):
    """One update per cycle, PERIOD_NS apart; a cycle with a hit has one obstacle."""
    c = {radar: cfg(radar)}
    out = []
    for k, hit in enumerate(hits_per_cycle):
        points = [(range_m, azimuth_deg)] if hit else []
        m = mapper.update({radar: dets(radar, points, k * PERIOD_NS, k)}, c, None, k * PERIOD_NS)
        out.append(m.distances_m[0])
    return np.array(out)


class TestPersistence:
    def test_single_frame_false_alarm_not_reported_with_2_of_3(self):
        mapper = SectorMapper(SectorParams(confirm_m=2, confirm_n=3, hold_s=0.0))
        d = run_cycles(mapper, [0, 1, 0, 0, 0, 1, 0, 0])
        assert np.all(np.isinf(d))

    def test_persistent_target_reported_from_the_second_frame(self):
        mapper = SectorMapper(SectorParams(confirm_m=2, confirm_n=3, hold_s=0.0))
        d = run_cycles(mapper, [1, 1, 1, 1])
        assert np.isinf(d[0])
        assert np.allclose(d[1:], 4.0, atol=RANGE_TOL_M)

    def test_two_hits_in_three_with_a_gap_confirm(self):
        mapper = SectorMapper(SectorParams(confirm_m=2, confirm_n=3, hold_s=0.0))
        d = run_cycles(mapper, [1, 0, 1, 0, 0])
        # window of cycle 2 = hits at 0 and 2 (2 of 3): occupied; of cycle 3 = 1 of 3: free
        assert np.isinf(d[0]) and np.isinf(d[1]) and d[2] == pytest.approx(4.0)
        assert np.isinf(d[3]) and np.isinf(d[4])

    def test_hold_then_free(self):
        # Given 1-of-1 confirmation and a 0.25 s hold at 10 Hz: hits at t = 0, 0.1, 0.2 s
        mapper = SectorMapper(SectorParams(confirm_m=1, confirm_n=1, hold_s=0.25))
        d = run_cycles(mapper, [1, 1, 1, 0, 0, 0, 0])
        # Then the sector stays at 4 m until 0.2 + 0.25 s (t = 0.3, 0.4) and is free at 0.5 s
        assert np.allclose(d[:5], 4.0, atol=RANGE_TOL_M)
        assert np.isinf(d[5]) and np.isinf(d[6])

    def test_hold_keeps_the_last_confirmed_range(self):
        mapper = SectorMapper(SectorParams(confirm_m=1, confirm_n=1, hold_s=0.25))
        c = {"front": cfg()}
        for k, r in enumerate([5.0, 4.0, 3.0]):
            mapper.update({"front": dets("front", [(r, 0.0)], k * PERIOD_NS)}, c, None, 0)
        m = mapper.update({"front": dets("front", [], 3 * PERIOD_NS)}, c, None, 0)
        assert m.distances_m[0] == pytest.approx(3.0, abs=RANGE_TOL_M)

    def test_hold_with_2_of_3_lasts_max_of_hold_and_window(self):
        # 2-of-3 keeps a vanished target 1 cycle by the window; hold 0.25 s takes over after
        mapper = SectorMapper(SectorParams(confirm_m=2, confirm_n=3, hold_s=0.25))
        d = run_cycles(mapper, [1, 1, 1, 1, 1, 0, 0, 0])  # last hit at t = 0.4 s
        assert np.allclose(d[1:7], 4.0, atol=RANGE_TOL_M)  # up to t = 0.6 <= 0.65
        assert np.isinf(d[7])

    def test_hold_survives_leaving_the_fov_as_held_range(self):
        mapper = SectorMapper(SectorParams(confirm_m=1, confirm_n=1, hold_s=0.25))
        c = {"front": cfg()}
        mapper.update({"front": dets("front", [(4.0, 0.0)], 0)}, c, None, 0)
        m = mapper.update({}, c, None, 1)
        assert m.distances_m[0] == pytest.approx(4.0) and np.isnan(m.distances_m[36])

    @pytest.mark.parametrize("p_hit, m, n", [(0.2, 2, 3), (0.3, 3, 5), (0.1, 1, 2)])
    def test_m_of_n_false_alarm_matches_a_monte_carlo_of_the_mapper(self, p_hit, m, n):
        # Given an all-round radar and, in every sector and cycle, an independent false hit
        # with probability p_hit, hold 0
        rng = np.random.default_rng(2024 + m * 10 + n)
        params = SectorParams(
            confirm_m=m, confirm_n=n, hold_s=0.0, fov_rad_by_radar={"omni": np.pi}
        )
        c = {"omni": cfg("omni")}
        centres_deg = np.arange(72) * 5.0
        trials, occupied = 300, 0
        for _ in range(trials):
            mapper = SectorMapper(params)
            for k in range(n):
                hit = rng.random(72) < p_hit
                points = [(3.0, a) for a in centres_deg[hit]]
                out = mapper.update({"omni": dets("omni", points, k * PERIOD_NS)}, c, None, 0)
            # When the window is full, count the occupied sectors (72 independent sectors)
            occupied += int(np.isfinite(out.distances_m).sum())
        samples = trials * 72
        expected = m_of_n_probability(p_hit, m, n)
        standard_error = np.sqrt(expected * (1 - expected) / samples)
        # Then the mapper's false-alarm rate is the binomial tail within 3 standard errors
        assert abs(occupied / samples - expected) < 3 * standard_error

    def test_m_of_n_probability_values(self):
        assert m_of_n_probability(1e-3, 2, 3) == pytest.approx(3 * 1e-6 * 0.999 + 1e-9)
        assert m_of_n_probability(0.3, 1, 1) == pytest.approx(0.3)
        with pytest.raises(InputError, match="confirm_m <= confirm_n"):
            m_of_n_probability(0.1, 3, 2)


class TestBadInput:
    def test_nan_range(self):
        with pytest.raises(InputError, match="range_m must be finite"):
            one_cycle([cfg()], [dets("front", [(np.nan, 0.0)])])

    def test_negative_range(self):
        with pytest.raises(InputError, match=r"radar 'front' seq 0: range_m"):
            one_cycle([cfg()], [dets("front", [(-1.0, 0.0)])])

    def test_inf_azimuth(self):
        with pytest.raises(InputError, match="azimuth_rad must be finite or NaN"):
            one_cycle([cfg()], [dets("front", [(1.0, np.inf)])])

    def test_detections_under_the_wrong_key(self):
        mapper = SectorMapper()
        with pytest.raises(InputError, match="detections_by_radar\\['b'\\] holds .* 'a'"):
            mapper.update({"b": dets("a", [])}, {"a": cfg("a"), "b": cfg("b")}, None, 0)

    def test_detections_without_config(self):
        with pytest.raises(InputError, match="no config for it \\(configured: front\\)"):
            SectorMapper().update({"rear": dets("rear", [])}, {"front": cfg()}, None, 0)

    def test_config_under_the_wrong_key(self):
        with pytest.raises(InputError, match="radar_configs\\['x'\\] is the config"):
            SectorMapper().update({}, {"x": cfg("front")}, None, 0)

    def test_bad_vehicle(self):
        with pytest.raises(InputError, match="attitude must be finite"):
            one_cycle([cfg()], [dets("front", [])], veh=vehicle(pitch_deg=np.nan))
        with pytest.raises(InputError, match="altitude_agl_m must be >= 0"):
            one_cycle([cfg()], [dets("front", [])], veh=vehicle(altitude_agl_m=-1.0))

    def test_time_going_backwards(self):
        mapper = SectorMapper()
        c = {"front": cfg()}
        mapper.update({"front": dets("front", [], 2000)}, c, None, 0)
        with pytest.raises(InputError, match="went backwards"):
            mapper.update({"front": dets("front", [], 1000)}, c, None, 0)
        mapper.reset()
        assert mapper.update({"front": dets("front", [], 1000)}, c, None, 0).seq == 0

    def test_float_now(self):
        with pytest.raises(InputError, match="now_ns must be integer"):
            SectorMapper().update({}, {}, None, 1.5)

    @pytest.mark.parametrize(
        "kw, match",
        [
            (dict(min_range_m=-1.0), "min_range_m must be >= 0"),
            (dict(max_range_m=0.05), "max_range_m must be finite and > min_range_m"),
            (dict(hold_s=-0.1), "hold_s must be >= 0"),
            (dict(confirm_m=0), "confirm_m must be an integer >= 1"),
            (dict(confirm_m=3, confirm_n=2), "confirm_n must be an integer >= confirm_m"),
            (dict(ground_margin_m=-0.1), "ground_margin_m must be >= 0"),
            (dict(no_agl_min_drop_m=-1.0), "no_agl_min_drop_m must be >= 0"),
            (dict(no_agl_max_depression_rad=-0.1), "no_agl_max_depression_rad"),
            (dict(fov_rad=0.0), "fov_rad of default must be in"),
            (dict(fov_rad_by_radar={"r": 4.0}), "fov_rad of r must be in"),
            (dict(n_sectors=0), "n_sectors must be a positive integer"),
            (dict(increment_rad=-0.1), "increment_rad must be > 0"),
            (dict(n_sectors=73), "exceed 360 deg"),
            (dict(nan_azimuth="ignore"), "nan_azimuth must be one of spread, boresight"),
        ],
    )
    def test_bad_params(self, kw, match):
        with pytest.raises(InputError, match=match):
            SectorParams(**kw)

    def test_projection_shape_mismatch(self):
        with pytest.raises(InputError, match="must have one shape"):
            project_detections([1.0, 2.0], [0.0], Mount())
