"""The byte walks of ``avoid roc``'s log reader, in C where the extension is built.

`avoid/_scan_kernel.c` (compiled into ``avoid.detectors._safa_kernel``, loaded with ctypes by
`avoid.detectors._common.kernel_function`) holds two walks; each has its Python reference
here, used where the extension was not built, with the same results:

- `message_spans`: the records of one decompressed MCAP chunk, (channel id, payload start,
  payload stop) of every message record of the wanted channels. Any chunk that is not plain
  (a record cut short or running past the end, a message record shorter than its fixed
  fields) is walked by `message_spans_py`, the Python walk, which raises what the reader
  always raised on it.
- `scan_spans`: `avoid.wire.Codec.scan_spans` with the field walk of ``pb_scan_fields``
  instead of the numpy loop of `avoid.wire.walk_fields`; the checks after the walk (UTF-8,
  nested messages, packed sizes, uint32) are the codec's.

Pure: bytes and arrays in, arrays out.
"""

from __future__ import annotations

import ctypes
import struct

import numpy as np

from avoid import wire
from avoid.detectors._common import I64, I64_ARRAY, kernel_function

_VOID = ctypes.c_void_p
_U8_ARRAY = np.ctypeslib.ndpointer(np.uint8, flags="C_CONTIGUOUS")
_U64_ARRAY = np.ctypeslib.ndpointer(np.uint64, flags="C_CONTIGUOUS")

#: the record walk of ``_scan_kernel.c`` (None when the extension was not built); its
#: pointers are passed as addresses, so that a chunk costs one call
SPANS_KERNEL = kernel_function(
    "mcap_message_spans", [_VOID, I64, I64, _VOID, I64, _VOID, _VOID, _VOID]
)
#: the same over many chunks in one call
MANY_SPANS_KERNEL = kernel_function(
    "mcap_message_spans_many",
    [_VOID, I64, I64_ARRAY, I64_ARRAY, _VOID, I64, _VOID, _VOID, _VOID, I64_ARRAY],
)
#: the field walk of ``_scan_kernel.c`` (None when the extension was not built)
FIELDS_KERNEL = kernel_function(
    "pb_scan_fields",
    [
        _VOID,
        I64,
        I64,
        I64_ARRAY,
        I64_ARRAY,
        I64_ARRAY,
        I64,
        I64_ARRAY,
        I64,
        _U8_ARRAY,
        _U8_ARRAY,
        _U64_ARRAY,
        I64_ARRAY,
        I64_ARRAY,
    ],
)
#: the span gather of ``_scan_kernel.c`` (None when the extension was not built)
GATHER_KERNEL = kernel_function("gather_spans", [_VOID, I64, I64, I64_ARRAY, I64_ARRAY, _U8_ARRAY])

#: the packed varint decoder of ``_scan_kernel.c`` (None when the extension was not built)
VARINTS_KERNEL = kernel_function("packed_varints", [_VOID, I64, I64_ARRAY, _U64_ARRAY, I64_ARRAY])

MESSAGE_OPCODE = 0x05
MESSAGE_FIXED = 22  # a message record's channel id (u16), sequence (u32), log and publish time


def _address(buf) -> tuple[int, object]:
    """The address of a bytes-like object's first byte, and the array that keeps it alive."""
    view = np.frombuffer(buf, dtype=np.uint8)
    return (view.ctypes.data if view.size else 0), view


def message_spans_py(data: bytes, wanted) -> tuple[list, list, list]:
    """The Python walk of one chunk's records ``data``: channel ids, payload starts and
    stops (offsets in ``data``) of the message records of the channels in ``wanted``.

    Raises struct.error for a record header cut short and EOFError for a record past the
    end of the chunk, as the reader always did (its `LogError` quotes them).
    """
    unpack = struct.unpack_from
    channels, starts, stops = [], [], []
    off, n = 0, len(data)
    while off < n:
        opcode, length = unpack("<BQ", data, off)
        end = off + 9 + length
        if end > n:
            raise EOFError("a record runs past the end of its chunk")
        if opcode == MESSAGE_OPCODE:
            cid = unpack("<H", data, off + 9)[0]
            if cid in wanted:
                channels.append(cid)
                starts.append(min(off + 9 + MESSAGE_FIXED, end))  # a short record: empty
                stops.append(end)
        off = end
    return channels, starts, stops


