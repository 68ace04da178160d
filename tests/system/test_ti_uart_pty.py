"""The TI UART source against a fake out-of-box demo on the far side of two pseudo-terminals:
the serial path is pyserial's own, the bytes are the demo's formats."""

import os
import select
import threading
import time

import numpy as np
import pytest

from avoid.cli import main
from avoid.frames import RadarConfig
from radar_driver import ti_format, ti_signal
from radar_driver.source import SourceError, SourceState, make_source
from radar_driver.ti_uart import TiCliError, send_config


class _Pty:
    """A pty pair whose slave is reached through a stable symlink (so it can be 're-plugged')."""

    def __init__(self, link):
        self.link = link
        self.plug()

    def plug(self):
        self.master, self.slave = os.openpty()
        tmp = f"{self.link}.new"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(self.slave), tmp)
        os.replace(tmp, self.link)

    def unplug(self):
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if os.path.lexists(self.link):
            os.unlink(self.link)


class FakeDemo:
    """Answers the CLI as the demo firmware does and streams packets after sensorStart."""

    def __init__(
        self, tmp_path, device="xwr18xx", frames=None, reject=(), silent=False, period_s=0.05
    ):
        self.cli = _Pty(str(tmp_path / "ttyCLI"))
        self.data = _Pty(str(tmp_path / "ttyDATA"))
        self.device, self.frames, self.reject, self.silent = (
            device,
            frames or [],
            set(reject),
            silent,
        )
        self.period_s = period_s
        self.received, self.streaming, self.sent = [], threading.Event(), 0
        self.stop = threading.Event()
        self.garbage = b""
        self.threads = [
            threading.Thread(target=self._cli_loop, daemon=True),
            threading.Thread(target=self._data_loop, daemon=True),
        ]
        for t in self.threads:
            t.start()

    def _cli_loop(self):
        buf = b""
        while not self.stop.is_set():
            try:
                ready, _, _ = select.select([self.cli.master], [], [], 0.02)
                if not ready:
                    continue
                buf += os.read(self.cli.master, 4096)
            except OSError:
                time.sleep(0.02)  # unplugged: wait for the re-plug
                continue
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode().strip()
                self.received.append(line)
                if self.silent:
                    continue
                cmd = line.split()[0] if line else ""
                if line in self.reject:
                    answer = "Error -1"
                elif cmd == "sensorStop" and not self.streaming.is_set():
                    answer = "Ignored: Sensor is already stopped\n\rDone"
                else:
                    answer = "Done"
                if cmd == "sensorStart":
                    self.streaming.set()
                if cmd == "sensorStop":
                    self.streaming.clear()
                try:
                    os.write(self.cli.master, f"{line}\n\r{answer}\n\rmmwDemo:/>".encode())
                except OSError:
                    pass

    def _data_loop(self):
        i = 0
        while not self.stop.is_set():
            if not self.streaming.is_set() or not self.frames:
                time.sleep(0.01)
                continue
            packet = self.frames[i % len(self.frames)](i)
            try:
                os.write(self.data.master, self.garbage + packet)
                self.sent += 1
            except OSError:
                pass
            i += 1
            time.sleep(self.period_s)

    def unplug(self):
        self.streaming.clear()
        self.cli.unplug()
        self.data.unplug()

    def replug(self):
        self.cli.plug()
        self.data.plug()

    def close(self):
        self.stop.set()
        for t in self.threads:
            t.join(timeout=2)
        self.cli.unplug()
        self.data.unplug()


def sim_packets(device="xwr18xx", n_frames=5):
    """Packets made from simulator frames, and the cfg the demo would have been sent."""
    from radar_driver.sim.simulator import Simulator

    cfg = RadarConfig(n_samples=256, n_chirps=32, n_rx=4, n_tx=1)
    lines = ti_format.make_cfg(cfg, device, frame_period_ms=60.0)
    info = ti_format.parse_cfg(lines, device=device)
    sdk = ti_format.DEVICES[device].default_sdk
    sim = Simulator("aisle", seed=4, config=cfg)
    made = []
    for k in range(n_frames):
        frame, _ = sim.frame(k)
        raw = ti_signal.profile_from_linear(frame.profile, info, device, sdk)
        peak = np.abs(frame.bins).max()
        heat = frame.bins / peak * 2000.0
        made.append((raw, heat))

    def packet_maker(k):
        return lambda i: ti_format.encode_packet(
            device, i, profile_raw=made[k][0], heatmap=made[k][1], sdk3=device != "xwr14xx"
        )

    return lines, info, [packet_maker(k) for k in range(n_frames)], made


@pytest.fixture
def demo(tmp_path):
    lines, info, makers, made = sim_packets()
    d = FakeDemo(tmp_path, frames=makers)
    d.lines, d.info, d.made = lines, info, made
    yield d
    d.close()


def spec(demo, extra=""):
    cfg_file = demo.cli.link + ".cfg"
    with open(cfg_file, "w") as fh:
        fh.write("% made by the test\n" + "\n".join(demo.lines) + "\n")
    return f"ti-uart:{demo.cli.link},{demo.data.link},device=xwr18xx,cfg={cfg_file}{extra}"


