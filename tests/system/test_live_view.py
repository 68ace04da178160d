"""The live view (`replay.live.LiveView`, `avoid run --foxglove`) as Foxglove sees it: a real
WebSocket client speaking Foxglove's protocol (v1: serverInfo and advertise in, subscribe out,
binary messageData frames of opcode 1 in; foxglove-sdk 0.30 names it ``foxglove.sdk.v1``,
the protocol's own name was ``foxglove.websocket.v1``, and a client offers both) over a
raw loopback socket (no WebSocket client library comes with the dependencies), against the
in-process pipeline and the real service."""

import base64
import json
import os
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan

from avoid import topics, wire
from radar_driver.source import make_source
from replay import foxglove as fx
from replay.live import LiveView
from service.config import load_config
from service.runner import Pipeline

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"
HANG_GUARD_S = 20.0  # a few steps are needed; this only stops a hung test
MAP = topics.key("obstacles")
OFFERED = ("foxglove.websocket.v1", "foxglove.sdk.v1")  # the v1 protocol, by both its names


class FoxgloveClient:
    """The client side of RFC 6455 (masked frames out, fragments joined, pings answered) and of
    Foxglove's protocol, enough to subscribe and receive."""

    def __init__(self, port: int, timeout_s: float = 10.0):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        offered = ", ".join(OFFERED)
        self.sock.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {offered}\r\n\r\n"
            ).encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(1)
            assert chunk, "closed during the handshake"
            head += chunk
        status, *lines = head.decode().split("\r\n")
        assert status.startswith("HTTP/1.1 101"), status
        headers = {k.lower(): v.strip() for k, _, v in (h.partition(":") for h in lines if h)}
        self.subprotocol = headers.get("sec-websocket-protocol")
        self.buffer = b""
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.server_info = None
        self.messages: list[tuple[int, int, bytes]] = []  # (subscription, log time, payload)

    def _fill(self, n: int, wait_s: float) -> bool:
        while len(self.buffer) < n:
            if not select.select([self.sock], [], [], wait_s)[0]:
                return False
            chunk = self.sock.recv(65536)
            assert chunk, "the server closed the connection"
            self.buffer += chunk
        return True

    def _frame(self, wait_s: float):
        """(fin, opcode, payload) of the next frame, or None when none came within ``wait_s``."""
        if not self._fill(2, wait_s):
            return None
        b0, b1 = self.buffer[0], self.buffer[1]
        n, at = b1 & 0x7F, 2
        assert not b1 & 0x80, "a server's frames are never masked"
        if n == 126:
            self._fill(4, HANG_GUARD_S)
            n, at = struct.unpack(">H", self.buffer[2:4])[0], 4
        elif n == 127:
            self._fill(10, HANG_GUARD_S)
            n, at = struct.unpack(">Q", self.buffer[2:10])[0], 10
        assert self._fill(at + n, HANG_GUARD_S), "a frame cut short"
        payload, self.buffer = self.buffer[at : at + n], self.buffer[at + n :]
        return b0 >> 7, b0 & 0x0F, payload

    def _send(self, opcode: int, data: bytes) -> None:
        mask = os.urandom(4)
        n = len(data)
        size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
        self.sock.sendall(bytes([0x80 | opcode]) + size + mask + masked)

    def poll(self, wait_s: float = 0.0) -> int:
        """Take every message that has arrived (waiting up to ``wait_s`` for the first one);
        the number taken."""
        taken, parts, opcode = 0, [], None
        while (frame := self._frame(wait_s if not taken and not parts else 0.0)) is not None:
            fin, op, payload = frame
            if op == 9:  # ping
                self._send(10, payload)
                continue
            if op in (1, 2):
                opcode = op
            parts.append(payload)
            if not fin:
                continue
            self._take(opcode, b"".join(parts))
            taken, parts = taken + 1, []
        return taken

    def _take(self, opcode: int, data: bytes) -> None:
        if opcode == 2:
            assert data[0] == 1, f"binary opcode {data[0]}, expected messageData (1)"
            sub, t_ns = struct.unpack_from("<IQ", data, 1)
            self.messages.append((sub, t_ns, data[13:]))
            return
        message = json.loads(data)
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            self.channels.update({c["topic"]: c for c in message["channels"]})

    def subscribe(self, subscriptions: dict[int, str]) -> None:
        """Subscription id -> topic (advertised)."""
        subs = [{"id": i, "channelId": self.channels[t]["id"]} for i, t in subscriptions.items()]
        self._send(1, json.dumps({"op": "subscribe", "subscriptions": subs}).encode())

    def payloads(self, subscription: int) -> list[tuple[int, bytes]]:
        return [(t, p) for s, t, p in self.messages if s == subscription]

    def close(self) -> None:
        try:
            self._send(8, struct.pack(">H", 1000))
        finally:
            self.sock.close()


