"""The examples of docs/ARCHITECTURE.md, "Where to add ...": a detector family and a source,
each added the way the doc says and used through the same entry points as the shipped ones.
(A message: `tests/unit/test_wire.py::test_a_new_message_is_a_dataclass_and_a_topic_row`.)"""

import numpy as np

from avoid import detectors
from avoid.detectors import Family, Param, parse_spec, score
from avoid.frames import RadarConfig, RadarFrame, Status
from avoid.nodes import Node
from radar_driver import source as sources
from radar_driver.source import RadarSource, make_source, take_options


def score_over_median(profiles, gain=1.0):
    """A detector family: each bin over the frame's median, times ``gain``."""
    p = np.asarray(profiles, float)
    return gain * p / np.median(p, axis=1, keepdims=True)


def test_a_detector_family_is_a_function_and_a_registry_row(monkeypatch):
    # Given a scoring function and its row in the registry
    monkeypatch.setitem(
        detectors.DETECTORS,
        "median",
        Family(
            "median",
            score_over_median,
            {"gain": Param(float, 1.0, low=0.0, doc="scale of the score")},
            "over the median",
        ),
    )
    # When it is named by a spec, as the CLI and the config name a detector
    profiles = np.full((2, 32), 0.1)
    profiles[:, 7] = 1.0
    s = score(profiles, "median:gain=2")
    # Then its parameters are parsed and checked like the shipped ones, and it scores
    assert parse_spec("median:gain=2").params == {"gain": 2.0}
    assert np.argmax(s, axis=1).tolist() == [7, 7] and s[0, 7] == 20.0


class ConstantSource(RadarSource):
    """A source: a constant profile with one echo at bin ``echo`` (``const:echo=12``)."""

    kind = "const"

    def _open(self) -> None:
        self._echo = take_options(self.spec, {"echo": int}, {"echo": 10})["echo"]
        self.config = RadarConfig(radar_id="const", n_samples=64)
        self.frame_period_s = 0.1
        self._seq = 0

    def _read(self, timeout_s):
        profile = np.full(64, 0.01, np.float32)
        profile[self._echo] = 1.0
        t = self.clock()
        self._seq += 1
        return RadarFrame("const", self._seq - 1, t, t, profile, self.config)


def test_a_source_is_a_subclass_and_a_kind_row(monkeypatch):
    # Given a RadarSource subclass and its row in the source kinds
    monkeypatch.setitem(sources.SOURCE_KINDS, "const", f"{__name__}:ConstantSource")
    # When it is opened from a spec, as `--source const:echo=12` would
    with make_source("const:echo=12", clock=lambda: 5) as src:
        frame = src.read_frame(0.1)
        # Then it delivers frames, and the optional capabilities default to nothing
        assert frame.seq == 0 and int(np.argmax(frame.profile)) == 12
        assert src.take_vehicle_states() == [] and src.labels(frame) is None
        assert src.status.frames == 1


def test_every_row_of_the_node_table_is_a_node_between_two_topics():
    from avoid import topics
    from service.config import Config
    from service.runner import NODES

    for name, stage in NODES.items():
        # Given a row of the node table (its topics, and its node's class: the I/O nodes are
        # not made here, they would open a radar, a link or a log)
        topics_named = {stage.takes, stage.gives, *(t for t, _ in stage.side)} - {None, "*"}
        # Then its topics are in the topic table
        assert topics_named <= set(topics.TOPICS), name
        if stage.io:
            continue
        # and, When a pure stage is made from the default config (NLOS: off without a plan)
        if not stage.on(Config()):
            assert name == "nlos"
            continue
        node = stage.make(Config())
        # Then it has the node shape and its side inputs are methods of the node
        assert isinstance(node, Node)
        assert all(callable(getattr(node, method)) for _, method in stage.side)
    assert list(NODES) == ["radar", "detector", "nlos", "sectors", "bridge", "logger", "router"]


def test_the_sector_node_waits_for_its_radars_config_and_resets():
    from avoid.frames import Detections
    from service.config import Config
    from service.runner import NODES

    node = NODES["sectors"].make(Config())
    detections = Detections("front", 0, 10, 11, "peaks", ())
    # Given detections whose radar's config has not come, Then the node is not ready
    assert not node.ready(detections)
    # When the radar's frame comes (a side input), Then it is, and it maps the detections
    node.on_frame(
        RadarFrame(
            "front",
            0,
            10,
            10,
            np.zeros(64, np.float32),
            RadarConfig(radar_id="front", n_samples=64),
        )
    )
    assert node.ready(detections)
    assert node.update(detections, 20).distances_m.shape == (72,)
    node.reset()  # (after a refused message: the map starts afresh)


