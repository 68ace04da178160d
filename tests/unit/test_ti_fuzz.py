"""Fuzzing of the TI data-port framer (radar_driver.ti_format.PacketFramer) with hypothesis.

Random bytes, valid packets with mutations (bit flips, insertions, deletions, truncation, a
splice of two packets) and random chunking: no exception escapes `feed`, the buffer stays
bounded, and valid packets that follow are still found.

The short run (``make test``) is deterministic: a few thousand examples in all. The long run
takes its example count per property from ``RADAR_AVOID_FUZZ_EXAMPLES`` and the input count of
the mutation storm from ``RADAR_AVOID_FUZZ_INPUTS``; ``make fuzz`` runs 1,000,000 storm inputs
and 30,000 hypothesis examples.
"""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from radar_driver import ti_format as tf

LONG = int(os.environ.get("RADAR_AVOID_FUZZ_EXAMPLES", "0") or 0)
SETTINGS = settings(
    max_examples=LONG or 1000,
    derandomize=not LONG,
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
    print_blob=False,
)
MAX_PACKET = 1 << 14  # small, so that fake headers that wait are cheap to exercise
DEVICES = ["xwr14xx", "xwr18xx"]


def _packets(device):
    rng = np.random.default_rng(1)
    out = []
    for frame, (bins, nv) in enumerate([(16, 4), (8, 8), (32, 4)]):
        heat = rng.integers(-3000, 3000, (nv, bins)) + 1j * rng.integers(-3000, 3000, (nv, bins))
        out.append(
            tf.encode_packet(
                device,
                frame,
                profile_raw=rng.integers(0, 60000, bins),
                heatmap=heat,
                stats=(1, 2, 3, 4, 5, 6),
                points=[[1.0, 2.0, 0.0]] if frame else None,
                extra_tlvs=[(77, b"")],
                sdk3=device != "xwr14xx",
            )
        )
    return out


PACKETS = {d: _packets(d) for d in DEVICES}
SENTINEL = {
    d: [tf.encode_packet(d, 1000 + k, profile_raw=np.arange(16) * (k + 1)) for k in range(3)]
    for d in DEVICES
}


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    pos, out = 0, []
    for c in cuts:
        out.append(data[pos : pos + c])
        pos += c
    out.append(data[pos:])
    return out


def _feed_all(framer, data, cuts):
    got = []
    for chunk in _chunks(data, cuts):
        got += framer.feed(chunk)
        assert framer.buffered_bytes <= framer.buffer_limit_bytes
    return got


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 1 << 20), st.integers(0, 7)),
    st.tuples(st.just("insert"), st.integers(0, 1 << 20), st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("delete"), st.integers(0, 1 << 20), st.integers(1, 64)),
    st.tuples(st.just("truncate"), st.integers(0, 1 << 20)),
    st.tuples(st.just("splice"), st.integers(0, 1 << 20), st.integers(0, 1 << 20)),
    st.tuples(st.just("word"), st.integers(0, 1 << 20), st.integers(0, (1 << 32) - 1)),
)