def layout_topics() -> set[str]:
    """Every topic the Foxglove layout of docs/ names (a message path is TOPIC.field...)."""
    panels = json.loads(LAYOUT.read_text())["configById"]
    found = set()
    for name, panel in panels.items():
        kind = name.split("!")[0]
        if kind == "3D":
            found |= set(panel["topics"])
        elif kind == "RosOut":
            found.add(panel["topicToRender"])
        elif kind == "RawMessages":
            found.add(panel["topicPath"].split(".")[0])
        elif kind == "Plot":
            paths = [p["value"] for p in panel["paths"]] + [panel["xAxisPath"]["value"]]
            found |= {p.split(".")[0] for p in paths}
    return found


def nan_equal(a, b) -> bool:
    return np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True)


def sim_pipeline(live, frames: int = 100_000):
    cfg = load_config(None, {}, ["zenoh.enabled=false", "log.enabled=false"])
    source = make_source(f"sim:aisle,seed=1,frames={frames},realtime=0").open()
    return Pipeline(cfg, source=source, live=live)


def test_a_client_subscribes_to_the_sector_map_and_decodes_its_72_sectors():
    # Given the live view on a free loopback port, fed by a simulated pipeline
    with LiveView("127.0.0.1", 0) as live:
        pipe = sim_pipeline(live)
        maps = {}
        client = FoxgloveClient(live.port)
        try:
            # When a Foxglove client connects, and subscribes to the sector map (native and
            # LaserScan) as soon as they are advertised
            deadline = time.monotonic() + HANG_GUARD_S
            subscribed = False
            while time.monotonic() < deadline and not (client.payloads(1) and client.payloads(2)):
                pipe.step(0.1)
                if pipe.last_map is not None:
                    maps[pipe.last_map.seq] = maps[pipe.last_map.t_sample_ns] = pipe.last_map
                client.poll()
                if not subscribed and {MAP, fx.TOPIC_SCAN} <= set(client.channels):
                    client.subscribe({1: MAP, 2: fx.TOPIC_SCAN})
                    subscribed = True
        finally:
            client.close()

    # Then it spoke Foxglove's protocol: serverInfo, then channels with the log's schemas
    assert client.subprotocol in OFFERED
    assert client.server_info is not None and client.server_info["name"] == "radar-avoid"
    native = client.channels[MAP]
    assert (native["encoding"], native["schemaEncoding"]) == ("protobuf", "protobuf")
    assert native["schemaName"] == wire.schema_name("ObstacleMap")
    assert base64.b64decode(native["schema"]) == wire.FILE_DESCRIPTOR_SET
    scan = client.channels[fx.TOPIC_SCAN]
    assert scan["schemaName"] == "foxglove.LaserScan"
    assert base64.b64decode(scan["schema"]) == fx.SCHEMAS["foxglove.LaserScan"]
    # and the sector maps it received are the pipeline's, 72 sectors each
    assert client.payloads(1) and client.payloads(2), "no sector map within the hang guard"
    for _, payload in client.payloads(1):
        received = wire.decode("ObstacleMap", payload)
        assert received.distances_m.shape == (72,)
        assert nan_equal(received.distances_m, maps[received.seq].distances_m)
    for _, payload in client.payloads(2):
        laser = LaserScan.FromString(payload)
        sent = maps[laser.timestamp.seconds * 1_000_000_000 + laser.timestamp.nanos]
        d = sent.distances_m
        assert len(laser.ranges) == 72
        assert nan_equal(laser.ranges, np.where(np.isfinite(d), d, np.nan))
    assert pipe.side_errors == {}