class NearestNode(Node):
    """The node example: ObstacleMap -> a Status with its nearest obstacle."""

    def update(self, m, now_ns):
        finite = m.distances_m[np.isfinite(m.distances_m)]
        text = f"nearest {finite.min():.2f} m" if finite.size else "nothing near"
        return Status(m.seq, m.t_sample_ns, now_ns, "nearest", "info", text)


def test_a_node_is_a_class_and_a_row_of_the_node_table(monkeypatch):
    """The node example of docs/ARCHITECTURE.md: a Node subclass and its row, run by the one
    loop of ``avoid node`` over a Zenoh session of this process (no endpoint, no scouting)."""
    import threading
    import time

    from avoid.frames import ObstacleMap
    from service import runner
    from service.bus import Bus
    from service.config import Config
    from service.runner import Stage

    # Given the node and its row in the node table
    monkeypatch.setitem(
        runner.NODES, "nearest", Stage(lambda cfg: NearestNode(), "obstacles", "status")
    )
    distances = np.full(72, np.inf)
    distances[3] = 2.25
    stop = threading.Event()
    with Bus() as bus:
        sub = bus.subscribe("status")
        loop = threading.Thread(
            target=runner._run_stage,
            args=("nearest", Config(), bus, lambda: not stop.is_set(), time.time_ns),
        )
        loop.start()
        try:
            # When maps are published on its input topic (again until its subscription is up)
            got, deadline = None, time.monotonic() + 20.0  # a hang guard
            while got is None and time.monotonic() < deadline:
                bus.publish("obstacles", ObstacleMap(1, 10, 11, distances, 0.3, 18.0))
                got = sub.get(0.2)
        finally:
            stop.set()
            loop.join(5.0)
    # Then its output comes on its output topic
    assert got is not None and got.node == "nearest" and got.text == "nearest 2.25 m"


def test_a_row_of_the_node_table_runs_in_the_in_process_pipeline_too(monkeypatch, tmp_path):
    """The same row, no other change: `Pipeline` chains it after the sectors, and its Status
    messages are logged beside the service's own."""
    from replay.reader import open_log
    from service import runner
    from service.config import load_config
    from service.runner import Pipeline, Stage, make_logger

    monkeypatch.setitem(
        runner.NODES, "nearest", Stage(lambda cfg: NearestNode(), "obstacles", "status")
    )
    cfg = load_config(None, {}, ["zenoh.enabled=false", f"log.dir={tmp_path}"])
    # Given the pipeline of that table over 5 simulated frames
    with make_source("sim:aisle,seed=3,frames=5,realtime=0") as src:
        logger = make_logger(cfg)
        pipe = Pipeline(cfg, source=src, logger=logger)
        while not src.exhausted:
            pipe.step(0.1)
        logger.close()
    (path,) = logger.paths
    with open_log(path) as log:
        status = [m.decode() for m in log.messages(["avoid/status"])]
    # Then each frame's map went through the new node
    nearest = [s for s in status if s.node == "nearest"]
    assert len(nearest) == 5 and all(s.text.startswith(("nearest", "nothing")) for s in nearest)


def test_a_plot_is_a_function_of_a_flight(tmp_path):
    """The plot example of docs/ARCHITECTURE.md: a function of the `Flight` that
    `replay.flight.read_flight` makes of a log, drawn with the review's matplotlib (Agg)."""
    from pathlib import Path

    from replay.flight import read_flight
    from replay.plotting import pyplot

    def plot_frame_peaks(flight, path) -> None:
        """The strongest bin of each frame of each radar over time."""
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(8, 3), dpi=80)
        try:
            for radar_id, track in flight.radars.items():
                peaks = [int(np.argmax(p)) for p in track.profiles]
                ax.plot(track.t_s, peaks, ".", ms=2, label=radar_id)
            ax.set_xlabel("time [s from start]")
            ax.set_ylabel("strongest bin")
            ax.legend()
            fig.savefig(path)
        finally:
            plt.close(fig)

    # Given a recorded flight (the SITL tier's fixture, 8 s of the aisle)
    flight = read_flight([Path(__file__).resolve().parents[1] / "data" / "aisle-flight-8s.mcap"])
    # When the new plot draws it
    out = tmp_path / "peaks.png"
    plot_frame_peaks(flight, out)
    # Then a PNG of it is written
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    assert sum(len(t.profiles) for t in flight.radars.values()) == 238
