"""The topic table: every Zenoh key, its message type, nominal rate, whether it is logged and
its queue kind (sensor data: ring, newest wins; commands: FIFO). DESIGN.md, "Runtime"."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    key: str  # Zenoh key expression; <id> is the radar id
    message_type: str  # a message of avoid.wire
    rate_hz: float  # nominal
    logged: bool
    queue: str  # "ring" (drop the oldest) | "fifo"


TOPICS: dict[str, Topic] = {
    "frame": Topic("avoid/radar/{radar_id}/frame", "RadarFrame", 30.0, True, "ring"),
    "detections": Topic("avoid/radar/{radar_id}/detections", "Detections", 30.0, True, "ring"),
    "labels": Topic("avoid/radar/{radar_id}/labels", "Labels", 30.0, True, "ring"),
    # per frame: arrival and the latency from arrival to the end of the bridge step
    "timing": Topic("avoid/radar/{radar_id}/timing", "FrameTiming", 30.0, True, "ring"),
    "obstacles": Topic("avoid/obstacles", "ObstacleMap", 30.0, True, "ring"),
    "vehicle": Topic("avoid/vehicle/state", "VehicleState", 50.0, True, "ring"),
    "nlos": Topic("avoid/nlos", "NlosTargets", 30.0, True, "ring"),
    "mavlink_tx": Topic("avoid/mavlink/tx", "MavlinkTx", 16.0, True, "fifo"),
    "status": Topic("avoid/status", "Status", 1.0, True, "fifo"),
}


def key(name: str, radar_id: str = "radar0") -> str:
    """The concrete key of topic ``name`` (``radar_id`` fills the per-radar keys)."""
    return TOPICS[name].key.format(radar_id=radar_id)
