"""The MAVLink bridge against real pymavlink peers: UDP and TCP on 127.0.0.1 (ports picked
free by binding port 0), and a pty pair for serial. The peers decode every byte with
pymavlink's MAVLink 2 parser and check every field. Every wait has a deadline.
"""

import logging
import math
import os
import socket
import time

import numpy as np
import pytest

from avoid.frames import ObstacleMap
from mavlink.bridge import FRESH_TEXT, STALE_TEXT, Bridge, _pymavlink
from mavlink.encode import BridgeParams

mavutil, mav2 = _pymavlink()
KEY_HEX = "42" * 32
AP_SYSID = 42


def free_port(kind=socket.SOCK_DGRAM):
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def rule_map(t_ns):
    d = np.full(72, np.nan)
    d[:8] = [0.0, 0.10, 0.20, 5.0, 20.0, 30.0, np.inf, 7.777]
    return ObstacleMap(
        seq=0, t_sample_ns=t_ns, t_publish_ns=t_ns, distances_m=d, min_range_m=0.2, max_range_m=20.0
    )


# the map's sectors 0..7 (0..35 deg), sent from the array's fifth bin: the array starts at
# -20 deg, the first bin of ArduPilot's front face (mavlink.encode)
EXPECTED_DISTANCES = [65535] * 4 + [20, 20, 20, 500, 1999, 1999, 2001, 777] + [65535] * 60


class Peer:
    """A MAVLink 2 endpoint acting as autopilot 42/1: a parser plus a byte writer."""

    def __init__(self, write, key=None):
        self.mav = mav2.MAVLink(None, srcSystem=AP_SYSID, srcComponent=1)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.write = write
        self.msgs = []  # (t_ns, msg)
        self.clock = time.monotonic_ns  # `pump` with a simulated clock stamps with it

    def feed(self, data):
        now = self.clock()
        for m in self.mav.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                self.msgs.append((now, m))

    def send_autopilot(self, armed=True):
        for m in (
            mav2.MAVLink_heartbeat_message(2, 3, 128 if armed else 0, 0, 4, 3),
            mav2.MAVLink_attitude_message(1000, 0.1, -0.2, 1.5, 0, 0, 0),
            mav2.MAVLink_global_position_int_message(1000, 0, 0, 0, 12500, 0, 0, 0, 0),
        ):
            self.write(m.pack(self.mav))

    def of(self, name):
        """Messages of one type, without those sent before the bridge heard the autopilot
        (sent as system 1: the bridge follows the autopilot's id once it is known)."""
        msgs = [(t, m) for t, m in self.msgs if m.get_type() == name]
        first = next((i for i, (_, m) in enumerate(msgs) if m.get_srcSystem() != 1), len(msgs))
        assert first <= 2, "more than one early message as system 1"
        return msgs[first:]

    def all_of(self, name):
        return [(t, m) for t, m in self.msgs if m.get_type() == name]


