"""The MAVLink bridge: pure schedule logic (`BridgeLogic`), pymavlink I/O (`MavlinkLink`), and
`Bridge`, which owns both and is stepped from the runtime's main loop (no threads).

See docs/MAVLINK.md for the encoding, the stale behaviour on ArduPilot and PX4, and the
autopilot parameters.
"""

from __future__ import annotations

import logging
import os
import socket
from collections import deque
from dataclasses import dataclass, field

from avoid.frames import ObstacleMap, VehicleState
from avoid.nodes import Node
from mavlink.encode import (
    BridgeParams,
    encode_obstacle_distance,
    map_limits_cm,
    signing_key_bytes,
)

log = logging.getLogger("radar_avoid.mavlink")

NS_PER_S = 1_000_000_000
DEFAULT_SYSTEM_ID = 1
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_COMP_ID_AUTOPILOT1 = 1
#: The messages the vehicle state is made of (`BridgeLogic.on_vehicle_message`).
VEHICLE_STATE_TYPES = frozenset(
    {
        "HEARTBEAT",
        "ATTITUDE",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "DISTANCE_SENSOR",
        "RANGEFINDER",
    }
)
#: MAV_TYPEs of common.xml that are not vehicles: generic, antenna tracker, GCS, onboard
#: controller, gimbal, ADS-B, camera, charging station, FLARM, servo, Open Drone ID, battery,
#: log, OSD, IMU, GPS, winch (a peripheral's HEARTBEAT never makes it "the autopilot").
NON_VEHICLE_TYPES = frozenset({0, 5, 6, 18, 26, 27, 30, 31, 32, 33, 34, 36, 38, 39, 40, 41, 42})
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = 4, 6
MAV_SENSOR_ROTATION_PITCH_270 = 25  # facing down
AUTOPILOT_LOST_S = 3.0  # no autopilot HEARTBEAT for this long: lost (reboot, unplugged)
RANGEFINDER_FRESH_S = 1.0
STALE_TEXT = "radar_avoid: radar stale, obstacle data stopped"
FRESH_TEXT = "radar_avoid: radar fresh, obstacle data resumed"


