"""`avoid locate` end to end: a corridor-corner dataset with its plan, the JSON of the design,
the truth in meta.json, and bad input in one line with exit status 2."""

import json

import numpy as np
import pytest

from avoid.cli import main
from avoid.multipath.images import leg_geometry
from avoid.multipath.plan import load_plan
from avoid.multipath.raytrace import trace_points
from radar_driver.sim.dataset import write_dataset
from replay.locate import locatable


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("cc"), "corridor-corner", 60, seed=11)


def test_dataset_has_plan_and_truth(corridor):
    plan = load_plan(corridor / "plan.toml")
    meta = json.loads((corridor / "meta.json").read_text())
    assert len(meta["targets"]) == 60 and all(len(t) == 1 for t in meta["targets"])
    # the walker stays in the side corridor's x band of the scene
    xs = [t[0]["x_m"] for t in meta["targets"]]
    assert all(6.0 < x < 8.0 for x in xs)
    assert plan.n_bins == 256 and plan.radar_xy_m == (0.0, 0.0)


def test_the_walker_is_hidden_and_locatable_on_most_frames(corridor):
    # the walker paces across the side corridor's mouth, where the simulator's echoes (at
    # most two reflections a round trip) reach it: out of sight, in the plan's area, with a
    # traced path (when it walked the side corridor's length, 16 of these 60 frames were)
    plan = load_plan(corridor / "plan.toml")
    targets = json.loads((corridor / "meta.json").read_text())["targets"]
    xy = np.array([[t[0]["x_m"], t[0]["y_m"]] for t in targets])
    hidden = ~leg_geometry(plan.radar_xy_m, xy, plan.walls, (), check_occlusion=True).valid
    assert np.mean(hidden) >= 0.9
    assert np.mean(locatable(targets, plan, len(targets))) >= 0.9


def test_locate_writes_the_design_json_and_a_map(corridor, tmp_path, capsys):
    out, png = tmp_path / "loc.json", tmp_path / "map.png"
    assert (
        main(
            [
                "locate",
                "--plan",
                str(corridor / "plan.toml"),
                "--dataset",
                str(corridor),
                "--json",
                str(out),
                "--plot",
                str(png),
                "--peaks",
                "2",
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    assert doc["method"] == "mpf" and len(doc["frames"]) == 60
    for i, frame in enumerate(doc["frames"]):
        assert frame["frame"] == i and 1 <= len(frame["detections"]) <= 2
        levels = [d["t_level"] for d in frame["detections"]]
        assert levels == sorted(levels, reverse=True)  # top local maxima first
        assert set(frame["detections"][0]) == {"x_m", "y_m", "t_level", "threshold"}
    assert png.stat().st_size > 10_000
    assert "error to the truth" in capsys.readouterr().out


def test_visible_positions_are_located_near_the_truth(corridor, tmp_path):
    # Where the walker has traced paths to the radar (around the corner, in the plan's
    # area), the MPF estimate lies within 0.75 m of it in most frames
    out = tmp_path / "loc.json"
    assert (
        main(
            [
                "locate",
                "--plan",
                str(corridor / "plan.toml"),
                "--dataset",
                str(corridor),
                "--json",
                str(out),
            ]
        )
        == 0
    )
    plan = load_plan(corridor / "plan.toml")
    truth = np.array(
        [
            [t[0]["x_m"], t[0]["y_m"]]
            for t in json.loads((corridor / "meta.json").read_text())["targets"]
        ]
    )
    est = np.array(
        [
            [f["detections"][0]["x_m"], f["detections"][0]["y_m"]]
            for f in json.loads(out.read_text())["frames"]
        ]
    )
    inside = (truth[:, 1] >= plan.area_min_m[1]) & (truth[:, 1] <= plan.area_max_m[1])
    visible = inside & (trace_points(plan, truth).count > 0)
    assert visible.sum() >= 5
    err = np.hypot(*(est - truth)[visible].T)
    assert np.mean(err <= 0.75) >= 0.5, err


def test_bad_input_is_one_line_and_status_2(corridor, tmp_path, capsys):
    crossing = tmp_path / "crossing.toml"
    crossing.write_text("""
[radar]
position_m = [0.0, 0.0]
[area]
min_m = [1.0, 1.0]
max_m = [3.0, 3.0]
[[walls]]
start_m = [-1.0, 2.0]
end_m = [5.0, 2.0]
[[walls]]
start_m = [2.0, -1.0]
end_m = [2.0, 5.0]
""")
    cases = [
        (["--plan", str(crossing), "--dataset", str(corridor)], "cross"),
        (["--plan", str(tmp_path / "none.toml"), "--dataset", str(corridor)], "none.toml"),
        (["--plan", str(corridor / "plan.toml")], "--dataset"),
        (["--plan", str(corridor / "plan.toml"), "--dataset", str(corridor), "--pfa", "2"], "pfa"),
    ]
    for argv, needle in cases:
        assert main(["locate", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], (argv, err)
    # frames whose length does not match the radar config of the dataset
    bins = np.load(corridor / "bins.npy")
    short = tmp_path / "short"
    short.mkdir()
    for name in ("profiles.npy", "labels.npy", "meta.json"):
        (short / name).write_bytes((corridor / name).read_bytes())
    np.save(short / "bins.npy", bins[:, :, :200])
    assert main(["locate", "--plan", str(corridor / "plan.toml"), "--dataset", str(short)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
