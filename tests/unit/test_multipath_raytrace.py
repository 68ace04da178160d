"""Ray tracing of floor plans against hand-computed image constructions
(avoid.multipath.raytrace)."""

import math
import time
from dataclasses import replace

import numpy as np
import pytest

from avoid.frames import SPEED_OF_LIGHT_M_S
from avoid.multipath.images import Wall, leg_geometry, mirror_points
from avoid.multipath.plan import Plan, estimate_bytes, t_junction_plan
from avoid.multipath.raytrace import (
    leg_sequences,
    reachable_sequences,
    table_nbytes,
    trace_grid,
    trace_points,
)
from radar_driver.sim.dataset import plan_of_scene
from radar_driver.source import make_source

LOSS = 10 ** (-3.0 / 20.0)  # 3 dB per reflection, as amplitude


def _plan(walls, radar=(0.0, 0.0), **kw):
    return Plan(tuple(walls), radar, (-0.5, -0.5), (0.5, 0.5), 0.5, **kw)


def _find(table, cell, out, back):
    """Index of the path of ``cell`` through ``out`` / ``back`` walls, in either order of a
    reciprocal pair, or None."""
    for p in table.paths(cell):
        legs = (p["out_walls"], p["back_walls"][::-1])  # both legs in radar-first order
        want = (tuple(out), tuple(back)[::-1])
        if legs == want or legs == want[::-1]:
            return p
    return None


class TestSequences:
    def test_consecutive_walls_differ(self):
        seqs = leg_sequences(3, 3)
        assert len(seqs) == 1 + 3 + 6 + 12
        assert all(a != b for s in seqs for a, b in zip(s, s[1:]))
        assert (0, 1, 0) in seqs and (0, 0) not in seqs


class TestOneWall:
    # Given a wall along y = 2 and the radar at the origin, when the target is at (4, 0),
    # then the one-bounce leg is the distance from the mirrored radar (0, 4) to the target.
    WALL = Wall((-10.0, 2.0), (10.0, 2.0))

    def test_single_bounce_delay_is_distance_to_mirrored_radar(self):
        tgt = np.array([4.0, 0.0])
        image = mirror_points(np.zeros(2), self.WALL.start_m, self.WALL.end_m)
        np.testing.assert_allclose(image, [0.0, 4.0])
        t = trace_points(_plan([self.WALL]), [tgt])
        p = _find(t, 0, (0,), ())
        one_leg = np.hypot(*(tgt - image))
        assert p["length_m"] == pytest.approx(4.0 + one_leg)
        assert p["delay_s"] == pytest.approx((4.0 + one_leg) / SPEED_OF_LIGHT_M_S)
        assert p["n_reflections"] == 1 and p["multiplicity"] == 2  # out-via-wall = back-via
        # section II: amplitude 1 / (R_out R_back), 3 dB per reflection, x2 reciprocal pair
        assert p["gain"] == pytest.approx(2 * LOSS / (4.0 * one_leg))
        both = _find(t, 0, (0,), (0,))
        assert both["length_m"] == pytest.approx(2 * one_leg)
        assert both["gain"] == pytest.approx(LOSS**2 / one_leg**2)
        assert both["multiplicity"] == 1
        direct = _find(t, 0, (), ())
        assert direct["length_m"] == pytest.approx(8.0) and direct["gain"] == pytest.approx(1 / 16)
        assert t.count[0] == 3  # nothing else with one wall

    def test_sorted_by_gain_and_padded(self):
        t = trace_points(_plan([self.WALL]), [[4.0, 0.0], [1.0, 5.0]])
        assert t.count.tolist() == [3, 0]  # (1, 5) is behind the wall: no path at all
        assert np.all(np.diff(t.gain[0]) <= 0)
        assert np.isnan(t.length_m[1]).all() and (t.gain[1] == 0).all()
        assert (t.out_walls[1] == -1).all()

    def test_reflection_off_the_finite_segment_is_invalid(self):
        short = Wall((5.0, 2.0), (8.0, 2.0))  # the reflection point (2, 2) misses it
        t = trace_points(_plan([short]), [[4.0, 0.0]])
        assert t.count[0] == 1 and t.n_reflections[0, 0] == 0

    def test_field_of_view(self):
        # looking along +x with a 60 deg beam: the leg toward the wall leaves at 45 deg
        t = trace_points(_plan([self.WALL], fov_rad=math.radians(60)), [[4.0, 0.0]])
        assert t.count[0] == 1
        t = trace_points(_plan([self.WALL], fov_rad=math.radians(100)), [[4.0, 0.0]])
        assert t.count[0] == 3
        one = t.n_reflections[0] == 1
        got = sorted([t.departure_az_rad[0, one][0], t.arrival_az_rad[0, one][0]])
        assert got == [pytest.approx(0.0), pytest.approx(math.pi / 4)]