def test_nothing_is_encoded_or_drawn_for_a_channel_nobody_subscribed_to(monkeypatch):
    # Given a pipeline with the live view only (no bus, no log), whose encoder and view
    # drawing count their calls
    import service.runner as runner

    calls = {"encode": 0, "laser_scan": 0, "scene_update": 0, "frame_transforms": 0}

    def counted(name, fn):
        def wrapper(*args, **kw):
            calls[name] += 1
            return fn(*args, **kw)

        return wrapper

    monkeypatch.setattr(runner.wire, "encode", counted("encode", wire.encode))
    for name in ("laser_scan", "scene_update", "frame_transforms"):
        monkeypatch.setattr(fx, name, counted(name, getattr(fx, name)))
    with LiveView("127.0.0.1", 0) as live:
        pipe = sim_pipeline(live, frames=10)
        # When it runs with no client connected
        for _ in range(10):
            pipe.step(0.1)
        # Then nothing was encoded or drawn, nothing sent, and yet every channel is advertised
        assert pipe.stats.maps == 10
        assert calls == dict.fromkeys(calls, 0) and live.sent == 0
        client = FoxgloveClient(live.port)
        try:
            deadline = time.monotonic() + HANG_GUARD_S
            expected = {MAP, topics.key("frame", "front"), fx.TOPIC_SCAN, fx.TOPIC_TF}
            while time.monotonic() < deadline and not expected <= set(client.channels):
                client.poll(0.05)
            assert expected | {fx.scene_topic("front")} <= set(client.channels)
            # and a client that subscribes to the LaserScan alone gets it drawn, and nothing
            # else encoded
            client.subscribe({1: fx.TOPIC_SCAN})
            pipe.source = make_source("sim:aisle,seed=1,frames=1000,realtime=0").open()
            while time.monotonic() < deadline and not client.payloads(1):
                pipe.step(0.1)
                client.poll()
        finally:
            client.close()
    assert client.payloads(1), "no LaserScan within the hang guard"
    assert calls["laser_scan"] >= 1 and calls["encode"] == calls["scene_update"] == 0
    assert live.sent == calls["laser_scan"]
    assert pipe.side_errors == {}


def test_avoid_run_foxglove_serves_every_topic_of_the_layout(tmp_path):
    # Given `avoid run --foxglove` on a free port, a simulated radar, MAVLink to a peer
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "avoid.cli",
            "run",
            "--foxglove",
            "--set",
            "foxglove.port=0",
            "--source",
            "sim:aisle,seed=1",
            "--mavlink",
            f"udpout:127.0.0.1:{peer.getsockname()[1]}",
            "--set",
            "zenoh.listen=",
            "--set",
            f"log.dir={tmp_path / 'logs'}",
            "--duration",
            str(3 * HANG_GUARD_S),
        ],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    client = None
    try:
        deadline = time.monotonic() + HANG_GUARD_S
        port = None
        while port is None and time.monotonic() < deadline:
            line = proc.stderr.readline()
            assert line, "avoid run ended before its live view started"
            found = re.search(r"live view on ws://127\.0\.0\.1:(\d+)", line)
            port = int(found.group(1)) if found else None
        # When Foxglove opens it with the layout of docs/ and subscribes to the sector map
        client = FoxgloveClient(port)
        wanted = layout_topics()
        while time.monotonic() < deadline and not wanted <= set(client.channels):
            client.poll(0.1)
        client.subscribe({1: MAP})
        while time.monotonic() < deadline and not client.payloads(1):
            client.poll(0.1)
    finally:
        if client is not None:
            client.close()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        peer.close()
    # Then every topic of the layout was served, and the map decodes to 72 sectors
    assert wanted <= set(client.channels), sorted(wanted - set(client.channels))
    assert client.payloads(1), "no sector map within the hang guard"
    assert wire.decode("ObstacleMap", client.payloads(1)[0][1]).distances_m.shape == (72,)
    assert proc.returncode == 0, err
    assert "live view disabled" not in err and "Traceback" not in err


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.1"])
def test_a_host_off_loopback_is_refused_with_one_line(host, capsys):
    from avoid.cli import main

    assert main(["run", "--foxglove", "--set", f"foxglove.host={host}"]) == 2
    err = capsys.readouterr().err
    assert f"foxglove.host: {host} is not loopback" in err and "Traceback" not in err