def test_configures_then_streams_frames(demo):
    with make_source(spec(demo)) as src:
        frames = [src.read_frame(2.0) for _ in range(4)]
        st = src.status
    assert demo.received[: len(demo.lines)] == demo.lines  # verbatim, in order, comments gone
    assert all(f is not None for f in frames)
    assert [f.seq for f in frames] == list(range(4))
    raw, heat = demo.made[1]
    f = frames[1]
    assert f.profile.shape == (256,) and f.bins.shape == (4, 256)
    assert np.argmax(f.profile) == np.argmax(
        ti_signal.profile_to_linear(raw, demo.info, "xwr18xx", 3)
    )
    np.testing.assert_allclose(f.bins, np.round(heat.real) + 1j * np.round(heat.imag), atol=1.0)
    assert st.state is SourceState.OK and st.frames == 4 and st.resyncs == 0
    assert demo.received[-1] == "sensorStop"  # close stops the radar


def test_garbage_between_packets_is_counted_not_fatal(demo):
    demo.garbage = b"\x00\xffnoise\x02\x01\x04"  # includes a partial magic
    with make_source(spec(demo)) as src:
        frames = [src.read_frame(2.0) for _ in range(4)]
        st = src.status
    assert all(f is not None for f in frames)
    assert st.bytes_discarded >= 3 * len(demo.garbage) and st.resyncs >= 3


def test_rejected_line_fails_with_the_devices_text(tmp_path):
    lines, info, makers, _ = sim_packets()
    d = FakeDemo(tmp_path, frames=makers, reject={lines[3]})
    try:
        with pytest.raises(TiCliError, match=r"rejected .*: Error -1"):
            make_source(
                spec(type("D", (), {"cli": d.cli, "data": d.data, "lines": lines})())
            ).open()
    finally:
        d.close()


def test_silent_device_times_out_cleanly(tmp_path):
    lines, _, makers, _ = sim_packets()
    d = FakeDemo(tmp_path, frames=makers, silent=True)
    try:
        t0 = time.monotonic()
        with pytest.raises(TiCliError, match="no answer to 'sensorStop' within 0.3 s"):
            src = make_source(
                spec(
                    type("D", (), {"cli": d.cli, "data": d.data, "lines": lines})(),
                    ",cli_timeout_s=0.3",
                )
            )
            src.open()
        assert time.monotonic() - t0 < 2.0
    finally:
        d.close()


def test_no_data_within_one_frame_period_then_reconnect_after_unplug(demo):
    src = make_source(spec(demo, ",retry_s=0.1")).open()
    try:
        assert src.read_frame(2.0) is not None
        demo.unplug()
        # Then within a frame period the source says so, and keeps saying it without raising
        t0 = time.monotonic()
        assert src.read_frame(0.05) is None
        assert time.monotonic() - t0 < 0.2
        for _ in range(5):
            src.read_frame(0.05)
        assert src.status.state is SourceState.NOT_CONNECTED
        # When the device comes back, the source reconnects, re-sends the cfg and streams again
        n_before = len(demo.received)
        demo.replug()
        frame = None
        deadline = time.monotonic() + 5.0
        while frame is None and time.monotonic() < deadline:
            frame = src.read_frame(0.2)
        assert frame is not None
        st = src.status
        assert st.reconnects == 1 and st.state is SourceState.OK
        assert demo.received[n_before : n_before + len(demo.lines)] == demo.lines
    finally:
        src.close()


def test_missing_port_is_one_line_exit_2(tmp_path, capsys):
    rc = main(["probe", f"ti-uart:{tmp_path}/nope0,{tmp_path}/nope1", "--frames", "1"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ti-uart" in err[0] and "nope" in err[0]


def test_send_config_unit():
    class Port:
        def __init__(self):
            self.out, self.pending = [], b""
            self.in_waiting = 0

        def reset_input_buffer(self):
            pass

        def write(self, b):
            line = b.decode().strip()
            self.out.append(line)
            self.pending += (
                f"{line}\n\r'{line}' is not recognized as a CLI command\n\rmmwDemo:/>".encode()
                if line == "bogus"
                else f"{line}\n\rDone\n\rmmwDemo:/>".encode()
            )
            self.in_waiting = len(self.pending)

        def read(self, n):
            chunk, self.pending = self.pending[:n], self.pending[n:]
            self.in_waiting = len(self.pending)
            return chunk

    p = Port()
    assert send_config(p, ["sensorStop", "flushCfg"]) == ["Done", "Done"]
    with pytest.raises(TiCliError, match="not recognized"):
        send_config(p, ["bogus"])


def test_busy_port_is_refused(demo):
    import serial

    # Given another program holding the CLI port exclusively
    holder = serial.Serial(demo.cli.link, 115200, exclusive=True)
    try:
        with pytest.raises(SourceError, match="ti-uart: .*(busy|lock|exclusive|Resource)"):
            make_source(spec(demo)).open()
    finally:
        holder.close()