class TestCorner:
    # Given two walls meeting at the corner (5, 5): A along x = 5, B along y = 5, the radar
    # at the origin and the target at (1, 2), when the leg bounces on A then B, then its
    # length is the distance from the double image (10, 10) to the target.
    A = Wall((5.0, -5.0), (5.0, 5.0), "A")
    B = Wall((-5.0, 5.0), (5.0, 5.0), "B")

    def test_double_bounce_matches_image_construction(self):
        plan = _plan([self.A, self.B])
        tgt = np.array([1.0, 2.0])
        img_a = mirror_points(np.zeros(2), self.A.start_m, self.A.end_m)
        img_ab = mirror_points(img_a, self.B.start_m, self.B.end_m)
        np.testing.assert_allclose(img_ab, [10.0, 10.0])
        t = trace_points(plan, [tgt], max_paths=64)
        p = _find(t, 0, (0, 1), ())
        assert p is not None
        leg = np.hypot(*(tgt - img_ab))
        assert p["length_m"] == pytest.approx(leg + np.hypot(*tgt))
        assert p["n_reflections"] == 2
        assert p["gain"] == pytest.approx(2 * LOSS**2 / (leg * np.hypot(*tgt)))
        # the unfolded line crosses B at x = 4.375 (on B) and, folded back, A at y = 4.44
        s = (img_ab[1] - 5.0) / (img_ab[1] - tgt[1])
        on_b = img_ab + s * (tgt - img_ab)
        assert on_b[0] == pytest.approx(4.375)
        # the other order (B then A) would hit A's line at y = 5.56, off the wall: no path
        assert _find(t, 0, (1, 0), ()) is None
        # mixed path radar -> A -> target -> B -> radar
        m = _find(t, 0, (0,), (1,))
        la = np.hypot(*(tgt - img_a))
        lb = np.hypot(*(tgt - mirror_points(np.zeros(2), self.B.start_m, self.B.end_m)))
        assert m["length_m"] == pytest.approx(la + lb)
        assert m["multiplicity"] == 2 and m["n_reflections"] == 2

    def test_more_bounces_per_leg(self):
        # a corridor of two long parallel walls: legs top-bottom-top exist with 3 bounces
        top, bottom = Wall((-30.0, 2.0), (30.0, 2.0)), Wall((-30.0, -3.0), (30.0, -3.0))
        t2 = trace_points(_plan([top, bottom]), [[12.0, 0.0]], max_paths=500)
        t3 = trace_points(_plan([top, bottom], max_bounces=3), [[12.0, 0.0]], max_paths=500)
        assert t2.n_reflections.max() == 4 and t3.n_reflections.max() == 6
        p = _find(t3, 0, (0, 1, 0), ())
        img = np.zeros(2)
        for w in (top, bottom, top):  # the image of the radar through the walls in turn
            img = mirror_points(img, w.start_m, w.end_m)
        np.testing.assert_allclose(img, [0.0, 14.0])
        assert p["length_m"] == pytest.approx(np.hypot(*(np.array([12.0, 0.0]) - img)) + 12.0)


class TestOcclusion:
    def test_occluded_path_is_removed(self):
        # Given the wall y = 2 and a blocker x = 3, y in [0.5, 1.9], when the target is at
        # (4, 0), then the reflected sub-segment (2, 2) -> (4, 0) crosses the blocker at
        # (3, 1): every path through the wall is removed, the direct path (y = 0) stays.
        top = Wall((-10.0, 2.0), (10.0, 2.0))
        blocker = Wall((3.0, 0.5), (3.0, 1.9))
        free = trace_points(_plan([top]), [[4.0, 0.0]])
        t = trace_points(_plan([top, blocker]), [[4.0, 0.0]], max_paths=64)
        assert free.count[0] == 3
        assert t.count[0] == 1
        assert t.n_reflections[0, 0] == 0 and t.length_m[0, 0] == pytest.approx(8.0)

    def test_occluded_outbound_sub_segment(self):
        # the blocker now sits on the radar -> wall sub-segment (0, 0) -> (2, 2) at x = 1
        top = Wall((-10.0, 2.0), (10.0, 2.0))
        blocker = Wall((1.0, 0.5), (1.0, 1.5))
        t = trace_points(_plan([top, blocker]), [[4.0, 0.0]], max_paths=64)
        assert t.count[0] == 1 and t.n_reflections[0, 0] == 0


