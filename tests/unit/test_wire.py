"""Protobuf payloads: every message round-trips exactly; the codec is derived from the contract
(`avoid.frames` ``WIRE`` tables) and a new message needs only its dataclass and a topic row;
garbage is an InputError; the bus drops what does not decode and keeps going."""

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from avoid import topics, wire
from avoid.errors import InputError
from avoid.frames import (
    MESSAGES,
    Detection,
    Detections,
    FrameTiming,
    Labels,
    MavlinkTx,
    ObstacleMap,
    Status,
    VehicleState,
    WireField,
)
from radar_driver.sim.simulator import Simulator
from service.bus import Bus, zenoh_config


def test_round_trips():
    frame, _ = Simulator("aisle", seed=2, n_tx=2).frame(4)
    back = wire.decode(*wire.encode(frame))
    assert back.config == frame.config and back.seq == frame.seq
    np.testing.assert_array_equal(back.profile, frame.profile)
    np.testing.assert_array_equal(back.bins, frame.bins)
    det = Detections(
        "r",
        3,
        10,
        11,
        "safa",
        (Detection(5, 0.37, -0.2, 0.99, 0.5), Detection(9, 0.66, float("nan"), 1.0, 1.0)),
    )
    back = wire.decode(*wire.encode(det))
    assert back.detections[0] == det.detections[0] and np.isnan(back.detections[1].azimuth_rad)
    m = ObstacleMap(1, 2, 3, np.r_[np.inf, np.nan, 1.25, np.full(69, np.inf)], 0.3, 18.0)
    back = wire.decode(*wire.encode(m))
    np.testing.assert_array_equal(back.distances_m, m.distances_m)
    for v in (
        VehicleState(1, 2, 3, 0.1, -0.2, 3.0, None, True),
        VehicleState(1, 2, 3, 0.1, -0.2, 3.0, 1.5, False, (4.0, -1.25, -2.5)),
    ):
        assert wire.decode(*wire.encode(v)) == v
    for labels in (Labels("front", 7, 100, 101, (3, 17, 200), "sim"), Labels("r", 1, 2, 3)):
        assert wire.decode(*wire.encode(labels)) == labels
    from avoid.frames import NlosTarget, NlosTargets

    nlos = NlosTargets(
        4,
        5,
        6,
        "slc",
        (NlosTarget(7.125, 2.375, 31.5, 12.25, True), NlosTarget(6.5, 9.0, 13.0, 12.25, False)),
    )
    assert wire.decode(*wire.encode(nlos)) == nlos


def test_the_messages_that_once_had_no_dataclass_round_trip():
    for message in (
        MavlinkTx(3, 10, 11, "OBSTACLE_DISTANCE", b"\xfd\x00\x01"),
        FrameTiming("front", 4, 10, 12, 11, 1_500_000),
        Status(5, 10, 10, "runner", "info", "frames 30 (30.0/s)"),
    ):
        assert wire.decode(*wire.encode(message)) == message


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_every_message_has_every_attribute_on_the_wire_once(name):
    # Given a message of the contract
    cls = MESSAGES[name]
    attrs = (
        [f.name for f in dataclasses.fields(cls)]
        if dataclasses.is_dataclass(cls)
        else list(cls._fields)
    )
    # When its WIRE table is read
    numbers = [w.number for w in cls.WIRE]
    carried = {(w.path or w.name).split(".")[0] for w in cls.WIRE if w.role != "derived"}
    # Then every attribute travels, each field number once, and the schema has the same numbers
    assert carried == set(attrs)
    assert len(set(numbers)) == len(numbers) and min(numbers) >= 1
    schema = {f.number: f.name for f in wire.PROTO[name].DESCRIPTOR.fields}
    assert schema == {w.number: w.name for w in cls.WIRE}


def test_every_topic_names_a_message_of_the_contract():
    assert {t.message_type for t in topics.TOPICS.values()} <= set(MESSAGES)


@dataclass(frozen=True)
class BatteryState:
    """The example of docs/ARCHITECTURE.md, "Where to add a message": a dataclass with its
    WIRE table is all the codec needs."""

    seq: int
    t_sample_ns: int
    t_publish_ns: int
    voltage_v: float
    remaining: tuple[float, ...] = ()  # per cell [0..1]

    WIRE: ClassVar[tuple[WireField, ...]] = (
        WireField(1, "seq", "uint64"),
        WireField(2, "t_sample_ns", "int64"),
        WireField(3, "t_publish_ns", "int64"),
        WireField(4, "voltage_v", "double"),
        WireField(5, "remaining", "float", repeated=True),
    )


def test_a_new_message_is_a_dataclass_and_a_topic_row():
    # Given the contract plus one new dataclass, and its topic row
    codec = wire.Codec([*MESSAGES.values(), BatteryState])
    row = topics.Topic("avoid/battery", "BatteryState", 1.0, True, "fifo")
    # When it is encoded and decoded by the derived codec
    message = BatteryState(1, 2, 3, 15.25, (0.5, 0.75))
    message_type, payload = codec.encode(message)
    # Then it round-trips, under the row's type, beside the others in one schema file
    assert message_type == row.message_type and codec.decode(message_type, payload) == message
    assert codec.schema_name(message_type) == "radar_avoid.BatteryState"
    assert {"BatteryState", "RadarFrame"} <= {m.name for m in codec.file_descriptor.message_type}


def test_a_table_that_reuses_a_number_is_refused():
    @dataclass(frozen=True)
    class Broken:
        a: int
        b: int
        WIRE: ClassVar[tuple[WireField, ...]] = (
            WireField(1, "a", "int64"),
            WireField(1, "b", "int64"),
        )

    with pytest.raises(InputError, match="used twice"):
        wire.Codec([Broken])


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
    with pytest.raises(InputError, match="does not parse"):
        wire.parse("RadarFrame", b"\xff\xff\xff\xff")  # the fast readers' path too
    frame, _ = Simulator("aisle", seed=1).frame(3)
    assert wire.parse(*wire.encode(frame)).seq == 3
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
