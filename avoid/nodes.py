"""Pure node logic of the pipeline: ``update(message, now_ns) -> messages``, no I/O, no clock.

The runner (``service/runner.py``) wires these in one process or over Zenoh; the same inputs
give the same outputs either way, which is what the split-pipeline system test checks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from avoid.detectors import parse_spec, score
from avoid.errors import InputError
from avoid.frames import (
    Detection,
    Detections,
    NlosTargets,
    ObstacleMap,
    RadarConfig,
    RadarFrame,
    VehicleState,
)
from avoid.obstacles import ObstacleParams, frame_obstacles
from avoid.sectors import check_vehicle


class Node:
    """The shape of every node: ``update(message, now_ns)`` takes one message of its input
    topic and returns the message of its output topic (or None); ``now_ns`` is given, never
    read. ``ready`` says whether a message can be taken yet (its side inputs have come);
    ``reset`` starts afresh after a message was refused (`RadarAvoidError`); ``close``
    releases what an I/O node holds (a source, a link, a file); ``exhausted`` ends a node
    that has nothing more to give (a recording played to its end).

    The node table (`service.runner.NODES`) names each node's topics; the in-process pipeline
    and ``avoid node NAME`` both run what it names. The pure nodes are here; the NLOS node
    (`avoid.multipath.tracker.NlosNode`), the radar, the bridge (`mavlink.bridge.Bridge`) and
    the logger (`replay.logger.LogNode`) have the same shape.
    """

    exhausted = False

    def update(self, message, now_ns: int):
        raise NotImplementedError

    def ready(self, message) -> bool:
        return True

    def reset(self) -> None:
        """After a refused message: nothing to forget by default."""

    def close(self) -> None:
        """Nothing to release by default."""


class DetectorNode(Node):
    """RadarFrame -> Detections: the detector's scores, a threshold, then `frame_obstacles`.

    ``near_bins`` and ``far_bins`` are the range gates: the detector scores only the bins
    between them (its normalisation and its windows never see the gated bins, so a coupling
    peak cannot mask the scene), and nothing is detected in them.
    """

    def __init__(
        self,
        spec: str,
        threshold: float,
        params: ObstacleParams = ObstacleParams(),
        near_bins: int = 0,
        far_bins: int = 0,
    ):
        self.spec = parse_spec(spec)
        self.threshold = float(threshold)
        self.params = params
        if near_bins < 0 or far_bins < 0:
            raise InputError(f"range gates must be >= 0 bins, got near {near_bins}, far {far_bins}")
        self.near_bins, self.far_bins = int(near_bins), int(far_bins)

    def update(self, frame: RadarFrame, now_ns: int) -> Detections:
        profile = np.asarray(frame.profile)
        stop = profile.size - self.far_bins
        if stop - self.near_bins < 2:
            raise InputError(
                f"range gates (near {self.near_bins}, far {self.far_bins} bins) "
                f"leave nothing of a profile of {profile.size} bins"
            )
        inside = score(profile[None, self.near_bins : stop], self.spec)[0]
        scores = np.full(profile.shape, inside.min())
        scores[self.near_bins : stop] = inside
        mask = np.zeros(profile.shape, dtype=bool)
        mask[self.near_bins : stop] = inside > self.threshold
        return frame_obstacles(
            frame, mask, scores, str(self.spec), params=self.params, t_publish_ns=now_ns
        )


class SectorNode(Node):
    """Detections of every radar (+ the latest VehicleState) -> one ObstacleMap per frame.

    ``opening_rule`` (NlosTargets -> list of Detection, `avoid.multipath.tracker`'s opening
    rule) turns the NLOS targets of a frame, a side input (`on_nlos`), into obstacles added to
    the next detections mapped, once: in one process the frame's own detections, over Zenoh
    the next ones to arrive. The logged Detections stay the detector's alone.
    """

    def __init__(
        self,
        mapper,
        radar_configs: dict[str, RadarConfig] | None = None,
        opening_rule: Callable[[NlosTargets], list[Detection]] | None = None,
    ):
        self.mapper = mapper
        self.configs: dict[str, RadarConfig] = dict(radar_configs or {})
        self.vehicle: VehicleState | None = None
        self.bad_vehicle_states = 0  # states refused (non-finite attitude, negative altitude)
        self.opening_rule = opening_rule
        self._openings: tuple[Detection, ...] = ()

    def on_vehicle(self, state: VehicleState) -> None:
        """Take ``state`` for the next maps; an invalid one is counted and the previous state
        kept, so one bad message never drops the frames after it."""
        try:
            check_vehicle(state)
        except InputError:
            self.bad_vehicle_states += 1
            return
        self.vehicle = state

    def on_config(self, config: RadarConfig) -> None:
        self.configs[config.radar_id] = config

    def on_frame(self, frame: RadarFrame) -> None:
        """A radar's frame, for its config (mount, range axis) only."""
        self.on_config(frame.config)

    def on_nlos(self, targets: NlosTargets) -> None:
        """The NLOS targets of a frame: the opening rule's obstacles for the next map."""
        if self.opening_rule is not None:
            self._openings = tuple(self.opening_rule(targets))

    def ready(self, detections: Detections) -> bool:
        """The config of the detections' radar has come (over Zenoh, the frame that carries it
        may arrive a moment after its detections)."""
        return detections.radar_id in self.configs

    def reset(self) -> None:
        self.mapper.reset()
        self._openings = ()

    def update(self, detections: Detections, now_ns: int) -> ObstacleMap:
        if self._openings:
            detections = replace(detections, detections=detections.detections + self._openings)
            self._openings = ()
        return self.mapper.update(
            {detections.radar_id: detections}, self.configs, self.vehicle, now_ns
        )
