"""The C walks of the log reader (`avoid.wire_kernel`, ``avoid/_scan_kernel.c``) give what
their references give, on fuzzed inputs (seeded): the protobuf field walk what numpy's
`avoid.wire.walk_fields` gives (ok, present, values, start, stop, bit for bit, where ok is
False too), the MCAP record walk what the Python walk gives (the same spans, or the chunk left
to the Python walk where it raises), the packed varints and the span gather what numpy and
bytes give."""

import struct
from pathlib import Path

import numpy as np
import pytest

from avoid import wire, wire_kernel
from avoid.frames import Detection, Labels, NlosTarget
from radar_driver.sim.simulator import Simulator
from replay.reader import open_log

pytestmark = pytest.mark.skipif(
    wire_kernel.FIELDS_KERNEL is None, reason="the C extension is not built here"
)
GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden-messages.mcap"


@pytest.fixture(scope="module")
def payloads():
    """(message type, payload) of every message type: the golden log's, and frames and labels
    of the simulator (a seq past 127, a label past 2**14)."""
    with open_log(GOLDEN) as log:
        out = [(m.message_type, m.payload) for m in log.messages()]
    out = [(t, p) for t, p in out if t in wire.CODEC.classes]
    frame, truth = Simulator("aisle", seed=4).frame(130)
    out.append(("RadarFrame", wire.encode(frame)[1]))
    out.append(("Labels", wire.encode(Labels("front", 9, -3, 1, (3, 127, 70000), "sim"))[1]))
    for nested in (
        frame.config,
        Detection(5, 0.37, -0.2, 0.99, 0.5),
        NlosTarget(7, 2, 31, 12, True),
    ):
        out.append(wire.encode(nested))
    assert {t for t, _ in out} == set(wire.CODEC.classes)
    return out


def _mutants(rng, payload: bytes, others: list[bytes], n: int) -> list[bytes]:
    """``n`` mutants of ``payload``: byte flips, truncations, a field duplicated, inserted
    and deleted bytes, random bytes, two payloads joined; the payload itself first."""
    out = [payload]
    while len(out) < n:
        buf = bytearray(payload)
        kind = int(rng.integers(7))
        at = int(rng.integers(len(buf) + 1))
        if kind == 0 and buf:  # flips
            for _ in range(int(rng.integers(1, 5))):
                buf[int(rng.integers(len(buf)))] = int(rng.integers(256))
        elif kind == 1:  # cut
            del buf[at:]
        elif kind == 2:  # the first fields again, whole or cut
            buf += buf[: int(rng.integers(1, 40))]
        elif kind == 3:
            buf[at:at] = rng.integers(0, 256, int(rng.integers(1, 12)), dtype=np.uint8).tobytes()
        elif kind == 4:
            del buf[at : at + int(rng.integers(1, 12))]
        elif kind == 5:
            buf = bytearray(rng.integers(0, 256, int(rng.integers(0, 64)), dtype=np.uint8))
        else:
            buf += others[int(rng.integers(len(others)))]
        out.append(bytes(buf))
    return out


def _in_one_buffer(rng, parts: list[bytes]):
    """``parts`` in one buffer with random bytes between them (what lies past a payload's
    end is another record's, as in a chunk), and their (begins, ends)."""
    pieces, begins, ends, at = [], [], [], 0
    for p in parts:
        gap = rng.integers(0, 256, int(rng.integers(0, 4)), dtype=np.uint8).tobytes()
        pieces += [gap, p]
        at += len(gap)
        begins.append(at)
        at += len(p)
        ends.append(at)
    if rng.integers(2):  # sometimes a payload ends the buffer
        pieces.append(rng.integers(0, 256, 3, dtype=np.uint8).tobytes())
    return b"".join(pieces), np.array(begins, np.int64), np.array(ends, np.int64)