def _mutate(data: bytearray, m, other: bytes) -> bytearray:
    kind, pos = m[0], m[1] % max(len(data), 1)
    if not data and kind in ("flip", "word"):
        return data
    if kind == "flip":
        data[pos] ^= 1 << m[2]
    elif kind == "insert":
        data[pos:pos] = m[2]
    elif kind == "delete":
        del data[pos : pos + m[2]]
    elif kind == "truncate":
        del data[pos:]
    elif kind == "splice":
        data = data[:pos] + other[m[2] % len(other) :]
    elif kind == "word":  # overwrite a header or TLV field with an arbitrary uint32
        pos = (pos // 4) * 4
        data[pos : pos + 4] = m[2].to_bytes(4, "little")
    return data


@SETTINGS
@given(
    device=st.sampled_from(DEVICES),
    data=st.binary(max_size=6000),
    cuts=st.lists(st.integers(0, 3000), max_size=8),
)
def test_random_bytes_never_raise(device, data, cuts):
    framer = tf.PacketFramer(device, max_packet_bytes=MAX_PACKET)
    _feed_all(framer, data, cuts)
    assert framer.bytes_discarded <= len(data)


@SETTINGS
@given(
    device=st.sampled_from(DEVICES),
    garbage=st.binary(max_size=3000),
    picks=st.lists(st.integers(0, 2), min_size=1, max_size=4),
    cuts=st.lists(st.integers(0, 1500), max_size=10),
)
def test_valid_packets_after_garbage_are_found(device, garbage, picks, cuts):
    garbage = garbage.replace(tf.MAGIC, b"")
    packets = [PACKETS[device][k] for k in picks]
    framer = tf.PacketFramer(device, max_packet_bytes=MAX_PACKET)
    got = _feed_all(framer, garbage + b"".join(packets), cuts)
    assert [p.tlvs for p in got][-len(packets) :] == [
        tf.parse_packet(p, device).tlvs for p in packets
    ]


@pytest.mark.slow
@SETTINGS
@given(
    device=st.sampled_from(DEVICES),
    picks=st.lists(st.integers(0, 2), min_size=1, max_size=3),
    mutations=st.lists(mutation, min_size=1, max_size=4),
    cuts=st.lists(st.integers(0, 2000), max_size=10),
    splice_pick=st.integers(0, 2),
)
def test_mutated_packets_never_raise_and_recover(device, picks, mutations, cuts, splice_pick):
    data = bytearray(b"".join(PACKETS[device][k] for k in picks))
    for m in mutations:
        data = _mutate(data, m, PACKETS[device][splice_pick])
    framer = tf.PacketFramer(device, max_packet_bytes=MAX_PACKET)
    sentinel = SENTINEL[device]
    got = _feed_all(framer, bytes(data) + b"".join(sentinel), cuts)
    for p in got:  # whatever came out is a structurally valid packet
        assert p.total_len % 32 == 0 and p.consumed <= p.total_len
        assert sum(8 + len(v) for v in p.tlvs.values()) <= p.total_len
    # the stream is in sync again within one packet: at most the first sentinel is lost
    frames = [p.frame_number for p in got]
    assert frames[-2:] == [1001, 1002]
    assert framer.packets == len(got)


STORM = int(os.environ.get("RADAR_AVOID_FUZZ_INPUTS", "0") or 0) or 20_000


@pytest.mark.slow
def test_mutation_storm_on_one_long_stream():
    """A million-input run without hypothesis' per-example cost (``make fuzz``).

    One framer reads one endless stream, as on a real port: each input is random bytes or 1-3
    valid packets with 1-4 random mutations, followed by three sentinel packets, cut into random
    reads. No exception may escape, the buffer stays under its limit, and after every input the
    stream is in sync again: the last two sentinels come out. ``RADAR_AVOID_FUZZ_INPUTS`` sets
    the number of inputs (20,000 in ``make test``).
    """
    rng = np.random.default_rng(2026)
    for device in DEVICES:
        framer = tf.PacketFramer(device, max_packet_bytes=MAX_PACKET)
        sentinel = b"".join(SENTINEL[device])
        base = PACKETS[device]
        n_inputs = STORM // len(DEVICES)
        for i in range(n_inputs):
            if rng.random() < 0.2:
                data = bytearray(
                    rng.integers(0, 256, int(rng.integers(0, 3000)), dtype=np.uint8)
                    .tobytes()
                    .replace(tf.MAGIC, b"")
                )
            else:
                data = bytearray(b"".join(base[k] for k in rng.integers(0, 3, rng.integers(1, 4))))
                for _ in range(int(rng.integers(1, 5))):
                    kind = ("flip", "insert", "delete", "truncate", "splice", "word")[
                        int(rng.integers(0, 6))
                    ]
                    pos = int(rng.integers(0, 1 << 20))
                    arg = {
                        "flip": int(rng.integers(0, 8)),
                        "insert": rng.integers(
                            0, 256, int(rng.integers(1, 65)), dtype=np.uint8
                        ).tobytes(),
                        "delete": int(rng.integers(1, 65)),
                        "truncate": None,
                        "splice": int(rng.integers(0, 1 << 20)),
                        "word": int(rng.integers(0, 1 << 32)),
                    }[kind]
                    data = _mutate(data, (kind, pos, arg), base[int(rng.integers(0, 3))])
            stream = bytes(data) + sentinel
            cuts = np.sort(rng.integers(0, len(stream) + 1, int(rng.integers(0, 6))))
            got = []
            for piece in np.split(np.frombuffer(stream, np.uint8), cuts):
                got += framer.feed(piece.tobytes())
                assert framer.buffered_bytes <= framer.buffer_limit_bytes
            frames = [p.frame_number for p in got]
            assert frames[-2:] == [1001, 1002], f"{device} input {i}: out of sync ({frames[-3:]})"
