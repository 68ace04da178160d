"""A log written by an earlier main still reads, field by field.

``tests/data/golden-messages.mcap`` was written on 2026-12-16 by that day's logger and codec
(the protobuf field numbers were then the rows' positions in ``service/wire.py``), with one or
two messages of every message type: RadarFrame (with per-antenna bins), Detections (a nan
azimuth), ObstacleMap (inf and nan distances), VehicleState (without and with altitude, with a
local position), MavlinkTx, Labels, FrameTiming, NlosTargets, Status.
``tests/data/golden-messages.json`` holds every field as that day's decoder read it back. Any
change to a field number, a field's type or its meaning on the wire breaks this test: the
contract (`avoid.frames`) may grow, never renumber. A field added since (a number the golden
log does not use) must read as protobuf's zero value: `as_written` drops it after checking.
"""

import json
import math
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np

from replay.reader import open_log

DATA = Path(__file__).resolve().parents[1] / "data"


def plain(value):
    """A decoded message as JSON-able values, as the golden file was written."""
    if is_dataclass(value):
        return {f.name: plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, tuple) and hasattr(value, "_fields"):  # Detection (a named tuple)
        return {k: plain(v) for k, v in zip(value._fields, value)}
    if isinstance(value, np.ndarray):
        if np.iscomplexobj(value):
            return {
                "shape": list(value.shape),
                "re": plain(value.real.ravel().tolist()),
                "im": plain(value.imag.ravel().tolist()),
            }
        return {"dtype": str(value.dtype), "values": plain(value.ravel().tolist())}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, bytes):
        return {"hex": value.hex()}
    if hasattr(value, "DESCRIPTOR"):  # a protobuf object
        return {f.name: plain(getattr(value, f.name)) for f in value.DESCRIPTOR.fields}
    if isinstance(value, np.generic):
        return value.item()
    return value


_ZERO = (0, 0.0, False, "", [], None)


def as_written(have, want):
    """``have`` (a decoded message, `plain`) restricted to the fields of ``want`` (the golden
    file's), after asserting that every field it has beyond them reads as a zero value."""
    if isinstance(have, dict) and isinstance(want, dict):
        extra = {k: v for k, v in have.items() if k not in want}
        assert all(any(v == z and type(v) is type(z) for z in _ZERO) for v in extra.values()), (
            f"fields added since the golden log must read as zero, got {extra}"
        )
        return {k: as_written(have[k], want[k]) if k in have else None for k in want}
    if isinstance(have, list) and isinstance(want, list) and len(have) == len(want):
        return [as_written(h, w) for h, w in zip(have, want)]
    return have


def test_the_golden_log_of_every_message_type_reads_field_by_field():
    golden = json.loads((DATA / "golden-messages.json").read_text())
    # Given the log an earlier main wrote, When today's reader decodes every message
    with open_log(DATA / "golden-messages.mcap") as log:
        got = [
            {"topic": m.topic, "type": m.message_type, "fields": plain(m.decode())}
            for m in log.messages()
        ]
    # Then every message, type and field is what that day's decoder read
    assert len(got) == len(golden) == 19
    assert {g["type"] for g in golden} == {
        "RadarFrame",
        "Detections",
        "ObstacleMap",
        "VehicleState",
        "MavlinkTx",
        "Labels",
        "FrameTiming",
        "NlosTargets",
        "Status",
    }
    for want, have in zip(golden, got):
        assert as_written(have, want) == want, f"{want['type']} on {want['topic']}"