def test_the_c_field_walk_is_the_numpy_walk_on_fuzzed_payloads(payloads):
    rng = np.random.default_rng(20261217)
    calls = []

    def both(buf, begins, ends, slot_of, expected, n_slots):
        want = wire.walk_fields(buf, begins, ends, slot_of, expected, n_slots)
        got = wire_kernel.walk_fields_c(buf, begins, ends, slot_of, expected, n_slots)
        for w, g in zip(want, got):
            if w.ndim == 2:  # numpy's extra column (unknown fields) is never written
                assert not w[:, n_slots].any()
                w = w[:, :n_slots]
            assert w.dtype == g.dtype and np.array_equal(w, g)
        calls.append(begins.size)
        return want

    cases, given_up, read = 0, 0, {}
    by_type: dict[str, list[bytes]] = {}
    for message_type, payload in payloads:
        by_type.setdefault(message_type, []).append(payload)
    for message_type, bases in by_type.items():
        others = [p for _, p in payloads]
        parts = [m for p in bases for m in _mutants(rng, p, others, 400)]
        buf, begins, ends = _in_one_buffer(rng, parts)
        ok, fields = wire.CODEC.scan_spans(message_type, buf, begins, ends, walk=both)
        # and the scan with the C walk (the checks after it the codec's) is the numpy scan
        ok_c, fields_c = wire_kernel.scan_spans(message_type, buf, begins, ends)
        assert np.array_equal(ok, ok_c) and fields.keys() == fields_c.keys()
        for number, (p, a, b) in fields.items():
            pc, ac, bc = fields_c[number]
            assert np.array_equal(p, pc) and np.array_equal(a, ac)
            assert (b is None and bc is None) or np.array_equal(b, bc)
        # and some alone in a buffer they end: the 10-byte window of a varint read past it
        for i in rng.choice(len(parts), 60, replace=False).tolist():
            alone = parts[i]
            wire.CODEC.scan_spans(message_type, alone, np.array([0]), np.array([len(alone)]), both)
            cases += 1
        read[message_type] = bool(ok[0])
        given_up += int((~ok).sum())
        cases += len(parts)
    assert cases >= 4000 and sum(calls) == cases and given_up > 1000
    assert read["RadarFrame"] and read["Labels"]  # the plain payloads of avoid roc are read


def test_the_c_field_walk_leaves_a_payload_outside_the_buffer_to_numpy():
    # Given a span past the end of the buffer (no caller gives one), the numpy walk's result
    buf, begins, ends = b"\x10\x01\x18", np.array([0]), np.array([5])
    ok, fields = wire_kernel.scan_spans("Labels", buf, begins, ends)
    ok_np, fields_np = wire.CODEC.scan_spans("Labels", buf, begins, ends)
    assert ok.tolist() == ok_np.tolist() == [False]
    assert all(np.array_equal(fields[n][0], fields_np[n][0]) for n in fields)


def _records(rng, n: int) -> bytes:
    """One chunk's records: messages of channels 1, 2, 3 and 7, a few of other kinds."""
    out = bytearray()
    for _ in range(n):
        if rng.random() < 0.8:
            channel = int(rng.choice([1, 2, 3, 7]))
            payload = rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8).tobytes()
            body = struct.pack("<HIQQ", channel, 5, 10, 11) + payload
            out += struct.pack("<BQ", 0x05, len(body)) + body
        else:
            body = rng.integers(0, 256, int(rng.integers(0, 30)), dtype=np.uint8).tobytes()
            out += struct.pack("<BQ", int(rng.choice([0x03, 0x04, 0x0C, 0x55])), len(body)) + body
    return bytes(out)


def _python_walk(data: bytes, wanted):
    try:
        return wire_kernel.message_spans_py(data, wanted)
    except Exception as exc:  # noqa: BLE001 (the walk's own errors: struct's, EOFError)
        return type(exc), str(exc)