class TestTJunction:
    @pytest.fixture(scope="class")
    @staticmethod
    def traced():
        plan = t_junction_plan()
        t0 = time.perf_counter()
        table = trace_grid(plan)
        return plan, table, time.perf_counter() - t0

    def test_fast_and_within_estimate(self, traced):
        plan, table, elapsed = traced
        assert elapsed < 5.0  # typically ~0.2 s
        assert table.shape == (40, 40) and table.n_cells == 1600
        assert table.nbytes <= estimate_bytes(plan)["path_table"]
        assert table_nbytes(1600, table.width, plan.max_bounces) == table.nbytes

    def test_nlos_cells_have_mixed_and_double_paths(self, traced):
        plan, table, _ = traced
        c = plan.cell_of((15.1, 15.1))
        paths = table.paths(c)
        assert len(paths) >= 3 and all(p["n_reflections"] > 0 for p in paths)  # no LOS
        # behind the corner the paths bounce on a stem wall and on the far street wall
        assert any(p["out_walls"] != p["back_walls"][::-1] for p in paths)
        assert any(len(p["out_walls"]) == 2 for p in paths)
        # single-bounce mixed paths radar-Wi-target-Wj-radar (i != j) exist in the area
        one = (table.out_walls[..., 0] >= 0) & (table.out_walls[..., 1] < 0)
        one &= (table.back_walls[..., 0] >= 0) & (table.back_walls[..., 1] < 0)
        assert (one & (table.out_walls[..., 0] != table.back_walls[..., 0])).any()
        # and so do double bounces on both legs (4 reflections)
        assert table.n_reflections.max() == 4

    def test_line_of_sight_region(self, traced):
        plan, table, _ = traced
        direct = (table.n_reflections == 0).any(axis=1)
        # seen through the stem's opening: (10.5, 19.5) is in view, (19.5, 10.5) is not
        assert direct[plan.cell_of((10.6, 19.6))]
        assert not direct[plan.cell_of((19.6, 10.6))]
        assert 0 < direct.mean() < 0.3
        assert (table.count > 0).all()

    def test_points_match_grid(self, traced):
        plan, table, _ = traced
        cells = [0, 777, 1599]
        t = trace_points(plan, plan.cell_centres_m()[cells])
        for k, c in enumerate(cells):
            n = table.count[c]
            assert t.count[k] == n
            np.testing.assert_allclose(t.length_m[k, :n], table.length_m[c, :n])


def _corridor_corner_plan():
    source = make_source("sim:corridor-corner,seed=11,realtime=0,frames=1").open()
    return plan_of_scene("corridor-corner", 11, source.config)


class TestPruning:
    """The beam-tracing pruning of wall sequences (`reachable_sequences`) drops no path the
    exhaustive search finds."""

    @pytest.mark.parametrize("scene", ["t-junction", "corridor-corner"])
    @pytest.mark.parametrize("bounces", [2, 3])
    def test_pruned_table_equals_exhaustive(self, scene, bounces):
        base = t_junction_plan() if scene == "t-junction" else _corridor_corner_plan()
        # a coarser grid and more paths per cell than the default, so that weak paths of
        # many bounces are in the table too
        step = 0.5 if scene == "t-junction" else base.step_m
        plan = replace(base, max_bounces=bounces, step_m=step, max_paths=64)
        pruned, full = trace_grid(plan), trace_grid(plan, prune=False)
        assert pruned.width == full.width and (full.count > 0).any()
        for k in ("count", "n_reflections", "multiplicity", "out_walls", "back_walls"):
            np.testing.assert_array_equal(getattr(pruned, k), getattr(full, k), err_msg=k)
        for k in ("length_m", "gain", "departure_az_rad", "arrival_az_rad"):
            np.testing.assert_allclose(getattr(pruned, k), getattr(full, k), rtol=1e-12, err_msg=k)
        # and every dropped sequence has no valid leg to any cell, not just none among the
        # strongest paths
        kept = set(reachable_sequences(plan))
        dropped = [s for s in leg_sequences(len(plan.walls), bounces) if s not in kept]
        assert dropped  # the pruning does something
        cells, radar = plan.cell_centres_m(), np.asarray(plan.radar_xy_m)
        for s in dropped:
            leg = leg_geometry(radar, cells, plan.wall_array(), s, check_occlusion=False)
            assert not leg.valid.any(), s

    def test_four_bounces_prune_most_sequences(self):
        plan = t_junction_plan(max_bounces=4)
        kept = reachable_sequences(plan)
        assert kept[0] == () and len(kept) < len(leg_sequences(8, 4)) / 5  # 343 of 3201
        assert all(len(s) <= 4 for s in kept)