class BridgeLogic:
    """What to send when: OBSTACLE_DISTANCE at a fixed rate while fresh, HEARTBEAT, STATUSTEXT.

    Pure: every method takes the time ``now_ns`` (integer ns of one monotonic clock) and no
    method does I/O or reads a clock.

    Parameters
    ----------
    params : BridgeParams
        Rates, stale age, limits and ids.
    """

    def __init__(self, params: BridgeParams | None = None):
        self.params = params or BridgeParams()
        self._period_ns = round(NS_PER_S / self.params.rate_hz)
        self._hb_period_ns = round(NS_PER_S / self.params.heartbeat_hz)
        self._stale_ns = round(self.params.stale_after_s * NS_PER_S)
        self._map: ObstacleMap | None = None
        self._map_rx_ns: int | None = None
        self._limits_cm: tuple[int, int] | None = None
        self._start_ns: int | None = None
        self._next_od_ns: int | None = None
        self._next_hb_ns: int | None = None
        self.stale = False  # True after a STATUSTEXT "stale" until data is fresh again
        self.autopilot: tuple[int, int] | None = None  # (sysid, compid)
        self.autopilot_type: int | None = None
        self.autopilot_kind: int | None = None  # MAV_AUTOPILOT_*
        self._autopilot_hb_ns: int | None = None
        self.ignored = 0  # vehicle messages from anyone but the autopilot
        self._att: tuple[int, float, float, float] | None = None  # (ns, roll, pitch, yaw)
        self._armed = False
        self._rel_alt_m: float | None = None
        self._position_ned_m: tuple[float, float, float] | None = None  # LOCAL_POSITION_NED
        self._range_m: tuple[int, float] | None = None  # (ns, downward range)
        self._state_seq = 0
        self._state_rx_ns: dict[str, int] = {}  # vehicle message type -> last receipt
        self._next_request_ns: int | None = None
        self._first_request_ns: int | None = None
        self.state_requests = 0  # MAV_CMD_SET_MESSAGE_INTERVAL commands sent
        self.state_missing_said = False

    @property
    def system_id(self) -> int:
        """Our system id: the configured one, else the autopilot's, else 1."""
        if self.params.system_id is not None:
            return self.params.system_id
        return self.autopilot[0] if self.autopilot else DEFAULT_SYSTEM_ID

    def fresh(self, now_ns: int) -> bool:
        """True while the last map arrived less than ``stale_after_s`` ago."""
        return self._map_rx_ns is not None and now_ns - self._map_rx_ns <= self._stale_ns

    def autopilot_alive(self, now_ns: int) -> bool:
        """True while the autopilot's HEARTBEAT arrived within the last 3 s."""
        return (
            self._autopilot_hb_ns is not None
            and now_ns - self._autopilot_hb_ns <= AUTOPILOT_LOST_S * NS_PER_S
        )

    def encode_map(self, obstacle_map: ObstacleMap) -> tuple[dict, tuple[int, int]]:
        """The OBSTACLE_DISTANCE fields of a map and the (min, max) distance [cm] used.

        Pure: a function of the map and the params only (``time_usec`` is the map's sample
        time), so a replay of a log re-derives the very fields that were sent.
        """
        if self.params.min_cm is None:
            min_cm, max_cm = map_limits_cm(obstacle_map)
        else:
            min_cm, max_cm = self.params.min_cm, self.params.max_cm
        fields = encode_obstacle_distance(
            obstacle_map,
            min_cm=min_cm,
            max_cm=max_cm,
            time_usec=max(0, obstacle_map.t_sample_ns) // 1000,
        )
        return fields, (min_cm, max_cm)

    def on_map(self, obstacle_map: ObstacleMap, now_ns: int) -> None:
        """Take a new sector map; freshness counts from ``now_ns`` (its receipt)."""
        # Encode now so that a bad map raises here, at the caller's message, not in tick();
        # tick() sends these fields (a map is encoded once however often it is sent).
        self._encoded, limits = self.encode_map(obstacle_map)
        self._map, self._map_rx_ns, self._limits_cm = obstacle_map, now_ns, limits

    def on_vehicle_message(
        self,
        msg_type: str,
        fields: dict,
        now_ns: int,
        *,
        src_system: int | None = None,
        src_component: int | None = None,
    ) -> VehicleState | None:
        """Read the autopilot's HEARTBEAT, ATTITUDE, altitude and LOCAL_POSITION_NED messages.

        The autopilot is the first sender of a HEARTBEAT from component 1
        (MAV_COMP_ID_AUTOPILOT1) whose ``autopilot`` is not MAV_AUTOPILOT_INVALID and whose
        type is a vehicle (not one of `NON_VEHICLE_TYPES`), and whose system id is
        ``params.system_id`` when that is set; it is then locked. When ``src_system`` and
        ``src_component`` are given, messages of any other sender, and every vehicle message
        before the autopilot's first HEARTBEAT, are ignored and counted (``ignored``).

        Altitude above ground: a downward (PITCH_270) DISTANCE_SENSOR or ArduPilot's
        RANGEFINDER younger than 1 s; else GLOBAL_POSITION_INT.relative_alt (above home,
        equal to above ground only over ground at the height of home); else None.

        Returns
        -------
        VehicleState or None
            A new state on each ATTITUDE of the autopilot, else None.
        """
        if msg_type == "HEARTBEAT":
            self._on_heartbeat(fields, now_ns, src_system, src_component)
            return None
        if src_system is not None and (
            self.autopilot is None or (src_system, src_component) != self.autopilot
        ):
            self.ignored += 1
            return None
        self._state_rx_ns[msg_type] = now_ns
        if msg_type == "ATTITUDE":
            self._att = (now_ns, fields["roll"], fields["pitch"], fields["yaw"])
            self._state_seq += 1
            return VehicleState(
                seq=self._state_seq,
                t_sample_ns=now_ns,
                t_publish_ns=now_ns,
                roll_rad=float(fields["roll"]),
                pitch_rad=float(fields["pitch"]),
                yaw_rad=float(fields["yaw"]),
                altitude_agl_m=self._altitude_m(now_ns),
                armed=self._armed,
                position_ned_m=self._position_ned_m,
            )
        if msg_type == "LOCAL_POSITION_NED":
            self._position_ned_m = (float(fields["x"]), float(fields["y"]), float(fields["z"]))
        elif msg_type == "GLOBAL_POSITION_INT":
            self._rel_alt_m = fields["relative_alt"] / 1000.0
        elif msg_type == "DISTANCE_SENSOR":
            if fields.get("orientation") == MAV_SENSOR_ROTATION_PITCH_270:
                d_cm = fields["current_distance"]
                if fields["min_distance"] <= d_cm <= fields["max_distance"]:
                    self._range_m = (now_ns, d_cm / 100.0)
        elif msg_type == "RANGEFINDER":
            self._range_m = (now_ns, float(fields["distance"]))
        return None

    def _on_heartbeat(self, fields, now_ns, src_system, src_component):
        if (
            fields.get("autopilot") == MAV_AUTOPILOT_INVALID
            or fields.get("type") in NON_VEHICLE_TYPES
        ):
            return
        if src_system is not None:
            ident = (src_system, src_component)
            if (
                (self.params.system_id is not None and src_system != self.params.system_id)
                or src_component != MAV_COMP_ID_AUTOPILOT1
                or (self.autopilot is not None and ident != self.autopilot)
            ):
                self.ignored += 1  # another vehicle, a peripheral, or a spoofer: locked out
                return
            self.autopilot = ident
        self.autopilot_type, self.autopilot_kind = fields.get("type"), fields.get("autopilot")
        self._autopilot_hb_ns = now_ns
        self._armed = bool(fields.get("base_mode", 0) & MAV_MODE_FLAG_SAFETY_ARMED)

    def _altitude_m(self, now_ns: int) -> float | None:
        """Altitude above ground [m], never negative: an EKF estimate a few mm or cm below
        home (normal on the ground, before and after arming) is the ground, 0."""
        if (
            self._range_m is not None
            and now_ns - self._range_m[0] <= RANGEFINDER_FRESH_S * NS_PER_S
        ):
            return self._range_m[1]
        return None if self._rel_alt_m is None else max(self._rel_alt_m, 0.0)

    def tick(self, now_ns: int) -> list[tuple[str, dict]]:
        """The messages to send at ``now_ns``: a list of (MAVLink message name, fields).

        OBSTACLE_DISTANCE every 1/rate_hz while fresh (deadlines advance by whole periods, so
        the mean rate is exact; after a gap the schedule restarts instead of bursting);
        HEARTBEAT every 1/heartbeat_hz; STATUSTEXT once when data goes stale (also when none
        came within ``stale_after_s`` of the first tick) and once when it is fresh again.
        """
        out: list[tuple[str, dict]] = []
        if self._start_ns is None:
            self._start_ns = now_ns
            self._next_hb_ns = now_ns
        fresh = self.fresh(now_ns)
        if (
            not fresh
            and not self.stale
            and (self._map_rx_ns is not None or now_ns - self._start_ns > self._stale_ns)
        ):
            self.stale = True
            self._next_od_ns = None
            out.append(("STATUSTEXT", _statustext(MAV_SEVERITY_WARNING, STALE_TEXT)))
            log.warning(
                "radar data stale (none for > %.0f ms): OBSTACLE_DISTANCE stopped",
                self.params.stale_after_s * 1e3,
            )
        elif fresh and self.stale:
            self.stale = False
            out.append(("STATUSTEXT", _statustext(MAV_SEVERITY_INFO, FRESH_TEXT)))
            log.info("radar data fresh again: OBSTACLE_DISTANCE resumed")
        if now_ns >= self._next_hb_ns:
            status = (
                MAV_STATE_ACTIVE
                if fresh
                else MAV_STATE_CRITICAL
                if self.stale
                else MAV_STATE_STANDBY
            )
            out.append(
                (
                    "HEARTBEAT",
                    {
                        "type": MAV_TYPE_ONBOARD_CONTROLLER,
                        "autopilot": MAV_AUTOPILOT_INVALID,
                        "base_mode": 0,
                        "custom_mode": 0,
                        "system_status": status,
                        "mavlink_version": 3,
                    },
                )
            )
            self._next_hb_ns += self._hb_period_ns
            if self._next_hb_ns <= now_ns:
                self._next_hb_ns = now_ns + self._hb_period_ns
        out += self._state_requests(now_ns)
        if fresh:
            if self._next_od_ns is None:
                self._next_od_ns = now_ns
            if now_ns >= self._next_od_ns:
                out.append(("OBSTACLE_DISTANCE", dict(self._encoded)))
                self._next_od_ns += self._period_ns
                if self._next_od_ns <= now_ns:
                    self._next_od_ns = now_ns + self._period_ns
        return out

    def _state_requests(self, now_ns: int) -> list[tuple[str, dict]]:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each state message the autopilot does not stream
        (none in the last `STATE_LATE_S`), once its heartbeat is known, then again every
        `STATE_REQUEST_EVERY_S` while one is missing: the service asks for what it needs (an
        ArduPilot's stream parameters change names between versions; PX4 streams by its
        MAVLink mode). Said once in the log when they do not come."""
        if not self.params.state_hz or self.autopilot is None:
            return []
        late = [
            name
            for name, msg_id in STATE_MESSAGES.items()
            if now_ns - self._state_rx_ns.get(name, -(1 << 62)) > STATE_LATE_S * NS_PER_S
        ]
        if not late or (self._next_request_ns is not None and now_ns < self._next_request_ns):
            return []
        if self._first_request_ns is None:
            self._first_request_ns = now_ns
        elif (
            not self.state_missing_said
            and now_ns - self._first_request_ns >= STATE_WARN_AFTER_S * NS_PER_S
        ):
            self.state_missing_said = True
            log.warning(
                "the autopilot does not stream %s although asked (MAV_CMD_SET_MESSAGE_"
                "INTERVAL at %g Hz): obstacles stay in the body frame without the "
                "vehicle's attitude and altitude",
                ", ".join(late),
                self.params.state_hz,
            )
        self._next_request_ns = now_ns + STATE_REQUEST_EVERY_S * NS_PER_S
        interval_us = round(1e6 / self.params.state_hz)
        self.state_requests += len(late)
        return [
            (
                "COMMAND_LONG",
                {
                    "target_system": self.autopilot[0],
                    "target_component": self.autopilot[1],
                    "command": MAV_CMD_SET_MESSAGE_INTERVAL,
                    "confirmation": 0,
                    "param1": float(STATE_MESSAGES[name]),
                    "param2": float(interval_us),
                    "param3": 0.0,
                    "param4": 0.0,
                    "param5": 0.0,
                    "param6": 0.0,
                    "param7": 0.0,
                },
            )
            for name in late
        ]


#: The autopilot messages the vehicle state is made of, by MAVLink message id.
STATE_MESSAGES = {"ATTITUDE": 30, "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33}
MAV_CMD_SET_MESSAGE_INTERVAL = 511
STATE_LATE_S = 2.0  # a state message not seen for this long is asked for (again)
STATE_REQUEST_EVERY_S = 5.0
STATE_WARN_AFTER_S = 15.0  # (an autopilot on the ground streams no position before its EKF)


def _statustext(severity: int, text: str) -> dict:
    return {"severity": severity, "text": text[:50].encode("ascii")}


@dataclass
class LinkStatus:
    """What the link knows: connection, the autopilot seen, counts, the last error."""

    url: str
    connected: bool = False
    autopilot_sysid: int | None = None
    autopilot_compid: int | None = None
    autopilot_type: int | None = None
    autopilot_kind: int | None = None  # MAV_AUTOPILOT_*
    autopilot_alive: bool = False
    sent: int = 0
    received: int = 0
    rejected_unsigned: int = 0
    bad_data: int = 0
    reconnects: int = 0
    ignored_senders: int = 0  # vehicle messages from anyone but the autopilot, ignored
    ignored_unsigned_state: int = 0  # unsigned vehicle state while signing is on, ignored
    last_error: str | None = None
    sent_by_type: dict = field(default_factory=dict)


def _pymavlink():
    """pymavlink's mavutil and MAVLink 2 ardupilotmega module (a superset of common)."""
    os.environ["MAVLINK20"] = "1"  # before mavutil picks its wire protocol
    # (pymavlink's dialect module takes ~60 ms to import: only once a link is opened)
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega  # (the same)

    if mavutil.mavlink is not ardupilotmega:
        mavutil.set_dialect("ardupilotmega")
    return mavutil, ardupilotmega


