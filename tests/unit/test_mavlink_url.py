"""MAVLink URLs and Zenoh endpoints are checked at start: one line, before anything opens."""

import subprocess
import sys

import pytest

from mavlink.url import UrlError, check_url
from service.config import ConfigError, load_config

BAD_URLS = [
    ("bogus", "not a MAVLink URL"),
    ("udpout:", "needs a host and a port"),
    ("udpout:127.0.0.1", "needs a host and a port"),
    ("udpout:h:abc", "is not a number"),
    ("udpout:[::1]:14550", "IPv6"),
    ("udpout:127.0.0.1:99999", "not in 1..65535"),
    ("udpout:127.0.0.1:0", "not in 1..65535"),
    ("", "empty MAVLink URL"),
    ("/dev/ttyACM0,fast", "baud"),
]


@pytest.mark.parametrize("url, match", BAD_URLS)
def test_bad_urls_are_refused(url, match):
    with pytest.raises(UrlError, match=match):
        check_url(url)
    with pytest.raises(ConfigError, match=f"mavlink.url: .*{match}"):
        load_config(None, {}, [f"mavlink.url={url}"])


@pytest.mark.parametrize(
    "url",
    [
        "udpout:127.0.0.1:14550",
        "tcp:localhost:5762",
        "udpin:127.0.0.1:14550",
        "/dev/ttyAMA0",
        "/dev/ttyACM0,921600",
        "tcpin:127.0.0.1:5760",
    ],
)
def test_good_urls(url):
    check_url(url)
    assert load_config(None, {}, [f"mavlink.url={url}"]).mavlink.url == url


def test_cli_bad_url_is_one_line_and_exit_2():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "avoid.cli",
            "run",
            "--mavlink",
            "udpout:127.0.0.1:99999",
            "--duration",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "not in 1..65535" in proc.stderr


@pytest.mark.parametrize("key", ["listen", "connect"])
@pytest.mark.parametrize(
    "endpoint", ["tcp/0.0.0.0:7447", "tcp/192.168.1.5:7447", "udp/[fe80::1]:7447"]
)
def test_remote_zenoh_endpoints_need_allow_remote(key, endpoint):
    with pytest.raises(ConfigError, match="not a loopback endpoint.*allow_remote"):
        load_config(None, {}, [f"zenoh.{key}={endpoint}"])
    cfg = load_config(None, {}, [f"zenoh.{key}={endpoint}", "zenoh.allow_remote=true"])
    assert getattr(cfg.zenoh, key) == (endpoint,)


@pytest.mark.parametrize(
    "endpoint", ["tcp/127.0.0.1:7447", "tcp/127.3.2.1:1", "tcp/[::1]:7447", "tcp/localhost:7447"]
)
def test_loopback_zenoh_endpoints(endpoint):
    assert load_config(None, {}, [f"zenoh.listen={endpoint}"]).zenoh.listen == (endpoint,)


def test_a_send_error_is_logged_and_retried_never_fatal(caplog):
    import socket

    from mavlink.bridge import MavlinkLink

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    link = MavlinkLink(f"udpout:127.0.0.1:{peer.getsockname()[1]}", component_id=196, retry_s=1.0)
    hb = [
        (
            "HEARTBEAT",
            dict(
                type=18, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
            ),
        )
    ]
    try:
        assert link.send(hb, 0, system_id=1) == 1
        peer.recv(4096)

        def broken(msg, force_mavlink1=False):  # what a bad port did inside pymavlink
            raise OverflowError("port must be 0-65535.")

        link._conn.mav.send = broken
        # When a send raises something no one planned for
        assert link.send(hb, 10, system_id=1) == 0
        # Then it is one warning, the link is marked down and retried after retry_s
        assert not link.status.connected and "OverflowError" in link.status.last_error
        assert any("OverflowError" in r.getMessage() for r in caplog.records)
        assert link.send(hb, 10 + 500_000_000, system_id=1) == 0  # not yet
        assert link.send(hb, 10 + 1_000_000_000, system_id=1) == 1  # reopened
        peer.recv(4096)
    finally:
        link.close()
        peer.close()


def test_udpout_to_loopback_binds_to_loopback():
    import socket

    from mavlink.bridge import MavlinkLink

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    link = MavlinkLink(f"udpout:127.0.0.1:{peer.getsockname()[1]}", component_id=196)
    try:
        assert (
            link.send(
                [
                    (
                        "HEARTBEAT",
                        dict(
                            type=18,
                            autopilot=8,
                            base_mode=0,
                            custom_mode=0,
                            system_status=4,
                            mavlink_version=3,
                        ),
                    )
                ],
                0,
                system_id=1,
            )
            == 1
        )
        _, sender = peer.recvfrom(4096)
        # the service's socket listens on loopback only, not on every interface
        assert link._conn.port.getsockname()[0] == "127.0.0.1" and sender[0] == "127.0.0.1"
    finally:
        link.close()
        peer.close()


@pytest.mark.parametrize(
    "url",
    [
        "udpout:10.0.0.2:14550",
        "udpin:0.0.0.0:14550",
        "tcp:192.168.1.5:5760",
        "tcp:flight-controller:5760",
    ],
)
def test_a_url_off_loopback_needs_allow_remote_and_is_then_warned(url, caplog):
    from service.config import ConfigError, load_config

    with pytest.raises(ConfigError, match="mavlink.allow_remote = true"):
        load_config(None, {}, [f"mavlink.url={url}"])
    cfg = load_config(None, {}, [f"mavlink.url={url}", "mavlink.allow_remote=true"])
    assert cfg.mavlink.url == url
    assert any(
        "is not loopback (mavlink.allow_remote = true)" in r.getMessage() for r in caplog.records
    )


def test_udpout_to_another_host_binds_to_the_interface_that_routes_there():
    from mavlink.bridge import _route_source

    # (loopback here: the routing table of a test machine is not known; the address chosen
    # for 127.0.0.1 is loopback, and a second loopback address is reached from itself)
    assert _route_source(("127.0.0.1", 14550)) == "127.0.0.1"
    assert _route_source(("127.0.0.2", 14550)).startswith("127.")