class SpanWalker:
    """The message spans of many chunks of one buffer, walked chunk by chunk (`walk`, or
    `walk_all` for many at once) into growing arrays (`result`): the C walk where built,
    else, or where a chunk is not plain, the Python one (`message_spans_py`)."""

    def __init__(self, buf, wanted, capacity: int = 1024):
        self.buf = np.frombuffer(buf, dtype=np.uint8)
        self.memory = memoryview(self.buf)  # the buffer to write chunks into, at offsets
        self.wanted = set(wanted)
        self._address, self._view = _address(buf)
        self._table = np.zeros(1 << 16, dtype=np.uint8)
        self._table[[c for c in self.wanted if 0 <= c < 1 << 16]] = 1
        self._table_address = self._table.ctypes.data  # (ndarray.ctypes costs microseconds)
        self.count = 0
        self._grow(capacity)

    def put(self, at: int, data: bytes) -> None:
        """Write ``data`` into the buffer at ``at``, a larger buffer if it does not fit."""
        if at + len(data) > self.buf.size:
            bigger = np.empty(max(2 * self.buf.size, at + len(data)), dtype=np.uint8)
            bigger[:at] = self.buf[:at]
            self.buf = bigger
            self.memory = memoryview(bigger)
            self._address, self._view = _address(bigger)
        self._view[at : at + len(data)] = np.frombuffer(data, dtype=np.uint8)

    def _grow(self, capacity: int) -> None:
        out = np.zeros((3, capacity), dtype=np.int64)
        if getattr(self, "_out", None) is not None:
            out[:, : self.count] = self._out[:, : self.count]
        self._out = out
        self._capacity = capacity
        self._rows = [out.ctypes.data + k * out.strides[0] for k in range(3)]

    def walk(self, begin: int, end: int, kernel=True) -> None:
        """Add the spans of the chunk ``buf[begin:end]`` (``kernel`` False: the Python walk)."""
        if kernel and SPANS_KERNEL is not None and self._address:
            while True:
                row = self.count
                channel, start, stop = self._rows
                got = SPANS_KERNEL(
                    self._address,
                    begin,
                    end,
                    self._table_address,
                    self._capacity - row,
                    channel + 8 * row,
                    start + 8 * row,
                    stop + 8 * row,
                )
                if got >= 0:
                    self.count += got
                    return
                if got != -2:
                    break  # not plain: the Python walk says what is wrong
                self._grow(2 * self._capacity)
        channels, starts, stops = message_spans_py(bytes(self._view[begin:end]), self.wanted)
        n = len(channels)
        if self.count + n > self._capacity:
            self._grow(max(2 * self._capacity, self.count + n))
        at = slice(self.count, self.count + n)
        self._out[0, at] = channels
        self._out[1, at] = np.asarray(starts, dtype=np.int64) + begin
        self._out[2, at] = np.asarray(stops, dtype=np.int64) + begin
        self.count += n

    def walk_all(self, regions: list[tuple[int, int]]) -> None:
        """`walk` of the chunks ``buf[begin:end]`` of ``regions``, in order, in one C call
        where every chunk is plain."""
        if MANY_SPANS_KERNEL is None or SPANS_KERNEL is None or not self._address:
            for begin, end in regions:
                self.walk(begin, end)
            return
        begins = np.array([r[0] for r in regions], dtype=np.int64)
        ends = np.array([r[1] for r in regions], dtype=np.int64)
        state = np.array([0, self.count], dtype=np.int64)
        while state[0] < len(regions):
            channel, start, stop = self._rows
            status = MANY_SPANS_KERNEL(
                self._address,
                len(regions),
                begins,
                ends,
                self._table_address,
                self._capacity,
                channel,
                start,
                stop,
                state,
            )
            self.count = int(state[1])
            if status == -2:
                self._grow(2 * self._capacity)
            elif status == -1:  # not plain: the Python walk says what is wrong
                self.walk(int(begins[state[0]]), int(ends[state[0]]), kernel=False)
                state[:] = state[0] + 1, self.count

    def result(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(channel ids, starts, stops) of every span so far, offsets in the buffer."""
        return tuple(self._out[k, : self.count].copy() for k in range(3))


def message_spans(data, wanted, kernel=True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(channel ids, payload starts, payload stops) of the message records of the channels
    ``wanted`` in one chunk's records ``data``; errors of `message_spans_py`."""
    walker = SpanWalker(data, wanted)
    walker.walk(0, len(data), kernel=kernel)
    return walker.result()


def walk_fields_c(buf, begins, ends, slot_of, expected, n_slots: int):
    """`avoid.wire.walk_fields` in C (``pb_scan_fields``), the same results."""
    address, view = _address(buf)
    m = begins.size
    ok = np.ones(m, dtype=np.uint8)
    present = np.zeros((m, n_slots), dtype=np.uint8)
    values = np.zeros((m, n_slots), dtype=np.uint64)
    starts = np.zeros((m, n_slots), dtype=np.int64)
    stops = np.zeros((m, n_slots), dtype=np.int64)
    status = FIELDS_KERNEL(
        address,
        view.size,
        m,
        begins,
        ends,
        slot_of,
        slot_of.size,
        np.ascontiguousarray(expected[:n_slots], dtype=np.int64),
        n_slots,
        ok,
        present,
        values,
        starts,
        stops,
    )
    if status != 0:  # a payload outside the buffer: the numpy walk's IndexError
        return wire.walk_fields(buf, begins, ends, slot_of, expected, n_slots)
    return ok.view(bool), present.view(bool), values, starts, stops


def scan_spans(message_type: str, buf, begins, ends, codec: wire.Codec = wire.CODEC):
    """`avoid.wire.Codec.scan_spans` with the C field walk where it is built."""
    walk = walk_fields_c if FIELDS_KERNEL is not None else None
    return codec.scan_spans(message_type, buf, begins, ends, walk=walk)


def gather(buf, starts: np.ndarray, stops: np.ndarray) -> bytes | np.ndarray:
    """The bytes ``buf[starts[i]:stops[i]]`` concatenated (a uint8 array, or bytes)."""
    starts = np.ascontiguousarray(starts, dtype=np.int64)
    stops = np.ascontiguousarray(stops, dtype=np.int64)
    if GATHER_KERNEL is not None:
        address, view = _address(buf)
        out = np.empty(int((stops - starts).sum()), dtype=np.uint8)
        if address and GATHER_KERNEL(address, view.size, starts.size, starts, stops, out) == 0:
            return out
    view = memoryview(buf)
    return b"".join([view[a:b] for a, b in zip(starts.tolist(), stops.tolist())])


def packed_varints_joined(joined, sizes) -> tuple[np.ndarray, np.ndarray] | None:
    """`avoid.wire.packed_varints_joined` in C (``packed_varints``), the same results."""
    sizes = np.asarray(sizes, dtype=np.int64)
    address, view = _address(joined)
    if VARINTS_KERNEL is None or not address or (sizes < 0).any():
        return wire.packed_varints_joined(joined, sizes)
    bounds = np.zeros(sizes.size + 1, dtype=np.int64)
    np.cumsum(sizes, out=bounds[1:])
    if bounds[-1] > view.size:
        return wire.packed_varints_joined(joined, sizes)
    values = np.empty(int(bounds[-1]), dtype=np.uint64)
    offsets = np.empty(sizes.size + 1, dtype=np.int64)
    count = VARINTS_KERNEL(address, sizes.size, bounds, values, offsets)
    return None if count < 0 else (values[:count], offsets)
