"""Pure node logic of the pipeline: ``update(message, now_ns) -> messages``, no I/O, no clock.

The runner (``service/runner.py``) wires these in one process or over Zenoh; the same inputs
give the same outputs either way, which is what the split-pipeline system test checks.
"""

from __future__ import annotations

import numpy as np

from avoid.detectors import parse_spec, score
from avoid.frames import Detections, ObstacleMap, RadarConfig, RadarFrame, VehicleState
from avoid.obstacles import ObstacleParams, frame_obstacles


class DetectorNode:
    """RadarFrame -> Detections: the detector's scores, a threshold, then `frame_obstacles`."""

    def __init__(self, spec: str, threshold: float, params: ObstacleParams = ObstacleParams()):
        self.spec = parse_spec(spec)
        self.threshold = float(threshold)
        self.params = params

    def update(self, frame: RadarFrame, now_ns: int) -> Detections:
        scores = score(np.asarray(frame.profile)[None, :], self.spec)[0]
        return frame_obstacles(frame, scores > self.threshold, scores, str(self.spec),
                               params=self.params, t_publish_ns=now_ns)


class SectorNode:
    """Detections of every radar (+ the latest VehicleState) -> one ObstacleMap per frame."""

    def __init__(self, mapper, radar_configs: dict[str, RadarConfig] | None = None):
        self.mapper = mapper
        self.configs: dict[str, RadarConfig] = dict(radar_configs or {})
        self.vehicle: VehicleState | None = None

    def on_vehicle(self, state: VehicleState) -> None:
        self.vehicle = state

    def on_config(self, config: RadarConfig) -> None:
        self.configs[config.radar_id] = config

    def update(self, detections: Detections, now_ns: int) -> ObstacleMap:
        return self.mapper.update({detections.radar_id: detections}, self.configs, self.vehicle,
                                  now_ns)
