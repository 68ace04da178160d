"""Protobuf payloads of the messages on Zenoh and in MCAP, derived from the message contract.

`Codec` builds the schemas (a `FileDescriptorProto`, package ``radar_avoid``, no protoc) and
the encoder and decoder of every message from the ``WIRE`` tables of `avoid.frames`: one
generic path, no branch per message type. `FILE_DESCRIPTOR_SET` is the serialized set an MCAP
writer registers as the schema of every channel. Arrays are packed: a 256-bin float32 profile
is 1 kB, a complex [8, 256] bins array 16 kB; numpy float arrays are written from their bytes
(10x faster than filling repeated fields from lists, the same message once parsed).

Distances use IEEE floats, so inf (seen and free) and nan (not seen) survive the round trip
exactly.

`Codec.scan_spans` reads a few fields of many payloads from their bytes, in place in one buffer
(``avoid roc``); its field walk is numpy's (`walk_fields`) here, and has a C twin with the same
results (`avoid.wire_kernel`, which this layer does not import).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterable

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from avoid.errors import InputError
from avoid.frames import MESSAGES, WireField

PACKAGE = "radar_avoid"
_F = descriptor_pb2.FieldDescriptorProto
_TYPES = {
    "double": _F.TYPE_DOUBLE,
    "float": _F.TYPE_FLOAT,
    "int64": _F.TYPE_INT64,
    "uint32": _F.TYPE_UINT32,
    "uint64": _F.TYPE_UINT64,
    "bool": _F.TYPE_BOOL,
    "string": _F.TYPE_STRING,
    "bytes": _F.TYPE_BYTES,
}
_CONVERT = {
    "double": float,
    "float": float,
    "int64": int,
    "uint32": int,
    "uint64": int,
    "bool": bool,
    "string": str,
    "bytes": bytes,
}
_DTYPES = {
    "double": np.float64,
    "float": np.float32,
    "int64": np.int64,
    "uint32": np.int64,
    "uint64": np.int64,
    "bool": bool,
}
_PACKED = {"float": "<f4", "double": "<f8"}  # written from an array's bytes


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if not value:
            out.append(byte)
            return bytes(out)
        out.append(byte | 0x80)


def _packed(number: int, values, dtype: str) -> bytes:
    """One packed repeated float/double field as protobuf writes it (tag, length, values)."""
    data = np.ascontiguousarray(values, dtype=dtype).tobytes()
    return _varint(number << 3 | 2) + _varint(len(data)) + data if data else b""


def _defaults(cls) -> dict:
    """The attribute defaults of a message class (a dataclass or a named tuple)."""
    if dataclasses.is_dataclass(cls):
        out = {}
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                out[f.name] = f.default
            elif f.default_factory is not dataclasses.MISSING:
                out[f.name] = f.default_factory()
        return out
    return dict(getattr(cls, "_field_defaults", {}))


def _get(message, path: str):
    for part in path.split("."):
        message = getattr(message, part)
    return message


class Codec:
    """The schemas, encoder and decoder of a set of message classes, each with a ``WIRE``
    table (`avoid.frames.WireField`).

    >>> from avoid.frames import Labels
    >>> codec = Codec([Labels])
    >>> codec.decode(*codec.encode(Labels("front", 7, 1, 2, (4, 9), "sim"))).bins
    (4, 9)
    """

    def __init__(self, messages: Iterable[type], package: str = PACKAGE):
        self.package = package
        self.classes: dict[str, type] = {cls.__name__: cls for cls in messages}
        for cls in self.classes.values():
            self._check(cls)
        self.file_descriptor = self._file_descriptor()
        pool = descriptor_pool.DescriptorPool()
        pool.Add(self.file_descriptor)
        self.proto = {
            name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{package}.{name}"))
            for name in self.classes
        }
        self.file_descriptor_set = descriptor_pb2.FileDescriptorSet(
            file=[self.file_descriptor]
        ).SerializeToString()
        self._scan_tables: dict[str, dict] = {}
        self._signed: dict[str, list[int]] = {}
        self._hints = {
            name: typing.get_type_hints(cls) if dataclasses.is_dataclass(cls) else {}
            for name, cls in self.classes.items()
        }
        # a repeated field read empty takes its attribute's default, if it has one
        # (Mount.position_m: (0, 0, 0)); computed once per field
        self._empty = {name: self._empty_defaults(name) for name in self.classes}
        # messages of plain scalar fields only (Detection, NlosTarget): one add() per item
        self._flat = {
            name: [(w.name, w.name, _CONVERT[w.kind]) for w in cls.WIRE]
            for name, cls in self.classes.items()
            if all(
                isinstance(w.kind, str) and not (w.repeated or w.path or w.role) for w in cls.WIRE
            )
        }

    def _check(self, cls) -> None:
        wire = getattr(cls, "WIRE", None)
        if not wire:
            raise InputError(f"message {cls.__name__} has no WIRE table")
        numbers = [f.number for f in wire]
        names = [f.name for f in wire]
        if len(set(numbers)) != len(numbers) or len(set(names)) != len(names):
            raise InputError(f"message {cls.__name__}: a field number or name used twice")
        for f in wire:
            if isinstance(f.kind, type) and f.kind.__name__ not in self.classes:
                raise InputError(
                    f"message {cls.__name__}.{f.name}: nested {f.kind.__name__} "
                    "is not in the codec's messages"
                )

    def _file_descriptor(self) -> descriptor_pb2.FileDescriptorProto:
        fd = descriptor_pb2.FileDescriptorProto(
            name=f"{self.package}.proto", package=self.package, syntax="proto3"
        )
        for name, cls in self.classes.items():
            msg = fd.message_type.add(name=name)
            for w in cls.WIRE:
                f = msg.field.add(
                    name=w.name,
                    number=w.number,
                    label=_F.LABEL_REPEATED if w.repeated else _F.LABEL_OPTIONAL,
                )
                if isinstance(w.kind, type):
                    f.type, f.type_name = _F.TYPE_MESSAGE, f".{self.package}.{w.kind.__name__}"
                else:
                    f.type = _TYPES[w.kind]
        return fd

    def schema_name(self, message_type: str) -> str:
        """Full protobuf name of one of the messages, e.g. ``radar_avoid.RadarFrame``."""
        return f"{self.package}.{message_type}"

    # ------------------------------------------------------------------------- encode

    def encode(self, message) -> tuple[str, bytes]:
        """(message type, payload bytes) of a message of the codec."""
        name = type(message).__name__
        if self.classes.get(name) is not type(message):
            raise InputError(f"no wire format for {name}")
        pb = self.proto[name]()
        tail: list[bytes] = []
        self._fill(pb, message, type(message), tail)
        return name, pb.SerializeToString() + b"".join(tail)

    def _fill(self, pb, message, cls, tail: list[bytes] | None) -> None:
        """Set ``pb`` from ``message``; packed float arrays go to ``tail`` (the top level)."""
        for w in cls.WIRE:
            value = _get(message, w.path or w.name)
            if w.role == "present":
                setattr(pb, w.name, value is not None)
            elif w.role in ("rows", "real", "imag"):
                if value is None:
                    continue
                b = np.asarray(value, np.complex64)
                if b.ndim != 2:
                    raise InputError(
                        f"{cls.__name__}.{w.path}: a [rows, n] array, got shape {b.shape}"
                    )
                if w.role == "rows":
                    setattr(pb, w.name, b.shape[0])
                else:
                    part = b.real if w.role == "real" else b.imag
                    self._repeated(pb, w, part, tail)
            elif value is None:
                continue  # an optional attribute left unset
            elif isinstance(w.kind, type):
                if w.repeated:
                    field = getattr(pb, w.name)
                    flat = self._flat.get(w.kind.__name__)
                    for item in value:
                        if flat is not None:
                            field.add(**{n: conv(getattr(item, a)) for n, a, conv in flat})
                        else:
                            self._fill(field.add(), item, w.kind, None)
                else:
                    self._fill(getattr(pb, w.name), value, w.kind, None)
            elif w.repeated:
                self._repeated(pb, w, value, tail)
            else:
                setattr(pb, w.name, _CONVERT[w.kind](value))

    @staticmethod
    def _repeated(pb, w: WireField, values, tail: list[bytes] | None) -> None:
        if tail is not None and w.kind in _PACKED and isinstance(values, np.ndarray):
            tail.append(_packed(w.number, values.ravel(), _PACKED[w.kind]))
        else:
            convert = _CONVERT[w.kind]
            getattr(pb, w.name)[:] = [convert(v) for v in np.asarray(values).ravel().tolist()]

    # ------------------------------------------------------------------------- decode

    def decode(self, message_type: str, payload: bytes):
        """The message of a payload; `InputError` when the type is unknown or it does not
        parse."""
        return self._build(self.parse(message_type, payload), message_type)

    def parse(self, message_type: str, payload: bytes):
        """The protobuf object of a payload, without building the message: for a reader that
        wants a few fields of many frames fast (`replay.flight`, `replay.roc`); `InputError`
        when the type is unknown or the payload does not parse."""
        if message_type not in self.classes:
            raise InputError(f"unknown message type {message_type!r}")
        pb = self.proto[message_type]()
        try:
            pb.ParseFromString(bytes(payload))
        except Exception as exc:  # noqa: BLE001 (protobuf's DecodeError, and others on garbage)
            raise InputError(f"{message_type}: payload does not parse ({exc})") from None
        return pb

    def scan(self, message_type: str, payload: bytes) -> dict[int, object] | None:
        """`scan_many` of one payload: ``{field number: value}`` of the fields it holds (an
        int for a varint, a ``(start, stop)`` byte range for a length-delimited field), or
        None where `scan_many` gives up on it."""
        ok, fields = self.scan_many(message_type, [payload])
        if not ok[0]:
            return None
        out: dict[int, object] = {}
        for number, (present, first, second) in fields.items():
            if present[0]:
                out[number] = int(first[0]) if second is None else (int(first[0]), int(second[0]))
        return out

    def scan_many(self, message_type: str, payloads) -> tuple[np.ndarray, dict]:
        """The fields of many payloads of one type, read from their bytes, all payloads at
        once, without building protobuf objects: for a reader that takes a few fields, among
        them large packed arrays, of many messages (`replay.roc`, through `scan_spans`).

        Returns ``ok`` (bool [payloads]) and, per field number of the message, ``(present,
        values, None)`` for a varint field (uint64 values; int64 for an int64 field, in two's
        complement; 0/1 for bool) or ``(present, start, stop)`` for a length-delimited one (a packed array, a
        string, a nested message: its byte range in its payload). Fixed-width fields are
        checked, not returned. ``ok`` is False where the payload is not in the plain form a
        writer of this codec gives (a field twice, an unpacked repeated field, a wire type
        that is not the field's, a group, a uint32 past 32 bits) or does not parse: there
        `parse` is the judge, whose result, or error, is the same message. A string is
        checked to be UTF-8 and a nested message to parse, as `parse` checks them (each
        distinct value once); a packed float array to hold whole values; packed varints are
        left to `packed_varints`.
        """
        sizes = np.fromiter((len(x) for x in payloads), dtype=np.int64, count=len(payloads))
        ends = np.cumsum(sizes)
        return self.scan_spans(message_type, b"".join(payloads), ends - sizes, ends)

    def scan_spans(
        self, message_type: str, buf, begins: np.ndarray, ends: np.ndarray, walk=None
    ) -> tuple[np.ndarray, dict]:
        """`scan_many` of the payloads ``buf[begins[i]:ends[i]]`` of one buffer (bytes or
        bytearray: the decompressed chunks of a log, read in place), with the same results;
        starts and stops are relative to each payload's begin.

        ``walk`` is the field walk (`walk_fields`'s arguments and results): the numpy loop
        of this module by default, the C one of `avoid.wire_kernel` (the same results) for
        a reader of many payloads. The checks after it (UTF-8, nested messages, packed
        sizes, uint32, bool) are this module's either way.
        """
        table = self._scan_tables.get(message_type)
        if table is None:
            if message_type not in self.classes:
                raise InputError(f"unknown message type {message_type!r}")
            table = self._scan_tables[message_type] = self._scan_table(message_type)
        begins = np.ascontiguousarray(begins, dtype=np.int64)
        ends = np.ascontiguousarray(ends, dtype=np.int64)
        numbers = sorted(table)
        n_slots = len(numbers)
        slot_of = np.full(max(numbers, default=0) + 2, -1, dtype=np.int64)
        slot_of[numbers] = np.arange(n_slots)
        expected = np.array([-1 if table[n][0] is None else table[n][0] for n in numbers] + [-2])
        ok, present, values, starts, stops = (walk or walk_fields)(
            buf, begins, ends, slot_of, expected, n_slots
        )
        fields = {}
        for k, number in enumerate(numbers):
            if table[number][0] == 2:
                fields[number] = (present[:, k], starts[:, k].copy(), stops[:, k].copy())
            else:
                fields[number] = (present[:, k], values[:, k].copy(), None)
        for number, (_, check) in table.items():
            if check is not None:
                check(buf, begins, fields[number], ok)
        for number in self._signed[message_type]:  # int64: two's complement
            present, values, _ = fields[number]
            fields[number] = (present, values.view(np.int64), None)
        return ok, fields

    def _scan_table(self, message_type: str) -> dict:
        """{field number: (wire type or None, check or None)} of `scan_many`: None for a
        field it does not read (a repeated message or string: `parse` reads those)."""
        table = {}
        self._signed[message_type] = [
            f.number
            for f in self.proto[message_type].DESCRIPTOR.fields
            if f.type == _FDP.TYPE_INT64 and not f.is_repeated
        ]
        for f in self.proto[message_type].DESCRIPTOR.fields:
            repeated = f.is_repeated
            if f.type == _FDP.TYPE_MESSAGE:
                table[f.number] = (
                    (None, None)
                    if repeated
                    else (
                        2,
                        _distinct_check(_parses(message_factory.GetMessageClass(f.message_type))),
                    )
                )
            elif f.type == _FDP.TYPE_STRING:
                table[f.number] = (None, None) if repeated else (2, _distinct_check(_utf8))
            elif f.type in (_FDP.TYPE_FLOAT, _FDP.TYPE_DOUBLE):
                size = 4 if f.type == _FDP.TYPE_FLOAT else 8
                table[f.number] = (
                    (2, _packed_check(size)) if repeated else (5 if size == 4 else 1, None)
                )
            elif f.type in (_FDP.TYPE_UINT32, _FDP.TYPE_UINT64, _FDP.TYPE_INT64, _FDP.TYPE_BOOL):
                table[f.number] = (2, None) if repeated else (0, _INT_CHECKS.get(f.type))
            else:
                table[f.number] = (None, None)
        return table

    def _build(self, pb, name: str):
        cls = self.classes[name]
        kwargs: dict = {}
        nested: dict[str, dict] = {}
        present: dict[str, bool] = {}
        parts: dict[str, dict] = {}
        for w in cls.WIRE:
            if w.role == "derived":
                continue
            raw = getattr(pb, w.name)
            if w.role == "present":
                present[w.path] = bool(raw)
                continue
            if w.role in ("rows", "real", "imag"):
                parts.setdefault(w.path, {})[w.role] = raw
                continue
            target = w.path or w.name
            if isinstance(w.kind, type):
                sub = w.kind.__name__
                value = (
                    tuple(self._build(x, sub) for x in raw) if w.repeated else self._build(raw, sub)
                )
            elif w.repeated:
                if w.array:
                    value = np.array(raw, _DTYPES[w.kind])
                else:
                    value = tuple(raw)
                    if w.length:
                        value = value if len(value) == w.length else None
                    elif not value:
                        value = self._empty[name].get(target, value)
            else:
                value = raw
            if "." in target:
                head, attr = target.split(".", 1)
                nested.setdefault(head, {})[attr] = value
            else:
                kwargs[target] = value
        for attr, is_set in present.items():
            if not is_set:
                kwargs[attr] = None
        for attr, got in parts.items():
            kwargs[attr] = self._complex(name, got)
        for head, values in nested.items():
            kwargs[head] = self._hints[name][head](**values)
        return cls(**kwargs)

    def _empty_defaults(self, name: str) -> dict:
        """{attribute path: its default} of the repeated tuple fields of message ``name``."""
        out = {}
        for w in self.classes[name].WIRE:
            if w.repeated and not (w.array or w.length or w.role or isinstance(w.kind, type)):
                target = w.path or w.name
                head, _, attr = target.rpartition(".")
                owner = self._hints[name][head] if head else self.classes[name]
                defaults = _defaults(owner)
                if attr in defaults:
                    out[target] = defaults[attr]
        return out

    @staticmethod
    def _complex(name: str, got: dict):
        rows = int(got.get("rows", 0))
        if not rows:
            return None
        re = np.array(got.get("real", ()), np.float32)
        im = np.array(got.get("imag", ()), np.float32)
        if re.size != im.size or re.size % rows:
            raise InputError(
                f"{name}: bins of size {re.size} (imaginary {im.size}) do not make {rows} rows"
            )
        return (re + 1j * im).astype(np.complex64).reshape(rows, -1)


def walk_fields(buf, begins, ends, slot_of, expected, n_slots: int):
    """The field walk of `Codec.scan_spans`, all payloads at once with numpy: one field of
    every payload not yet done per step. ``buf`` bytes-like, payload i ``buf[begins[i]:
    ends[i]]``; ``slot_of`` the slot of each field number (-1: not read, and the last entry,
    which larger numbers take), ``expected`` the wire type of each slot (-1: a field that
    sends the payload to `Codec.parse`), plus one entry for the unknown fields.

    Returns ok (bool [m]), present (bool), values (uint64), starts and stops (int64, relative
    to each payload's begin), each [m, n_slots + 1] (the last column: unknown fields, left
    empty). ``ok`` is False for a payload with a field twice, a wire type that is not its
    field's, a field number 0, a tag past 32 bits or longer than 5 bytes (protobuf refuses
    both), a bad varint, a length past its end or a group.
    """
    buf = np.frombuffer(buf, dtype=np.uint8)
    m = begins.size
    present = np.zeros((m, n_slots + 1), dtype=bool)  # the last column: unknown fields
    values = np.zeros((m, n_slots + 1), dtype=np.uint64)
    starts = np.zeros((m, n_slots + 1), dtype=np.int64)
    stops = np.zeros((m, n_slots + 1), dtype=np.int64)
    ok = np.ones(m, dtype=bool)
    pos = begins.copy()
    idx = np.flatnonzero(pos < ends)
    while idx.size:
        end = ends[idx]
        key, at, good = _varints_at(buf, pos[idx], end)
        number, wire_type = key >> np.uint64(3), (key & np.uint64(7)).astype(np.int64)
        good &= (number > 0) & (key < (1 << 32)) & (at - pos[idx] <= 5)  # protobuf's tags
        v, after, g = _varints_at(buf, at, end)
        is_var, is_len = wire_type == 0, wire_type == 2
        fixed = np.where(wire_type == 1, 8, np.where(wire_type == 5, 4, 0))
        length = np.where(is_len & (v < (1 << 62)), v, 0).astype(np.int64)
        start = np.where(is_len, after, at)
        stop = np.where(is_var, after, np.where(is_len, after + length, at + fixed))
        good &= (is_var | is_len | (fixed > 0)) & (stop <= end)
        good &= ~(is_var | is_len) | (g & (~is_len | (v < (1 << 62))))
        slot = slot_of[np.minimum(number, slot_of.size - 1).astype(np.int64)]
        slot = np.where(slot < 0, n_slots, slot)
        known = slot < n_slots
        rows = idx
        bad = known & ((wire_type != expected[slot]) | present[rows, slot])
        ok[rows[bad | ~good]] = False
        keep = good & known
        r, c = rows[keep], slot[keep]
        present[r, c] = True
        values[r, c] = v[keep]
        starts[r, c] = start[keep] - begins[r]
        stops[r, c] = stop[keep] - begins[r]
        pos[idx] = np.where(good, stop, end)
        idx = idx[good & (stop < end)]
    return ok, present, values, starts, stops


def _varints_at(buf: np.ndarray, pos: np.ndarray, ends: np.ndarray):
    """The varints starting at ``pos`` in ``buf``, each to end before its ``ends``: (uint64
    values, positions after them, valid), valid False for a varint cut short or longer than
    the 10 bytes of a 64-bit value."""
    if buf.size == 0:
        return np.zeros(pos.size, np.uint64), pos + 1, np.zeros(pos.size, dtype=bool)
    window = buf[np.minimum(pos[:, None] + np.arange(10), buf.size - 1)]
    more = window >= 0x80
    length = np.argmin(more, axis=1) + 1  # the first byte without the continuation bit
    good = ~more.all(axis=1) & (pos + length <= ends)
    good &= (length < 10) | (window[:, 9] <= 1)
    keep = np.arange(10) < length[:, None]
    parts = (window & 0x7F).astype(np.uint64) << (7 * np.arange(10, dtype=np.uint64))
    values = np.where(keep, parts, np.uint64(0)).sum(axis=1, dtype=np.uint64)
    return values, pos + length, good


def _distinct_check(valid):
    """A check of `Codec.scan_many` that judges each distinct value of a length-delimited
    field once with ``valid(bytes) -> bool``: the rows holding the first row's value (in a
    log, nearly all: one radar id, one config) found at once with numpy, the others one by
    one."""

    def check(joined, begins, field, ok):
        present, start, stop = field
        rows = np.flatnonzero(present & ok)
        if not rows.size:
            return
        buf = np.frombuffer(joined, dtype=np.uint8)
        lo, hi = begins[rows] + start[rows], begins[rows] + stop[rows]
        first = buf[lo[0] : hi[0]]
        same = (hi - lo) == first.size
        picks = np.flatnonzero(same)
        step = max(1, (1 << 20) // max(first.size, 1))  # at most 1 M bytes compared at a time
        for k in range(0, picks.size if first.size else 0, step):
            part = picks[k : k + step]
            same[part] = (buf[lo[part, None] + np.arange(first.size)] == first).all(axis=1)
        verdicts = {bytes(first): valid(bytes(first))}
        if not verdicts[bytes(first)]:
            ok[rows[same]] = False
        others = ~same
        for row, a, b in zip(rows[others].tolist(), lo[others].tolist(), hi[others].tolist()):
            raw = bytes(buf[a:b])
            verdict = verdicts.get(raw)
            if verdict is None:
                verdict = verdicts[raw] = valid(raw)
            if not verdict:
                ok[row] = False

    return check


def _utf8(raw: bytes) -> bool:
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def _parses(proto_class):
    def valid(raw: bytes) -> bool:
        try:
            proto_class.FromString(raw)
        except Exception:  # noqa: BLE001 (protobuf's DecodeError, and others on garbage)
            return False
        return True

    return valid


def _packed_check(size: int):
    def check(joined, begins, field, ok):
        present, start, stop = field
        ok &= ~present | ((stop - start) % size == 0)

    return check


def _uint32_check(joined, begins, field, ok):
    present, values, _ = field
    ok &= ~present | (values < 1 << 32)  # protobuf would keep the low 32 bits


def _bool_check(joined, begins, field, ok):
    present, values, _ = field
    values[present] = values[present] != 0


_FDP = descriptor_pb2.FieldDescriptorProto
_INT_CHECKS = {_FDP.TYPE_UINT32: _uint32_check, _FDP.TYPE_BOOL: _bool_check}


def packed_varints(parts) -> tuple[np.ndarray, np.ndarray] | None:
    """The values of packed repeated varint fields, given as the bytes of each (without tag
    and length), decoded for all at once: (values as uint64, offsets) with field i's values
    ``values[offsets[i]:offsets[i + 1]]``. None when a field's bytes do not end on a whole
    varint or a varint is longer than 9 bytes (the caller then asks `Codec.parse`).

    >>> values, offsets = packed_varints([bytes([4, 9]), b"", bytes([0x96, 0x01])])
    >>> values.tolist(), offsets.tolist()
    ([4, 9, 150], [0, 2, 2, 3])
    """
    sizes = np.fromiter((len(p) for p in parts), dtype=np.int64, count=len(parts))
    return packed_varints_joined(b"".join(parts), sizes)


def packed_varints_joined(joined, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """`packed_varints` of the fields given joined (bytes-like) with their ``sizes``."""
    sizes = np.asarray(sizes, dtype=np.int64)
    bounds = np.zeros(sizes.size + 1, dtype=np.int64)
    np.cumsum(sizes, out=bounds[1:])
    buf = np.frombuffer(joined, dtype=np.uint8)
    last = buf < 0x80
    ends = np.flatnonzero(last)
    # every non-empty field ends on the last byte of a varint
    tails = bounds[1:][sizes > 0] - 1
    if tails.size and not last[tails].all():
        return None
    offsets = np.searchsorted(ends, bounds, side="left")
    if ends.size == buf.size:  # every value below 128: one byte each
        return buf.astype(np.uint64), offsets
    starts = np.empty_like(ends)
    starts[:1] = 0
    starts[1:] = ends[:-1] + 1
    if int((ends - starts).max()) > 8:
        return None
    within = np.arange(buf.size) - np.repeat(starts, ends - starts + 1)
    values = (buf & 0x7F).astype(np.uint64) << (7 * within).astype(np.uint64)
    return np.add.reduceat(values, starts), offsets


#: The codec of every message of the contract (`avoid.frames.MESSAGES`).
CODEC = Codec(MESSAGES.values())
PROTO = CODEC.proto
FILE_DESCRIPTOR_SET = CODEC.file_descriptor_set
encode = CODEC.encode
decode = CODEC.decode
parse = CODEC.parse
schema_name = CODEC.schema_name