def test_the_c_record_walk_is_the_python_walk_on_fuzzed_chunks():
    rng = np.random.default_rng(7)
    wanted = {2, 7}
    kinds = {"spans": 0, "raised": 0}
    for case in range(3000):
        data = bytearray(_records(rng, int(rng.integers(0, 12))))
        kind = case % 4
        if kind == 1 and data:  # flips, in the headers as well
            for _ in range(int(rng.integers(1, 4))):
                data[int(rng.integers(len(data)))] = int(rng.integers(256))
        elif kind == 2:
            del data[int(rng.integers(len(data) + 1)) :]
        elif kind == 3:
            data = bytearray(rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8))
        data = bytes(data)
        want = _python_walk(data, wanted)
        # the C walk, where it walks the chunk, gives the Python walk's spans
        table = np.zeros(1 << 16, np.uint8)
        table[list(wanted)] = 1
        out = np.zeros((3, 64), np.int64)
        view = np.frombuffer(data + b"\0", np.uint8)  # never an empty buffer's NULL
        status = wire_kernel.SPANS_KERNEL(
            view.ctypes.data, 0, len(data), table.ctypes.data, 64, *(r.ctypes.data for r in out)
        )
        if isinstance(want[0], type):
            kinds["raised"] += 1
            assert status == -1  # a chunk the Python walk raises on is left to it
            with pytest.raises(want[0]) as err:
                wire_kernel.message_spans(data, wanted)
            assert str(err.value) == want[1]
            continue
        kinds["spans"] += 1
        got = wire_kernel.message_spans(data, wanted)
        assert [x.tolist() for x in got] == [list(x) for x in want]
        if status >= 0:
            assert [out[k, :status].tolist() for k in range(3)] == [list(x) for x in want]
        else:  # only a chunk with a message record shorter than its fixed fields
            assert status == -1 and any(
                data[o] == 0x05 and struct.unpack_from("<Q", data, o + 1)[0] < 22
                for o in _record_offsets(data)
            )
    assert kinds["spans"] > 1000 and kinds["raised"] > 500


def _record_offsets(data: bytes):
    off = 0
    while off + 9 <= len(data):
        yield off
        off += 9 + struct.unpack_from("<Q", data, off + 1)[0]


def test_the_record_walk_grows_past_its_first_capacity_and_walks_chunk_by_chunk():
    rng = np.random.default_rng(3)
    chunks = [_records(rng, 1500), b"", _records(rng, 40)]
    buf = np.frombuffer(b"".join(chunks), np.uint8)
    walker = wire_kernel.SpanWalker(buf, {1, 3}, capacity=16)
    at, want = 0, [[], [], []]
    for c in chunks:
        walker.walk(at, at + len(c))
        for k, x in enumerate(wire_kernel.message_spans_py(c, {1, 3})):
            want[k] += [v + (at if k else 0) for v in x]
        at += len(c)
    assert [x.tolist() for x in walker.result()] == want and len(want[0]) > 500


def test_packed_varints_and_the_gather_are_numpys_and_bytes():
    rng = np.random.default_rng(5)
    for _ in range(300):
        values = [
            rng.integers(0, 2 ** int(rng.integers(1, 63)), int(rng.integers(0, 6)))
            for _ in range(4)
        ]
        parts = [b"".join(wire._varint(int(v)) for v in vs) for vs in values]
        if rng.integers(3) == 0 and any(parts):  # a cut or flipped field
            i = int(np.flatnonzero([len(p) for p in parts])[0])
            parts[i] = parts[i][:-1] + bytes([int(rng.integers(256))])
        joined = b"".join(parts)
        sizes = np.array([len(p) for p in parts], np.int64)
        want = wire.packed_varints_joined(joined, sizes)
        got = wire_kernel.packed_varints_joined(joined, sizes)
        assert (want is None and got is None) or (
            np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
        )
        starts = np.cumsum(sizes) - sizes
        gathered = wire_kernel.gather(joined, starts[::-1], (starts + sizes)[::-1])
        assert bytes(gathered) == b"".join(parts[::-1])


def test_walk_all_walks_the_chunks_of_walk_in_one_call_and_leaves_the_odd_one_to_python():
    rng = np.random.default_rng(9)
    short = struct.pack("<BQ", 0x05, 4) + b"\x01\x00\x00\x00"  # a message record cut short
    chunks = [_records(rng, 900), b"", short + _records(rng, 30), _records(rng, 400)]
    buf = np.frombuffer(b"".join(chunks), np.uint8)
    bounds = np.cumsum([0] + [len(c) for c in chunks])
    regions = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
    one_by_one = wire_kernel.SpanWalker(buf, {2, 3}, capacity=8)
    for begin, end in regions:
        one_by_one.walk(begin, end)
    at_once = wire_kernel.SpanWalker(buf, {2, 3}, capacity=8)
    at_once.walk_all(regions)
    want = [x.tolist() for x in one_by_one.result()]
    assert [x.tolist() for x in at_once.result()] == want and len(want[0]) > 500
    # a chunk that does not walk raises as the Python walk does
    with pytest.raises(EOFError, match="past the end of its chunk"):
        wire_kernel.SpanWalker(buf, {2}).walk_all([(0, bounds[1] - 1)])