class UdpPeer(Peer):
    def __init__(self, port, key=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.addr = None
        super().__init__(self._send, key)

    def _send(self, data):
        if self.addr is not None:
            self.sock.sendto(data, self.addr)

    def read(self):
        while True:
            try:
                data, self.addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.feed(data)

    def close(self):
        self.sock.close()


class TcpPeer(Peer):
    def __init__(self, port):
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", port))
        self.srv.listen(1)
        self.srv.setblocking(False)
        self.conn = None
        super().__init__(self._send)

    def _send(self, data):
        if self.conn is not None:
            self.conn.sendall(data)

    def read(self):
        if self.conn is None:
            try:
                self.conn, _ = self.srv.accept()
                self.conn.setblocking(False)
            except BlockingIOError:
                return
        while True:
            try:
                data = self.conn.recv(65535)
            except BlockingIOError:
                return
            if not data:
                return
            self.feed(data)

    def close(self):
        if self.conn is not None:
            self.conn.close()
        self.srv.close()


class PtyPeer(Peer):
    """The autopilot end of a pty pair; the bridge opens ``link`` (a symlink to the slave)."""

    def __init__(self, link):
        self.master, slave = os.openpty()
        os.set_blocking(self.master, False)
        self.slave_name = os.ttyname(slave)
        os.close(slave)
        if os.path.lexists(link):
            os.unlink(link)
        os.symlink(self.slave_name, link)
        super().__init__(lambda data: os.write(self.master, data))

    def read(self):
        while True:
            try:
                data = os.read(self.master, 65535)
            except (BlockingIOError, OSError):  # EIO while no one has the slave open
                return
            if not data:
                return
            self.feed(data)

    def close(self):
        os.close(self.master)


def pump(bridge, peer, duration_s, *, maps=True, autopilot=True, simulated=False):
    """Drive bridge and peer together for duration_s; returns the VehicleStates.

    ``simulated``: on a simulated clock advanced 2 ms a step (no waiting: the bridge is
    pure, the peer is drained after each step, when loopback has delivered what was sent).
    Without it, real time: for the tests whose sockets go away and come back (TCP reconnects,
    ICMP port unreachable, PTY re-opens), which the OS does on its own time, and the signing
    tests (MAVLink signing timestamps come from the wall clock)."""
    states = []
    if simulated:
        sim = [getattr(peer, "_sim_ns", 10**12)]
        clock = lambda: sim[0]  # noqa: E731
        peer.clock = clock
    else:
        clock = time.monotonic_ns
    t_end = clock() + int(duration_s * 1e9)
    next_ap = 0
    while (now := clock()) < t_end:
        st = bridge.step(now, rule_map(now) if maps else None)
        if st is not None:
            states.append(st)
        if peer is not None:
            peer.read()
            if autopilot and now >= next_ap:
                try:
                    peer.send_autopilot()
                except OSError:
                    pass
                next_ap = now + 100_000_000
        if simulated:
            sim[0] += 2_000_000
            peer._sim_ns = sim[0]
        else:
            time.sleep(0.002)
    return states


def check_obstacle_distance(m, t_max_us):
    assert m.get_srcSystem() == AP_SYSID and m.get_srcComponent() == 196
    assert list(m.distances) == EXPECTED_DISTANCES
    assert 0 not in m.distances
    assert (m.increment, m.increment_f, m.angle_offset) == (5, 5.0, -20.0)
    assert (m.min_distance, m.max_distance) == (20, 2000)
    assert m.frame == mav2.MAV_FRAME_BODY_FRD
    assert m.sensor_type == mav2.MAV_DISTANCE_SENSOR_RADAR
    assert 0 < m.time_usec <= t_max_us


def check_heartbeat(m):
    assert m.get_srcSystem() == AP_SYSID and m.get_srcComponent() == 196
    assert m.type == mav2.MAV_TYPE_ONBOARD_CONTROLLER
    assert m.autopilot == mav2.MAV_AUTOPILOT_INVALID
    assert m.system_status == mav2.MAV_STATE_ACTIVE
    assert (m.base_mode, m.custom_mode, m.mavlink_version) == (0, 0, 3)


@pytest.fixture
def udp():
    port = free_port()
    peer = UdpPeer(port)
    bridge = Bridge(f"udpout:127.0.0.1:{port}", retry_s=0.2)
    yield bridge, peer, port
    bridge.close()
    peer.close()


def test_udp_every_field_and_vehicle_state(udp):
    bridge, peer, _ = udp
    states = pump(bridge, peer, 1.3, simulated=True)
    od = peer.of("OBSTACLE_DISTANCE")
    assert len(od) >= 15
    for _, m in od:
        check_obstacle_distance(m, peer.clock() // 1000)
        assert m.get_header().mlen == 167  # MAVLink 2 with the extensions
    hb = peer.all_of("HEARTBEAT")
    assert len(hb) == 2
    check_heartbeat(hb[-1][1])
    assert states and states[-1].altitude_agl_m == 12.5 and states[-1].armed
    assert (states[-1].roll_rad, states[-1].pitch_rad) == pytest.approx((0.1, -0.2))
    st = bridge.status
    assert (st.connected, st.autopilot_sysid, st.autopilot_compid, st.autopilot_alive) == (
        True,
        AP_SYSID,
        1,
        True,
    )
    assert (st.autopilot_type, st.autopilot_kind) == (2, 3)
    # the state the peer does not stream was asked for (MAV_CMD_SET_MESSAGE_INTERVAL)
    asks = [m for _, m in peer.all_of("COMMAND_LONG")]
    assert asks and all(
        (m.command, m.target_system, m.target_component) == (511, AP_SYSID, 1) for m in asks
    )
    assert (
        st.sent == len(peer.all_of("OBSTACLE_DISTANCE")) + len(hb) + len(asks) and st.received > 0
    )


def test_rate_10_s(udp):
    """15 Hz within 10 % over 10 s; HEARTBEAT at 1 Hz (in simulated time)."""
    bridge, peer, _ = udp
    pump(bridge, peer, 0.3, simulated=True)
    peer.msgs.clear()
    pump(bridge, peer, 10.0, simulated=True)
    od = [t for t, _ in peer.of("OBSTACLE_DISTANCE")]
    rate = (len(od) - 1) / ((od[-1] - od[0]) / 1e9)
    assert abs(rate - 15.0) <= 1.5 and abs(len(od) - 150) <= 15
    hb = [t for t, _ in peer.of("HEARTBEAT")]
    assert len(hb) in (10, 11)
    assert np.allclose(np.diff(hb) / 1e9, 1.0, atol=0.05)


def test_stale_stops_with_one_statustext_and_resumes(udp, caplog):
    bridge, peer, _ = udp
    caplog.set_level(logging.INFO, logger="radar_avoid.mavlink")
    pump(bridge, peer, 0.5, simulated=True)
    t_last_map = peer.clock()
    pump(bridge, peer, 1.2, maps=False, simulated=True)
    t_resume = peer.clock()
    pump(bridge, peer, 0.5, simulated=True)
    texts = peer.of("STATUSTEXT")
    assert [m.text for _, m in texts] == [STALE_TEXT, FRESH_TEXT]
    assert [m.severity for _, m in texts] == [mav2.MAV_SEVERITY_WARNING, mav2.MAV_SEVERITY_INFO]
    t_stale = texts[0][0]
    assert 0.28e9 <= t_stale - t_last_map <= 0.45e9
    od = [t for t, _ in peer.of("OBSTACLE_DISTANCE")]
    assert not [t for t in od if t_stale < t < t_resume]
    assert len([t for t in od if t > t_resume]) >= 6
    assert [t for t, m in peer.of("HEARTBEAT") if m.system_status == mav2.MAV_STATE_CRITICAL]
    assert sum("stale" in r.message for r in caplog.records) == 1


def test_udpout_survives_peer_restart(udp):
    bridge, peer, port = udp
    pump(bridge, peer, 0.4)
    peer.close()
    pump(bridge, None, 0.4)  # nobody listens: ICMP port unreachable
    peer2 = UdpPeer(port)
    try:
        pump(bridge, peer2, 0.6)
        assert len(peer2.of("OBSTACLE_DISTANCE")) >= 6
        assert bridge.status.connected
    finally:
        peer2.close()


def test_tcp_peer_closes_and_comes_back(caplog):
    caplog.set_level(logging.INFO, logger="radar_avoid.mavlink")
    port = free_port(socket.SOCK_STREAM)
    peer = TcpPeer(port)
    bridge = Bridge(f"tcp:127.0.0.1:{port}", retry_s=0.2)
    try:
        pump(bridge, peer, 0.6)
        assert len(peer.of("OBSTACLE_DISTANCE")) >= 6
        check_obstacle_distance(peer.of("OBSTACLE_DISTANCE")[-1][1], 2**63)
        peer.close()
        pump(bridge, None, 1.0)
        assert not bridge.status.connected and bridge.status.last_error
        peer = TcpPeer(port)
        pump(bridge, peer, 1.0)
        assert len(peer.of("OBSTACLE_DISTANCE")) >= 6
        assert bridge.status.connected and bridge.status.reconnects == 1
    finally:
        bridge.close()
        peer.close()
    warnings = [r.message for r in caplog.records if r.levelno == logging.WARNING]
    assert any("closed" in w or "reset" in w for w in warnings)
    assert any("refused" in w.lower() for w in warnings)
    assert len(warnings) == len(set(warnings)) <= 3  # one line per cause, no flood


def test_serial_pty_fields_drop_and_reopen(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="radar_avoid.mavlink")
    link = str(tmp_path / "ttyFC")
    peer = PtyPeer(link)
    bridge = Bridge(f"{link},921600", retry_s=0.2)
    try:
        pump(bridge, peer, 1.2)
        od = peer.of("OBSTACLE_DISTANCE")
        assert len(od) >= 12
        for _, m in od:
            check_obstacle_distance(m, 2**63)
        check_heartbeat(peer.all_of("HEARTBEAT")[-1][1])
        assert bridge.status.autopilot_sysid == AP_SYSID
        peer.close()  # cable pulled
        pump(bridge, None, 0.6)
        assert not bridge.status.connected
        peer = PtyPeer(link)  # plugged in again
        pump(bridge, peer, 1.0)
        assert len(peer.of("OBSTACLE_DISTANCE")) >= 6
        assert bridge.status.connected and bridge.status.reconnects == 1
    finally:
        bridge.close()
        peer.close()
    assert any(r.levelno == logging.WARNING for r in caplog.records)


def test_serial_port_in_use(tmp_path, caplog):
    link = str(tmp_path / "ttyFC")
    peer = PtyPeer(link)
    first = Bridge(link)
    second = Bridge(link, retry_s=0.1)
    try:
        pump(first, peer, 0.2)
        assert first.status.connected
        for _ in range(20):
            second.step(time.monotonic_ns())
            time.sleep(0.01)
        assert not second.status.connected and "in use" in second.status.last_error
        first.close()
        pump(second, peer, 0.4)
        assert second.status.connected
    finally:
        first.close()
        second.close()
        peer.close()
    in_use = [r for r in caplog.records if "in use" in r.message]
    assert len(in_use) == 1


def test_udpin_port_in_use(caplog):
    port = free_port()
    squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    squatter.bind(("127.0.0.1", port))
    bridge = Bridge(f"udpin:127.0.0.1:{port}", retry_s=0.1)
    try:
        for _ in range(30):
            bridge.step(time.monotonic_ns())
            time.sleep(0.01)
        assert not bridge.status.connected
        assert "in use" in bridge.status.last_error.lower()
        squatter.close()
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        out.bind(("127.0.0.1", 0))
        out.setblocking(False)
        peer = Peer(lambda data: out.sendto(data, ("127.0.0.1", port)))
        t_end = time.monotonic_ns() + 600_000_000
        while time.monotonic_ns() < t_end:
            peer.send_autopilot()  # udpin answers the addresses it heard from
            bridge.step(time.monotonic_ns(), rule_map(time.monotonic_ns()))
            try:
                peer.feed(out.recv(65535))
            except BlockingIOError:
                pass
            time.sleep(0.005)
        out.close()
        assert bridge.status.connected and peer.of("OBSTACLE_DISTANCE")
    finally:
        bridge.close()
        squatter.close()
    assert len([r for r in caplog.records if "in use" in r.message.lower()]) == 1


def test_signing_accepted_by_peer_with_key():
    port = free_port()
    key = bytes.fromhex(KEY_HEX)
    peer = UdpPeer(port, key=key)  # no allow_unsigned callback: unsigned would be rejected
    bridge = Bridge(f"udpout:127.0.0.1:{port}", BridgeParams(signing_key_hex=KEY_HEX))
    try:
        pump(bridge, peer, 0.6)
        od = peer.of("OBSTACLE_DISTANCE")
        assert len(od) >= 6 and all(m.get_signed() for _, m in od)
        assert peer.mav.signing.goodsig_count >= len(od) and peer.mav.signing.badsig_count == 0
        assert bridge.status.autopilot_sysid == AP_SYSID  # signed heartbeats accepted
    finally:
        bridge.close()
        peer.close()
    wrong = UdpPeer(free_port(), key=b"\x01" * 32)
    bridge = Bridge(
        f"udpout:127.0.0.1:{wrong.sock.getsockname()[1]}", BridgeParams(signing_key_hex=KEY_HEX)
    )
    try:
        pump(bridge, wrong, 0.3)
        assert not wrong.of("OBSTACLE_DISTANCE") and wrong.mav.signing.badsig_count > 0
    finally:
        bridge.close()
        wrong.close()


def test_require_signing_ignores_unsigned_peer():
    port = free_port()
    peer = UdpPeer(port)  # unsigned autopilot
    params = BridgeParams(signing_key_hex=KEY_HEX, require_signing=True)
    bridge = Bridge(f"udpout:127.0.0.1:{port}", params)
    try:
        states = pump(bridge, peer, 0.6)
        st = bridge.status
        assert not states and st.autopilot_sysid is None and st.received == 0
        assert st.rejected_unsigned >= 6
        od = peer.all_of("OBSTACLE_DISTANCE")  # an unkeyed peer still decodes signed frames
        assert od and all(m.get_srcSystem() == 1 for _, m in od)
    finally:
        bridge.close()
        peer.close()
    peer = UdpPeer(port, key=bytes.fromhex(KEY_HEX))
    bridge = Bridge(f"udpout:127.0.0.1:{port}", params)
    try:
        states = pump(bridge, peer, 0.6)
        assert states and bridge.status.autopilot_sysid == AP_SYSID
        assert math.isclose(states[-1].yaw_rad, 1.5, rel_tol=1e-6)
    finally:
        bridge.close()
        peer.close()


def test_signing_on_ignores_unsigned_vehicle_state():
    # Given signing on but unsigned messages allowed (require_signing off), an unsigned
    # "autopilot" on the link
    port = free_port()
    peer = UdpPeer(port)
    bridge = Bridge(f"udpout:127.0.0.1:{port}", BridgeParams(signing_key_hex=KEY_HEX))
    try:
        states = pump(bridge, peer, 0.6)
        st = bridge.status
        # Then none of its vehicle state is used, and it is counted
        assert not states and st.autopilot_sysid is None
        assert st.ignored_unsigned_state >= 6
        # while our own (signed) OBSTACLE_DISTANCE still flows to it
        assert peer.all_of("OBSTACLE_DISTANCE")
    finally:
        bridge.close()
        peer.close()
    # and a signed autopilot is heard
    peer = UdpPeer(port, key=bytes.fromhex(KEY_HEX))
    bridge = Bridge(f"udpout:127.0.0.1:{port}", BridgeParams(signing_key_hex=KEY_HEX))
    try:
        assert pump(bridge, peer, 0.6) and bridge.status.autopilot_sysid == AP_SYSID
    finally:
        bridge.close()
        peer.close()
