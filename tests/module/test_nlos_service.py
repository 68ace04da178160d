"""Around the corner in the service: with a floor plan in the config, the pipeline publishes
(and logs) the tracked NLOS targets on avoid/nlos, and a confirmed track heading for an opening
becomes an obstacle in the opening's sector, at the opening's range."""

import math

import numpy as np
import pytest

from avoid.multipath.plan import plan_to_toml
from avoid.multipath.tracker import heading_for
from radar_driver.sim.dataset import plan_of_scene
from radar_driver.source import make_source
from replay.reader import open_log
from service.config import load_config
from service.runner import Pipeline, make_logger

OPENING = (7.0, 1.0)  # the side corridor's mouth in the corridor-corner scene


@pytest.mark.slow
def test_nlos_targets_are_published_and_an_opening_becomes_an_obstacle(tmp_path):
    source = make_source("sim:corridor-corner,seed=11,realtime=0,frames=150").open()
    plan = plan_of_scene("corridor-corner", 11, source.config)
    (tmp_path / "plan.toml").write_text(plan_to_toml(plan))
    cfg = load_config(
        None,
        {},
        [
            f"nlos.plan={tmp_path / 'plan.toml'}",
            "zenoh.enabled=false",
            f'nlos.openings=["{OPENING[0]},{OPENING[1]}"]',
            "nlos.opening_radius_m=2.0",
            f"log.dir={tmp_path / 'logs'}",
        ],
    )
    logger = make_logger(cfg)
    pipe = Pipeline(cfg, source=source, logger=logger)
    maps = []
    while not source.exhausted:
        m = pipe.step(0.1)
        if m is not None:
            maps.append(m)
    logger.close()
    source.close()
    (path,) = logger.paths
    with open_log(path) as log:
        nlos = [m.decode() for m in log.messages(["avoid/nlos"])]
    # one message per frame once the fixed-echo block is full
    assert len(nlos) == 150 - cfg.nlos.block_frames + 1
    confirmed = [t for n in nlos for t in n.targets if t.confirmed]
    assert confirmed, "no target was ever confirmed"
    targets = [t for n in nlos for t in n.targets]
    # filtered positions: the located cells of the side corridor, smoothed (a filtered
    # position may lie a little outside the area, by at most its gate)
    assert all(5.5 <= t.x_m <= 8.5 and 0.5 <= t.y_m <= 10.5 for t in targets)
    assert all(t.track_id > 0 and 0 < t.sigma_x_m < 2.0 and 0 < t.sigma_y_m < 2.0 for t in targets)
    # the person paces across the side corridor's mouth (x), at most ~1.5 m/s
    assert max(abs(t.vx_mps) for t in confirmed) > 0.3
    assert all(math.hypot(t.vx_mps, t.vy_mps) < 3.0 for t in confirmed)
    # the opening's sector carries the opening's range when a confirmed track heads for it
    # (a track walking away raises nothing: tests/unit/test_nlos_tracker.py; here the walker
    # paces at the mouth itself, so every confirmed track is within the opening's radius)
    heading = {
        n.seq
        for n in nlos
        if any(
            t.confirmed and heading_for(t, OPENING, 2.0, cfg.nlos.opening_horizon_s)
            for t in n.targets
        )
    }
    assert heading
    sector = round(math.degrees(math.atan2(OPENING[1], OPENING[0])) / 5.0)
    opening_range = math.hypot(*OPENING)
    at = [m.distances_m[sector] for m in maps]
    assert np.any(np.isclose(at, opening_range, atol=0.05))


def test_a_bad_opening_is_refused_when_the_pipeline_starts(tmp_path):
    from service.config import ConfigError

    source = make_source("sim:corridor-corner,seed=11,realtime=0,frames=1").open()
    plan = plan_of_scene("corridor-corner", 11, source.config)
    (tmp_path / "plan.toml").write_text(plan_to_toml(plan))
    # Given an opening that passes the config's pattern but is not two numbers
    cfg = load_config(
        None,
        {},
        [f"nlos.plan={tmp_path / 'plan.toml'}", 'nlos.openings=["1.2.3,4"]', "log.enabled=false"],
    )
    # Then the pipeline refuses it as it is made, before any frame
    try:
        with pytest.raises(ConfigError, match="nlos.openings"):
            Pipeline(cfg, source=source)
    finally:
        source.close()
