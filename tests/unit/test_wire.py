"""Protobuf payloads: every message round-trips exactly; garbage is an InputError; the bus
drops what does not decode and keeps going."""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import Detection, Detections, Labels, ObstacleMap, VehicleState
from radar_driver.sim.simulator import Simulator
from service import wire
from service.bus import Bus, zenoh_config


def test_round_trips():
    frame, _ = Simulator("aisle", seed=2, n_tx=2).frame(4)
    back = wire.decode(*wire.encode(frame))
    assert back.config == frame.config and back.seq == frame.seq
    np.testing.assert_array_equal(back.profile, frame.profile)
    np.testing.assert_array_equal(back.bins, frame.bins)
    det = Detections("r", 3, 10, 11, "safa", (Detection(5, 0.37, -0.2, 0.99, 0.5),
                                              Detection(9, 0.66, float("nan"), 1.0, 1.0)))
    back = wire.decode(*wire.encode(det))
    assert back.detections[0] == det.detections[0] and np.isnan(back.detections[1].azimuth_rad)
    m = ObstacleMap(1, 2, 3, np.r_[np.inf, np.nan, 1.25, np.full(69, np.inf)], 0.3, 18.0)
    back = wire.decode(*wire.encode(m))
    np.testing.assert_array_equal(back.distances_m, m.distances_m)
    for v in (VehicleState(1, 2, 3, 0.1, -0.2, 3.0, None, True),
              VehicleState(1, 2, 3, 0.1, -0.2, 3.0, 1.5, False, (4.0, -1.25, -2.5))):
        assert wire.decode(*wire.encode(v)) == v
    for labels in (Labels("front", 7, 100, 101, (3, 17, 200), "sim"), Labels("r", 1, 2, 3)):
        assert wire.decode(*wire.encode(labels)) == labels
    from avoid.multipath.tracker import NlosTarget, NlosTargets

    nlos = NlosTargets(4, 5, 6, "slc", (NlosTarget(7.125, 2.375, 31.5, 12.25, True),
                                        NlosTarget(6.5, 9.0, 13.0, 12.25, False)))
    assert wire.decode(*wire.encode(nlos)) == nlos


def test_fast_frame_encoding_is_the_message_protobuf_would_write():
    # The packed arrays appended from numpy bytes parse to the very message that filling the
    # repeated fields would give; a canonical re-serialisation has the same length
    frame, _ = Simulator("aisle", seed=3, n_tx=2).frame(2)
    message_type, payload = wire.encode(frame)
    parsed = wire.PROTO[message_type].FromString(payload)
    slow = wire.PROTO[message_type].FromString(payload)
    slow.ClearField("profile")
    slow.profile[:] = np.asarray(frame.profile, np.float32).tolist()
    slow.ClearField("bins_re")
    slow.bins_re[:] = np.asarray(frame.bins).real.ravel().tolist()
    assert parsed == slow
    assert len(parsed.SerializeToString()) == len(payload)
    assert parsed.range_m[1] == pytest.approx(frame.config.range_resolution_m, rel=1e-6)


def test_garbage_is_an_input_error():
    with pytest.raises(InputError, match="does not parse"):
        wire.decode("RadarFrame", b"\xff\xff\xff\xff")
    with pytest.raises(InputError, match="unknown message type"):
        wire.decode("Nope", b"")
    with pytest.raises(InputError, match="no wire format"):
        wire.encode(object())


def test_zenoh_config_is_loopback_only():
    conf = zenoh_config(listen=["tcp/127.0.0.1:0"])
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("listen/endpoints") == '["tcp/127.0.0.1:0"]'
    assert conf.get_json("connect/endpoints") == "[]"


def test_bus_drops_malformed_payloads_and_continues():
    frame, _ = Simulator("people", seed=1).frame(0)
    with Bus() as bus:
        sub = bus.subscribe("frame")
        bus.session.put("avoid/radar/radar0/frame", b"\xff\xff\xff")  # not a RadarFrame
        bus.publish("frame", frame)
        got = sub.get(2.0)
        assert got is not None and got.seq == 0 and sub.malformed == 1


def test_busy_endpoint_is_a_clear_error():
    import socket

    from service.bus import BusError

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(BusError, match=f"cannot open a peer session listening on .*{port}"):
            Bus(listen=[f"tcp/127.0.0.1:{port}"])