class _LinkLost(OSError):
    """The peer closed the stream (TCP EOF or reset)."""


_URL_PREFIXES = ("tcp:", "tcpin:", "udpin:", "udpout:", "udp:", "udpbcast:", "uds:", "unix:")


class MavlinkLink:
    """One pymavlink connection, MAVLink 2, that reopens itself after any failure.

    Parameters
    ----------
    url : str
        Any pymavlink connection string: ``/dev/ttyAMA0,921600`` (serial, baud after the
        comma), ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT``.
    component_id : int
        Our component id (the system id is set per message, see `send`).
    signing_key : bytes or None
        32-byte key: outgoing messages are signed.
    require_signing : bool
        Incoming unsigned (or badly signed) messages are dropped.
    retry_s : float
        Wait between reopen attempts.

    Notes
    -----
    pymavlink's own reconnect blocks (sleeps) and prints, so it is not used: a failure closes
    the connection, logs one line on "radar_avoid.mavlink" (one per distinct cause), and
    `poll`/`send` reopen it ``retry_s`` later. A TCP connect is one blocking attempt.
    """

    def __init__(
        self,
        url: str,
        *,
        component_id: int,
        signing_key: bytes | None = None,
        require_signing: bool = False,
        retry_s: float = 1.0,
    ):
        self.url = url
        self.component_id = component_id
        self.signing_key = signing_key
        self.require_signing = require_signing
        self.retry_ns = round(retry_s * NS_PER_S)
        self.status = LinkStatus(url=url)
        # (message name, the packet's bytes as written) of the latest sends, for the log's
        # avoid/mavlink/tx channel; bounded so that a caller that never drains it is safe
        self.sent_packets: deque[tuple[str, bytes]] = deque(maxlen=256)
        self._conn = None
        self._next_open_ns: int | None = None
        self._logged_error: str | None = None
        self._lock_fd = None
        self._mavutil, self._mav = _pymavlink()

    # -- connection management -----------------------------------------------------------
    def _open(self) -> None:
        url = self.url
        kwargs = {}
        if not url.startswith(_URL_PREFIXES) and "," in url:
            url, baud = url.rsplit(",", 1)
            kwargs["baud"] = int(baud)
        conn = self._mavutil.mavlink_connection(
            url,
            source_system=DEFAULT_SYSTEM_ID,
            source_component=self.component_id,
            dialect="ardupilotmega",
            retries=0,
            autoreconnect=False,
            **kwargs,
        )
        try:
            if isinstance(conn, self._mavutil.mavserial):
                import fcntl  # noqa: PLC0415 (POSIX only, serial only)

                try:
                    fcntl.flock(conn.port.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    raise OSError(f"serial port {url} is in use by another process") from None
            if isinstance(conn, self._mavutil.mavudp) and not conn.udp_server:
                # udpout: bind to the one interface the OS routes to the destination through
                # (loopback for this computer), not (at the first send) to every interface,
                # so a host on another network cannot reach the socket
                conn.port.bind((_route_source(conn.destination_addr), 0))
            if isinstance(conn, self._mavutil.mavtcp):
                conn.handle_eof = _raise_lost("TCP peer closed the connection")
                conn.handle_disconnect = _raise_lost("TCP connection reset by peer")
            if self.signing_key is not None:
                allow = None if self.require_signing else (lambda mav, msg_id: True)
                conn.setup_signing(
                    self.signing_key, sign_outgoing=True, allow_unsigned_callback=allow
                )
        except Exception:
            conn.close()
            raise
        self._conn = conn

    def _fail(self, exc: BaseException, now_ns: int) -> None:
        text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if self._conn is not None:
            try:
                self._conn.close()
            except OSError:
                pass
        self._conn = None
        self.status.connected = False
        self.status.last_error = text
        self._next_open_ns = now_ns + self.retry_ns
        if text != self._logged_error:
            log.warning(
                "mavlink %s: %s; retrying every %.1f s", self.url, text, self.retry_ns / NS_PER_S
            )
            self._logged_error = text

    def _ensure_open(self, now_ns: int) -> bool:
        if self._conn is not None:
            return True
        if self._next_open_ns is not None and now_ns < self._next_open_ns:
            return False
        try:
            self._open()
        except Exception as exc:  # noqa: BLE001 (serial.SerialException is an OSError)
            self._fail(exc, now_ns)
            return False
        if self._logged_error is not None:
            self.status.reconnects += 1
            log.info("mavlink %s: connected again", self.url)
        else:
            log.info("mavlink %s: open", self.url)
        self._logged_error = None
        self.status.connected = True
        return True

    def close(self) -> None:
        """Close the connection (a later `poll`/`send` opens it again)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        self.status.connected = False

    # -- traffic -------------------------------------------------------------------------
    def poll(self, now_ns: int, max_messages: int = 200) -> list[tuple[str, dict, int, int]]:
        """Read what has arrived, without blocking.

        Returns
        -------
        list of (msg_type, fields, src_system, src_component)
            Decoded messages; bad data and rejected unsigned messages are counted, not
            returned.
        """
        if not self._ensure_open(now_ns):
            return []
        out = []
        try:
            for _ in range(max_messages):
                msg = self._conn.recv_msg()
                if msg is None:
                    break
                mtype = msg.get_type()
                if mtype == "BAD_DATA":
                    if "signature" in str(getattr(msg, "reason", "")).lower():
                        self.status.rejected_unsigned += 1
                    else:
                        self.status.bad_data += 1
                    continue
                if (
                    self.signing_key is not None
                    and not msg.get_signed()
                    and mtype in VEHICLE_STATE_TYPES
                ):
                    # signing on but unsigned allowed (require_signing off): a peer may still
                    # talk to us, but only signed messages say where the vehicle is
                    self.status.ignored_unsigned_state += 1
                    continue
                self.status.received += 1
                out.append((mtype, msg.to_dict(), msg.get_srcSystem(), msg.get_srcComponent()))
            if getattr(self._conn, "portdead", False):
                raise OSError("serial device is gone")
        except Exception as exc:  # noqa: BLE001 (a send or read error is never fatal)
            self._fail(exc, now_ns)
        return out

    def send(self, messages: list[tuple[str, dict]], now_ns: int, *, system_id: int) -> int:
        """Send (name, fields) messages as ``system_id``/``component_id``; returns how many."""
        if not messages or not self._ensure_open(now_ns):
            return 0
        self._conn.mav.srcSystem = system_id
        self._conn.mav.srcComponent = self.component_id
        n = 0
        try:
            for name, fields in messages:
                cls = getattr(self._mav, f"MAVLink_{name.lower()}_message")
                msg = cls(**fields)
                self._conn.mav.send(msg)
                self.sent_packets.append((name, bytes(msg.get_msgbuf())))
                n += 1
                self.status.sent_by_type[name] = self.status.sent_by_type.get(name, 0) + 1
            if getattr(self._conn, "portdead", False):
                raise OSError("serial device is gone")
        except Exception as exc:  # noqa: BLE001 (a send or read error is never fatal)
            self._fail(exc, now_ns)
        self.status.sent += n
        return n


def _route_source(destination: tuple[str, int]) -> str:
    """The local address this computer sends to ``destination`` from (a UDP ``connect``
    sends nothing; it only asks the routing table)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(destination)
        return probe.getsockname()[0]
    finally:
        probe.close()


def _raise_lost(text: str):
    def handler():
        raise _LinkLost(text)

    return handler


class Bridge(Node):
    """`BridgeLogic` + `MavlinkLink`, stepped by the caller's loop; a node (`avoid.nodes.Node`):
    ObstacleMap (or None, to serve the link) in, the newest VehicleState out.

    Parameters
    ----------
    url : str
        pymavlink connection string (see `MavlinkLink`).
    params : BridgeParams
        Bridge parameters.
    retry_s : float
        Wait between reopen attempts of the link.
    """

    def __init__(self, url: str, params: BridgeParams | None = None, *, retry_s: float = 1.0):
        self.params = params or BridgeParams()
        self.logic = BridgeLogic(self.params)
        key = (
            signing_key_bytes(self.params.signing_key_hex) if self.params.signing_key_hex else None
        )
        self.link = MavlinkLink(
            url,
            component_id=self.params.component_id,
            signing_key=key,
            require_signing=self.params.require_signing,
            retry_s=retry_s,
        )
        self._autopilot_alive = False

    @property
    def status(self) -> LinkStatus:
        """The link's status, with the autopilot as the logic knows it."""
        return self.link.status

    def step(self, now_ns: int, obstacle_map: ObstacleMap | None = None) -> VehicleState | None:
        """One loop iteration: take a map, read the link, send what is due.

        Returns
        -------
        VehicleState or None
            The newest vehicle state that arrived during this step.
        """
        if obstacle_map is not None:
            self.logic.on_map(obstacle_map, now_ns)
        state = None
        for mtype, fields, sysid, compid in self.link.poll(now_ns):
            new = self.logic.on_vehicle_message(
                mtype, fields, now_ns, src_system=sysid, src_component=compid
            )
            state = new or state
        self._update_autopilot(now_ns)
        self.link.send(self.logic.tick(now_ns), now_ns, system_id=self.logic.system_id)
        return state

    run_bridge_once = step

    def update(self, obstacle_map: ObstacleMap | None, now_ns: int) -> VehicleState | None:
        """`step` in the node shape: a map (or None, when nothing came) in, a state out."""
        return self.step(now_ns, obstacle_map)

    def take_sent(self) -> list[tuple[str, bytes]]:
        """The (message name, packet bytes) sent since the last call, oldest first."""
        out = list(self.link.sent_packets)
        self.link.sent_packets.clear()
        return out

    def _update_autopilot(self, now_ns: int) -> None:
        s, lg = self.link.status, self.logic
        alive = lg.autopilot_alive(now_ns)
        if lg.autopilot:
            s.autopilot_sysid, s.autopilot_compid = lg.autopilot
        s.autopilot_type, s.autopilot_kind, s.autopilot_alive = (
            lg.autopilot_type,
            lg.autopilot_kind,
            alive,
        )
        if lg.ignored and not s.ignored_senders:
            log.warning(
                "vehicle messages from a sender other than the autopilot are ignored "
                "(counted in ignored_senders)"
            )
        s.ignored_senders = lg.ignored
        if alive != self._autopilot_alive:
            if alive:
                log.info("autopilot %d/%d heartbeat seen", *lg.autopilot)
            else:
                log.warning(
                    "autopilot heartbeat lost for > %.0f s (reboot or link down)", AUTOPILOT_LOST_S
                )
            self._autopilot_alive = alive

    def statustext(self, text: str, now_ns: int, warning: bool = True) -> None:
        """Tell the autopilot (and its ground station) one line, at most 50 characters."""
        severity = MAV_SEVERITY_WARNING if warning else MAV_SEVERITY_INFO
        self.link.send(
            [("STATUSTEXT", _statustext(severity, "avoid: " + text))],
            now_ns,
            system_id=self.logic.system_id,
        )

    def close(self) -> None:
        """Close the link."""
        self.link.close()


__all__ = ["Bridge", "BridgeLogic", "BridgeParams", "LinkStatus", "MavlinkLink"]
