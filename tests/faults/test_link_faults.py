"""Only the autopilot is trusted, the service's socket is on loopback, every MAVLink URL and
Zenoh endpoint is checked before anything runs, and a link that fails is retried, never fatal.

The flights are simulated (`tests.faults.flight`): a real UDP peer on loopback plays the
autopilot, a second socket plays another program on the same machine.
"""

import socket

import pytest

from tests.faults.flight import Peer, SimulatedTime, fly, largest_gap_s

SOURCE = "sim:aisle,seed=2,frame_period_s=0.1"
MAX_GAP_S = 1.5 / 15.0


def logged_vehicle_states(directory):
    from replay.reader import open_logs

    states = []
    for log in open_logs([directory]):
        with log:
            for m in log.messages(log.topics_of("VehicleState")):
                states.append(m.decode())
    return states


def local_address_of_udp_port(port: int) -> str:
    """The local address a UDP socket of this machine is bound to (from /proc/net/udp)."""
    with open("/proc/net/udp") as fh:
        for line in fh.readlines()[1:]:
            local = line.split()[1]
            address, port_hex = local.split(":")
            if int(port_hex, 16) == port:
                return socket.inet_ntoa(bytes.fromhex(address)[::-1])
    raise AssertionError(f"no UDP socket on port {port}")


def test_vehicle_state_only_from_the_autopilot_after_its_heartbeat(tmp_path):
    # Given system_id = 0 (the first vehicle heartbeat from component 1 is the autopilot), a
    # spoofer (system 66, a ground-station heartbeat) sending vehicle state from the start,
    # and the autopilot (system 1) whose heartbeat and state start at 2 s
    clock = SimulatedTime()
    autopilot = Peer(clock)
    mav = autopilot.mav
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    spoofer.bind(("127.0.0.1", 0))
    bound = []

    def talk(now_ns):
        t_s = (now_ns - clock.start_ns) / 1e9
        if autopilot.service_address is None:
            return
        if not bound:
            bound.append(local_address_of_udp_port(autopilot.service_address[1]))
        spoof = mav.MAVLink(None, srcSystem=66, srcComponent=1)
        for msg in (
            mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),  # a GCS, not a vehicle
            mav.MAVLink_attitude_message(0, 0.5, 0.5, 0.5, 0, 0, 0),
            mav.MAVLink_local_position_ned_message(0, 99.0, 99.0, -9.0, 0, 0, 0),
        ):
            spoofer.sendto(msg.pack(spoof), autopilot.service_address)
        if t_s >= 2.0:
            autopilot.send(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3), 1)  # a quadrotor
            autopilot.send(mav.MAVLink_local_position_ned_message(0, 5.0, 0.0, -1.0, 0, 0, 0), 1)
            autopilot.send(mav.MAVLink_attitude_message(0, 0.0, 0.0, 0.1, 0, 0, 0), 1)

    clock.every_sleep(talk)
    try:
        flight = fly(
            [f"log.dir={tmp_path}", "mavlink.system_id=0", "log.foxglove=false"],
            5.0,
            clock=clock,
            peer=autopilot,
            source=SOURCE,
        )
    finally:
        spoofer.close()
    # Then the service's socket listens on loopback only
    assert bound == ["127.0.0.1"]
    # and every vehicle state it used is the autopilot's, none from before its heartbeat
    states = logged_vehicle_states(tmp_path)
    assert len(states) >= 20
    assert all(
        s.position_ned_m == (5.0, 0.0, -1.0) and s.yaw_rad == pytest.approx(0.1) for s in states
    ), {s.position_ned_m for s in states}
    assert min(s.t_sample_ns for s in states) >= clock.start_ns + 2_000_000_000
    # and the spoofer was said once, and OBSTACLE_DISTANCE never stopped
    said = [line for line in flight.lines() if "other than the autopilot are ignored" in line]
    assert len(said) == 1, flight.lines()
    assert largest_gap_s(autopilot.times_s("OBSTACLE_DISTANCE"), 0.5) <= MAX_GAP_S


def test_a_peer_that_goes_away_and_comes_back(tmp_path):
    # Given the ground station's port closed from 1 s to 3 s (every send is refused: ICMP
    # port unreachable on loopback), then open again on the same port
    clock = SimulatedTime()
    peer = Peer(clock)
    clock.at(1.0, peer.close)
    clock.at(3.0, peer.reopen)
    flight = fly(["log.enabled=false"], 6.0, clock=clock, peer=peer, source=SOURCE)
    # Then the service kept running, retried, and sent again once the peer was back: from
    # the first retry (1 s after the failure) at the full rate
    assert flight.clock.elapsed_s >= 6.0
    times = peer.times_s("OBSTACLE_DISTANCE")
    assert [t for t in times if 1.0 < t < 3.0] == []
    assert largest_gap_s(times, 4.1) <= MAX_GAP_S and max(times) >= 5.9, times
    assert not any(r.exc_info for r in flight.records)


URLS = [
    ("bogus", "bogus"),
    ("udpout:", "udpout"),
    ("udpout:127.0.0.1", "port"),
    ("udpout:h:abc", "abc"),
    ("udpout:127.0.0.1:99999", "99999"),
    ("udpout:[::1]:14550", "::1"),
    ("", "mavlink.url"),
]


@pytest.mark.parametrize("url, match", URLS)
def test_a_url_that_can_never_work_is_one_line_and_exit_2(url, match, capsys):
    from avoid.cli import main

    status = main(
        [
            "run",
            "--mavlink",
            url,
            "--duration",
            "5",
            "--set",
            "zenoh.listen=",
            "--set",
            "log.enabled=false",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and match in err[0], err


@pytest.mark.parametrize("endpoint", ["tcp/0.0.0.0:7447", "tcp/192.168.1.5:7447"])
def test_a_zenoh_endpoint_off_loopback_needs_allow_remote(endpoint, capsys):
    from avoid.cli import main

    status = main(
        [
            "run",
            "--duration",
            "5",
            "--set",
            f"zenoh.listen={endpoint}",
            "--set",
            "log.enabled=false",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "allow_remote" in err[0], err
