"""Image-method geometry against hand-computed path lengths."""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.multipath.images import (
    Wall,
    leg_geometry,
    mirror_points,
    specular_paths,
    wall_sequences,
)

TOP = Wall((-10.0, 2.0), (10.0, 2.0))  # y = 2
BOTTOM = Wall((-10.0, -3.0), (10.0, -3.0))  # y = -3


def _path(ps, out, back):
    for i in range(len(ps)):
        o = tuple(w for w in ps.out_walls[i] if w >= 0)
        b = tuple(w for w in ps.back_walls[i] if w >= 0)
        if o == out and b == back:
            return i
    raise AssertionError(f"no path out={out} back={back}")


def test_mirror_points_keeps_z():
    img = mirror_points(np.array([[1.0, 0.5, -1.0]]), (0.0, 2.0), (5.0, 2.0))
    np.testing.assert_allclose(img, [[1.0, 3.5, -1.0]])


def test_single_wall_first_order():
    ps = specular_paths([0.0, 0.0], [[4.0, 0.0]], [TOP], max_order=1)
    assert len(ps) == 3
    d = _path(ps, (), ())
    assert ps.length_m[d] == pytest.approx(8.0)
    one = np.hypot(4.0, 4.0)  # image of the radar at (0, 4)
    i = _path(ps, (0,), ())
    assert ps.length_m[i] == pytest.approx(4.0 + one)
    assert ps.n_reflections[i] == 1
    assert ps.departure_az_rad[i] == pytest.approx(np.pi / 4)  # toward the wall (+y)
    assert ps.arrival_az_rad[i] == pytest.approx(0.0)
    j = _path(ps, (), (0,))
    assert ps.length_m[j] == pytest.approx(4.0 + one)
    assert ps.arrival_az_rad[j] == pytest.approx(np.pi / 4)


def test_two_walls_mixed_and_double():
    ps = specular_paths([0.0, 0.0], [[4.0, 0.0]], [TOP, BOTTOM], max_order=2)
    top, bottom = np.hypot(4.0, 4.0), np.hypot(4.0, 6.0)
    # mixed: radar -> top -> target -> bottom -> radar
    i = _path(ps, (0,), (1,))
    assert ps.length_m[i] == pytest.approx(top + bottom)
    assert ps.n_reflections[i] == 2
    assert ps.departure_az_rad[i] == pytest.approx(np.arctan2(2.0, 2.0))
    assert ps.arrival_az_rad[i] == pytest.approx(np.arctan2(-3.0, 4.0 * 3.0 / 6.0))
    # same wall both ways
    assert ps.length_m[_path(ps, (0,), (0,))] == pytest.approx(2 * top)
    # double bounce out: radar -> top -> bottom -> target: image (0, 4) -> (0, -10)
    k = _path(ps, (0, 1), ())
    assert ps.length_m[k] == pytest.approx(np.hypot(4.0, 10.0) + 4.0)
    # and its reversal on the return leg
    assert ps.length_m[_path(ps, (), (1, 0))] == pytest.approx(np.hypot(4.0, 10.0) + 4.0)
    # 1 + 2W + W^2 + 2W(W-1) paths, all valid for these long walls
    assert len(ps) == 1 + 4 + 4 + 4


def test_finite_wall_invalidates_reflection_off_segment():
    short = Wall((5.0, 2.0), (8.0, 2.0))  # the reflection point (2, 2) is not on it
    ps = specular_paths([0.0, 0.0], [[4.0, 0.0]], [short], 1, valid_only=False)
    assert ps.valid.tolist() == [True, False, False]
    far = specular_paths([0.0, 0.0], [[12.0, 0.0]], [short], 1)  # reflection at (6, 2)
    assert len(far) == 3


def test_target_behind_wall_has_no_image_and_occlusion():
    leg = leg_geometry([0.0, 0.0], [[1.0, 3.0]], [TOP], (0,))
    assert not leg.valid[0]  # target on the far side of the wall
    blocker = Wall((2.0, -1.0), (2.0, 1.0))
    ps = specular_paths([0.0, 0.0], [[4.0, 0.0]], [TOP, blocker], 2, check_occlusion=True)
    assert len(specular_paths([0.0, 0.0], [[4.0, 0.0]], [TOP, blocker], 2)) > len(ps)
    # every leg with a direct segment is blocked; top both ways passes over the blocker
    assert ps.n_reflections.min() == 2
    i = _path(ps, (0,), (0,))
    assert ps.length_m[i] == pytest.approx(2 * np.hypot(4.0, 4.0))


def test_3d_lengths_and_vectorised():
    tgt = np.array([[4.0, 0.0, -1.0], [6.0, 1.0, 0.5]])
    ps = specular_paths([0.0, 0.0, 0.0], tgt, [TOP], 1)
    d = ps.select(ps.is_direct)
    np.testing.assert_allclose(d.length_m, 2 * np.linalg.norm(tgt, axis=1))
    img = np.array([0.0, 4.0, 0.0])
    one = ps.select((ps.n_reflections == 1) & (ps.scatterer == 1))
    np.testing.assert_allclose(one.length_m, np.linalg.norm(tgt[1] - img) + np.linalg.norm(tgt[1]))


def test_doppler_directions():
    # range rate of the one-bounce leg equals the numerical derivative of its length
    v = np.array([0.3, -0.7])
    p0 = np.array([[4.0, 0.0]])
    leg = leg_geometry([0.0, 0.0], p0, [TOP], (0,))
    leg2 = leg_geometry([0.0, 0.0], p0 + 1e-6 * v, [TOP], (0,))
    rate = (leg2.length_m - leg.length_m) / 1e-6
    assert rate[0] == pytest.approx(leg.target_dir[0] @ v, abs=1e-5)


def test_bad_input():
    with pytest.raises(InputError):
        specular_paths([0.0, 0.0], [[1.0, np.nan]], [TOP])
    with pytest.raises(InputError):
        specular_paths([0.0, 0.0], [[1.0, 0.0]], [Wall((1.0, 1.0), (1.0, 1.0))])
    with pytest.raises(InputError):
        wall_sequences(2, 3)
