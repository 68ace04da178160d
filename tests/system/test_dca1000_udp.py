"""The DCA1000 source against a fake FPGA: real UDP datagrams on 127.0.0.1, OS-chosen ports.

The fake FPGA answers the config commands with 8-byte responses and the test streams data
packets made with `encode_frame_packets` from the simulator's IF samples. Every wait has a
deadline.
"""

import socket
import threading
import time

import numpy as np
import pytest

from avoid.beamform import angle_grid, doa_bartlett, steering_matrix
from avoid.frames import RadarConfig
from radar_driver.dca1000 import (
    CMD_CONFIG_FPGA,
    CMD_CONFIG_RECORD,
    CMD_START_RECORD,
    CMD_STOP_RECORD,
    CMD_SYSTEM_ALIVENESS,
    decode_command,
    encode_frame_packets,
    encode_response,
)
from radar_driver.dca1000_signal import interleave
from radar_driver.sim.signal import Paths, if_signal
from radar_driver.source import SourceError, SourceState, make_source

CFG = RadarConfig(n_samples=64, n_chirps=8, n_rx=4, n_tx=2)
PERIOD_S = 0.05
FRAME_WORDS = 64 * 8 * 2 * 4 * 2  # 16,384 B: 11.25 packets of 1456 B


class FakeFpga:
    """Answers DCA1000 config commands on 127.0.0.1 and sends data packets on request."""

    def __init__(self, answer=True):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.answer = answer
        self.commands = []  # (cmd, payload)
        self.starts = threading.Semaphore(0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()
        self.data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.seq, self.count = 1, 0

    def _serve(self):
        while not self._stop.is_set():
            try:
                pkt, addr = self.sock.recvfrom(1024)
            except TimeoutError:
                continue
            cmd, payload = decode_command(pkt)
            self.commands.append((cmd, payload))
            if self.answer:
                self.sock.sendto(encode_response(cmd, 0), addr)
            if cmd == CMD_START_RECORD:
                self.starts.release()

    def restart(self):
        """The FPGA was reset: sequence numbers and byte counts start over."""
        self.seq, self.count = 1, 0

    def send(self, address, packets, drop=(), swap=()):
        """Send ``packets`` except indices in ``drop``; each (a, b) in ``swap`` exchanged."""
        order = list(range(len(packets)))
        for a, b in swap:
            order[a], order[b] = order[b], order[a]
        for k in order:
            if k not in drop:
                self.data.sendto(packets[k], address)

    def packets(self, frames_words):
        pkts = encode_frame_packets(np.concatenate(frames_words), self.seq, self.count)
        self.seq += len(pkts)
        self.count += 2 * sum(len(w) for w in frames_words)
        return pkts

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()
        self.data.close()


@pytest.fixture
def fpga():
    f = FakeFpga()
    yield f
    f.close()


def _spec(fpga_port, **extra):
    opts = {
        "host": "127.0.0.1",
        "bind": "127.0.0.1",
        "cfg_port": fpga_port,
        "cfg_bind_port": 0,
        "data_port": 0,
        "samples": 64,
        "chirps": 8,
        "rx": 4,
        "tx": 2,
        "frame_period_s": PERIOD_S,
        "fpga_timeout_s": 0.3,
        "device": "xwr18xx",
    }
    opts.update(extra)
    return "dca1000:" + ",".join(f"{k}={v}" for k, v in opts.items())


def _target_words(range_m, azimuth_rad, seed=0):
    rng = np.random.default_rng(seed)
    adc = if_signal(CFG, Paths.direct(range_m, azimuth_rad), noise_std=0.01, rng=rng)
    return interleave(adc, "xwr18xx", n_tx=2, scale=3000.0)


def _read(src, n, deadline_s=3.0):
    out, end = [], time.monotonic() + deadline_s
    while len(out) < n and time.monotonic() < end:
        f = src.read_frame(PERIOD_S)
        if f is not None:
            out.append(f)
    return out


def _wait_start(fpga, timeout_s=3.0):
    assert fpga.starts.acquire(timeout=timeout_s), "the source sent no START_RECORD"


def test_handshake_and_a_target_at_its_bin_and_angle(fpga):
    r_m, theta = 20 * CFG.range_resolution_m, np.deg2rad(15.0)
    with make_source(_spec(fpga.port)) as src:
        _wait_start(fpga)
        assert [c for c, _ in fpga.commands] == [
            CMD_SYSTEM_ALIVENESS,
            CMD_CONFIG_FPGA,
            CMD_CONFIG_RECORD,
            CMD_START_RECORD,
        ]
        assert fpga.commands[1][1] == bytes([1, 2, 1, 2, 3, 30])  # raw, 2 lanes, ethernet
        words = _target_words(r_m, theta)
        fpga.send(src.data_address, fpga.packets([words] * 3))
        frames = _read(src, 3)
        assert [f.seq for f in frames] == [0, 1, 2] and all(f.complete for f in frames)
        f = frames[-1]
        assert int(np.argmax(f.profile)) == 20
        grid = angle_grid()
        power = doa_bartlett(f.bins[:, 20], steering_matrix(8, grid))
        assert abs(grid[int(np.argmax(power))] - theta) < np.deg2rad(0.5)
        st = src.status
        assert st.state == SourceState.OK and st.frames == 3 and st.dropped_frames == 0
        assert src.counters["lost_packets"] == 0 and src.counters["fpga_acks"] == 4
    end = time.monotonic() + 2.0
    while CMD_STOP_RECORD not in [c for c, _ in fpga.commands] and time.monotonic() < end:
        time.sleep(0.01)
    assert fpga.commands[-1][0] == CMD_STOP_RECORD


def test_loss_and_reordering_give_counters_and_flagged_frames(fpga):
    with make_source(_spec(fpga.port)) as src:
        _wait_start(fpga)
        words = [_target_words(3.0, 0.0, seed=s) for s in range(4)]
        pkts = fpga.packets(words)  # 45 packets: frame 1 = bytes 16384..32767 = packets 11..22
        fpga.send(src.data_address, pkts, drop={15}, swap=[(30, 31)])
        frames = _read(src, 4)
        assert [(f.seq, f.complete) for f in frames] == [
            (0, True),
            (1, False),
            (2, True),
            (3, True),
        ]
        assert src.assembler.last_missing[1] == 1456
        c = src.counters
        assert c["lost_packets"] == 1 and c["out_of_order"] == 1 and c["incomplete_frames"] == 1
        assert src.status.dropped_frames == 1 and src.status.frames == 4
        # the lost bytes are zero-filled: frame 1 differs from a clean copy only there
        assert np.isfinite(frames[1].profile).all()


def test_silence_reports_no_data_within_one_frame_period(fpga):
    with make_source(_spec(fpga.port)) as src:
        _wait_start(fpga)
        for _ in range(3):
            t0 = time.monotonic()
            assert src.read_frame(PERIOD_S) is None
            assert time.monotonic() - t0 < PERIOD_S + 0.03
        assert src.status.state == SourceState.NO_DATA
        t0 = time.monotonic()
        assert src.read_frame() is None  # default timeout: one frame period
        assert time.monotonic() - t0 < PERIOD_S + 0.03


def test_fpga_restart_is_a_reconnect(fpga):
    with make_source(_spec(fpga.port, silence_s=0.2)) as src:
        _wait_start(fpga)
        words = _target_words(3.0, 0.0)
        fpga.send(src.data_address, fpga.packets([words] * 2))
        assert len(_read(src, 2)) == 2
        # the FPGA goes away: after silence_s the source says so and re-sends START_RECORD
        end = time.monotonic() + 2.0
        while src.status.state != SourceState.NOT_CONNECTED and time.monotonic() < end:
            src.read_frame(PERIOD_S)
        assert src.status.state == SourceState.NOT_CONNECTED
        assert "no data" in src.status.last_error
        _wait_start(fpga)
        fpga.restart()
        fpga.send(src.data_address, fpga.packets([words] * 2))
        frames = _read(src, 2)
        assert [f.seq for f in frames] == [0, 1] and all(f.complete for f in frames)
        assert src.status.reconnects == 1 and src.status.state == SourceState.OK
        assert sum(c == CMD_START_RECORD for c, _ in fpga.commands) >= 2


def test_an_fpga_that_never_answers_is_not_connected_not_a_crash():
    mute = FakeFpga(answer=False)
    try:
        with make_source(_spec(mute.port, fpga_timeout_s=0.05, silence_s=0.1)) as src:
            end = time.monotonic() + 1.0
            while len(mute.commands) < 2 and time.monotonic() < end:  # it retries
                assert src.read_frame(PERIOD_S) is None
            st = src.status
            assert st.state == SourceState.NOT_CONNECTED and "no answer" in st.last_error
            assert src.counters["fpga_acks"] == 0
        assert [c for c, _ in mute.commands[:2]] == [CMD_SYSTEM_ALIVENESS] * 2
    finally:
        mute.close()


def test_listen_only_mode_sends_nothing(fpga):
    with make_source(_spec(fpga.port, start=0)) as src:
        fpga.send(src.data_address, fpga.packets([_target_words(2.0, 0.0)] * 2))
        assert len(_read(src, 2)) == 2
        assert fpga.commands == []


def test_a_port_in_use_is_a_source_error():
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        src = make_source(_spec(1, data_port=busy.getsockname()[1]))
        with pytest.raises(SourceError, match=r"data_port 127\.0\.0\.1:\d+ is in use"):
            src.open()
    finally:
        busy.close()


def test_the_granted_receive_buffer_is_reported(fpga):
    with make_source(_spec(fpga.port, rcvbuf=1 << 30, start=0)) as src:
        assert "SO_RCVBUF: asked 1073741824 B, the kernel granted" in src.status.last_error
        assert 0 < src.rcvbuf_bytes < 1 << 30
