"""A flight log as a radar source: ``mcap:LOG[,LOG2...][,speed=X][,radar=ID]``.

Frames come back with their original stamps and mounted config, in the order they were
logged. ``speed=1`` (the default) paces them as recorded, ``speed=X`` X times faster,
``speed=0`` as fast as they can be read. The vehicle states logged between two frames are
handed to the runner before the second one (`take_vehicle_states`), as the live bridge did
when the log was written, and a frame's logged labels come with it (`labels`), so a replay
writes them into its own log.
"""

from __future__ import annotations

import time

from avoid.frames import Labels, RadarFrame, VehicleState
from radar_driver.source import RadarSource, SourceError, SourceState, take_options
from replay.reader import LogError, expand_paths, open_log, require_topics


class McapSource(RadarSource):
    """Frames of one radar from one or more log files, in file order (see module docstring)."""

    kind = "mcap"
    OPTIONS = {"speed": float, "radar": str}

    def _open(self) -> None:
        opts = take_options(self.spec, self.OPTIONS, {"speed": 1.0, "radar": ""})
        if not self.spec.args:
            raise SourceError("mcap: expected one or more log files (mcap:LOG.mcap)")
        if not opts["speed"] >= 0:
            raise SourceError(
                f"mcap: speed must be >= 0 (0 = as fast as possible), got {opts['speed']}"
            )
        try:
            self.paths = expand_paths(self.spec.args)
            self._logs = [open_log(p) for p in self.paths]
        except LogError as exc:
            raise SourceError(str(exc)) from None
        radar = opts["radar"]
        self._topics = {}
        for log in self._logs:
            frames = require_topics(log, "RadarFrame", "a replay")
            if radar:
                frames = [t for t in frames if t == f"avoid/radar/{radar}/frame"]
                if not frames:
                    raise SourceError(f"mcap: {log.path}: no frames of radar {radar!r}")
            elif len(frames) > 1:
                raise SourceError(
                    f"mcap: {log.path} holds several radars "
                    f"({', '.join(frames)}); choose one with radar=ID"
                )
            frame_topic = frames[0]
            labels_topic = frame_topic.rsplit("/", 1)[0] + "/labels"
            self._topics[log.path] = (frame_topic, labels_topic, log.topics_of("VehicleState"))
        self.speed = opts["speed"]
        self.frames_total = sum(log.counts.get(self._topics[log.path][0], 0) for log in self._logs)
        self._messages = self._iter_messages()
        self._pending: tuple[RadarFrame, list] | None = None
        self._states_before: list[VehicleState] = []
        self._current_states: list[VehicleState] = []
        self._labels: Labels | None = None
        self._lookahead: RadarFrame | None = None
        self._t0: tuple[int, float] | None = None  # (first t_sample_ns, wall time) for pacing
        self._started = False
        self.frame_period_s = None
        self.t_ns = 0  # sample stamp of the last frame read: the clock of a replay
        self._status.state = SourceState.NO_DATA

    def _iter_messages(self):
        for log in self._logs:
            frame_topic, labels_topic, vehicle_topics = self._topics[log.path]
            wanted = [frame_topic, labels_topic, *vehicle_topics]
            for m in log.messages(wanted):
                yield m.topic == frame_topic, m

    def _scan_to_next_frame(self) -> tuple[RadarFrame | None, list[VehicleState], Labels | None]:
        """Read on to the next frame: (that frame, the states before it, the labels of the
        frame before it)."""
        states: list[VehicleState] = []
        labels = None
        previous = self._lookahead
        for is_frame, m in self._messages:
            message = m.decode()
            if is_frame:
                return message, states, labels
            if isinstance(message, VehicleState):
                states.append(message)
            elif (
                isinstance(message, Labels) and previous is not None and message.seq == previous.seq
            ):
                labels = message
        return None, states, labels

    def _read(self, timeout_s: float | None) -> RadarFrame | None:
        if not self._started:  # the first frame and the states logged before it
            self._started = True
            self._lookahead, self._states_before, _ = self._scan_to_next_frame()
        frame = self._lookahead
        if frame is None:
            self.exhausted = True
            return None
        if self.speed > 0:
            if self._t0 is None:
                self._t0 = (frame.t_sample_ns, time.monotonic())
            due = self._t0[1] + (frame.t_sample_ns - self._t0[0]) / 1e9 / self.speed
            wait_s = due - time.monotonic()
            if timeout_s is not None and wait_s > timeout_s:
                time.sleep(max(timeout_s, 0.0))
                return None
            if wait_s > 0:
                time.sleep(wait_s)
        self._current_states = self._states_before
        self._lookahead, self._states_before, self._labels = self._scan_to_next_frame()
        self.t_ns = int(frame.t_sample_ns)
        return frame

    def take_vehicle_states(self) -> list[VehicleState]:
        """The vehicle states logged before the frame just read (each handed out once)."""
        out, self._current_states = self._current_states, []
        return out

    def labels(self, frame: RadarFrame) -> Labels | None:
        """The logged labels of ``frame`` (the last one read), if the log has them."""
        labels = self._labels
        return labels if labels is not None and labels.seq == frame.seq else None

    def _close(self) -> None:
        for log in getattr(self, "_logs", []):
            log.close()
