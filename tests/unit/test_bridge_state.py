"""The vehicle state the bridge needs: asked for by the service itself, and normal ground
values never refused."""

import logging

import numpy as np

from avoid.frames import VehicleState
from mavlink.bridge import BridgeLogic, BridgeParams

S = 1_000_000_000
HEARTBEAT = {
    "type": 2,
    "autopilot": 3,
    "base_mode": 0,
    "custom_mode": 0,
    "system_status": 4,
    "mavlink_version": 3,
}


def asks(out):
    return sorted(int(f["param1"]) for name, f in out if name == "COMMAND_LONG")


def test_state_is_asked_for_after_the_heartbeat_then_only_what_is_missing(caplog):
    logic = BridgeLogic(BridgeParams(state_hz=20.0))
    # Before any autopilot heartbeat: nothing is asked of anyone
    assert asks(logic.tick(0)) == []
    logic.on_vehicle_message("HEARTBEAT", HEARTBEAT, 1 * S, src_system=1, src_component=1)
    out = logic.tick(1 * S)
    # Then ATTITUDE (30), LOCAL_POSITION_NED (32), GLOBAL_POSITION_INT (33) at 20 Hz
    assert asks(out) == [30, 32, 33]
    cmd = [f for name, f in out if name == "COMMAND_LONG"][0]
    assert (cmd["command"], cmd["param2"], cmd["target_system"], cmd["target_component"]) == (
        511,
        50_000.0,
        1,
        1,
    )
    # not again at every tick, and after 5 s only what still does not come
    assert asks(logic.tick(2 * S)) == []
    for t in np.arange(2.0, 6.5, 0.1):
        logic.on_vehicle_message(
            "ATTITUDE",
            {"roll": 0.0, "pitch": 0.0, "yaw": 0.0},
            int(t * S),
            src_system=1,
            src_component=1,
        )
    assert asks(logic.tick(int(6.5 * S))) == [32, 33]
    # and once 15 s went by with something still missing, it is said once
    caplog.set_level(logging.WARNING, logger="radar_avoid.mavlink")
    for t in (11.5, 16.5, 21.5):
        logic.tick(int(t * S))
    said = [r.getMessage() for r in caplog.records if "does not stream" in r.getMessage()]
    assert len(said) == 1 and "LOCAL_POSITION_NED, GLOBAL_POSITION_INT" in said[0], said


def test_state_hz_0_never_asks():
    logic = BridgeLogic(BridgeParams(state_hz=0.0))
    logic.on_vehicle_message("HEARTBEAT", HEARTBEAT, 0, src_system=1, src_component=1)
    assert all(asks(logic.tick(k * S)) == [] for k in range(20))


def test_an_altitude_a_few_mm_below_home_is_the_ground():
    logic = BridgeLogic()
    logic.on_vehicle_message("HEARTBEAT", HEARTBEAT, 0, src_system=1, src_component=1)
    logic.on_vehicle_message(
        "GLOBAL_POSITION_INT", {"relative_alt": -6}, 1, src_system=1, src_component=1
    )
    state = logic.on_vehicle_message(
        "ATTITUDE", {"roll": 0.0, "pitch": 0.0, "yaw": 0.0}, 2, src_system=1, src_component=1
    )
    assert state.altitude_agl_m == 0.0


def test_a_bad_vehicle_state_is_counted_and_never_drops_the_frames_after_it():
    from service.config import Config
    from service.runner import make_sectors

    node = make_sectors(Config())
    good = VehicleState(
        seq=1,
        t_sample_ns=0,
        t_publish_ns=0,
        roll_rad=0.0,
        pitch_rad=0.0,
        yaw_rad=0.0,
        altitude_agl_m=1.2,
    )
    node.on_vehicle(good)
    node.on_vehicle(
        VehicleState(
            seq=2, t_sample_ns=0, t_publish_ns=0, roll_rad=float("nan"), pitch_rad=0.0, yaw_rad=0.0
        )
    )
    node.on_vehicle(
        VehicleState(
            seq=3,
            t_sample_ns=0,
            t_publish_ns=0,
            roll_rad=0.0,
            pitch_rad=0.0,
            yaw_rad=0.0,
            altitude_agl_m=-0.006,
        )
    )
    assert node.vehicle is good and node.bad_vehicle_states == 2
