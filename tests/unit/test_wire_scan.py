"""`avoid.wire.Codec.scan` and `packed_varints`, the byte readers of ``avoid roc``, agree with
protobuf: on the payloads our writer makes, and on mutated ones (hypothesis), where the scan
either gives up (None: protobuf then judges) or gives exactly protobuf's fields."""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from avoid import wire
from avoid.errors import InputError
from avoid.frames import Labels, RadarFrame
from radar_driver.sim.simulator import Simulator

EXAMPLES = int(os.environ.get("RADAR_AVOID_FUZZ_EXAMPLES", "300"))


@pytest.fixture(scope="module")
def payloads():
    sim = Simulator("aisle", seed=4)
    frame, truth = sim.frame(130)  # seq > 127: a two-byte varint
    bare = RadarFrame("front", 0, -5, 3, frame.profile[:40], frame.config)  # negative stamp
    labels = Labels("front", frame.seq, frame.t_sample_ns, 1, (3, 127, 128, 300, 70000), "sim")
    return [
        ("RadarFrame", wire.encode(frame)[1]),
        ("RadarFrame", wire.encode(bare)[1]),
        ("Labels", wire.encode(labels)[1]),
        ("Labels", wire.encode(Labels("front", 1, 2, 3))[1]),
        ("Labels", wire.encode(Labels("front", 2**64 - 1, -(2**62), 2**63 - 1, (0,)))[1]),
    ]


def _protobuf(message_type, payload):
    try:
        return wire.parse(message_type, payload)
    except InputError:
        return None


def _agrees(message_type, payload):
    """The scan's fields equal protobuf's, or the scan gave up; never a field protobuf
    would not give, never a payload protobuf refuses."""
    got = wire.CODEC.scan(message_type, payload)
    pb = _protobuf(message_type, payload)
    if got is None:
        return
    assert pb is not None, "the scan took a payload protobuf refuses"
    assert got.get(2, 0) == pb.seq and got.get(3, 0) == pb.t_sample_ns
    if message_type == "RadarFrame":
        start, stop = got.get(6, (0, 0))
        profile = np.frombuffer(payload[start:stop], "<f4")
        assert profile.tobytes() == np.array(pb.profile, np.float32).tobytes()
    else:
        start, stop = got.get(5, (0, 0))
        decoded = wire.packed_varints([payload[start:stop]])
        if decoded is not None and (decoded[0].size == 0 or decoded[0].max() < 1 << 32):
            assert decoded[0].tolist() == list(pb.bins)


def test_our_payloads_scan_to_protobufs_fields(payloads):
    for message_type, payload in payloads:
        assert wire.CODEC.scan(message_type, payload) is not None
        _agrees(message_type, payload)


def test_scan_gives_up_on_cut_and_strange_payloads(payloads):
    message_type, payload = payloads[0]
    for cut in range(len(payload) - 1):  # every truncation at a field boundary or inside one
        if cut % 97 == 0 or cut < 200:
            _agrees(message_type, payload[:cut])
    assert wire.CODEC.scan("RadarFrame", b"\x0a\x05ab") is None  # a string cut short
    assert wire.CODEC.scan("RadarFrame", b"\x0a\x02\xff\xfe") is None  # not UTF-8
    assert _protobuf("RadarFrame", b"\x0a\x02\xff\xfe") is None
    assert wire.CODEC.scan("RadarFrame", b"\x10\x01\x10\x02") is None  # seq twice
    assert wire.CODEC.scan("RadarFrame", b"\x35\x00\x00\x80\x3f") is None  # profile unpacked
    assert wire.CODEC.scan("RadarFrame", b"\x2a\x02\xff\xff") is None  # config that fails
    assert wire.CODEC.scan("RadarFrame", b"\x32\x03\x00\x00\x00") is None  # 3 bytes of floats
    # tags protobuf refuses: past 32 bits (an unknown fixed32 field 2**29), longer than 5 bytes
    for bad in (b"\x85\x80\x80\x80\x10\x00\x00\x00\x00", b"\x90\x80\x80\x80\x80\x00\x01"):
        assert _protobuf("Labels", bad) is None and wire.CODEC.scan("Labels", bad) is None
    assert wire.CODEC.scan("Labels", b"\x90\x80\x80\x80\x00\x01") == {2: 1}  # 5 bytes: fine
    with pytest.raises(InputError, match="unknown message type"):
        wire.CODEC.scan("Nope", b"")


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_payloads_scan_as_protobuf_parses_them_or_not_at_all(payloads, data):
    message_type, payload = data.draw(st.sampled_from(payloads))
    buf = bytearray(payload)
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert", "delete"]))
        at = data.draw(st.integers(0, max(len(buf) - 1, 0)))
        if op == "flip" and buf:
            buf[at] = data.draw(st.integers(0, 255))
        elif op == "cut":
            del buf[at:]
        elif op == "insert":
            buf[at:at] = data.draw(st.binary(min_size=1, max_size=12))
        elif buf:
            del buf[at : at + data.draw(st.integers(1, 12))]
    _agrees(message_type, bytes(buf))


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    st.lists(st.lists(st.integers(0, 2**32 - 1), max_size=12), max_size=6),
)
def test_packed_varints_decode_what_protobuf_encodes(lists):
    parts = []
    for values in lists:
        payload = wire.encode(Labels("front", 0, 0, 0, tuple(values)))[1]
        got = wire.CODEC.scan("Labels", payload)
        start, stop = got.get(5, (0, 0))
        parts.append(payload[start:stop])
    values, offsets = wire.packed_varints(parts)
    assert [values[a:b].tolist() for a, b in zip(offsets[:-1], offsets[1:])] == lists


def test_packed_varints_refuse_a_varint_cut_or_too_long():
    assert wire.packed_varints([b"\x96"]) is None  # cut short
    assert wire.packed_varints([b"\x96", b"\x01"]) is None  # one varint across two fields
    assert wire.packed_varints([b"\xff" * 9 + b"\x01"]) is None  # 10 bytes
    values, offsets = wire.packed_varints([b"", b"\x00"])
    assert values.tolist() == [0] and offsets.tolist() == [0, 0, 1]
