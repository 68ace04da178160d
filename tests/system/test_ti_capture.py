"""`ti-capture:FILE`: a raw data-port capture through the same parser, and `avoid probe` on it."""

import json

import numpy as np

from avoid.cli import main
from radar_driver.source import make_source
from tests.system.test_ti_uart_pty import sim_packets


def write_capture(tmp_path, garbage=b""):
    lines, info, makers, made = sim_packets(n_frames=6)
    cfg = tmp_path / "radar.cfg"
    cfg.write_text("\n".join(lines) + "\n")
    data = b"".join(garbage + makers[k](k) for k in range(6))
    cap = tmp_path / "capture.bin"
    cap.write_bytes(garbage + data[: len(data) - 100])  # the last packet is cut short
    return cap, cfg, made


def test_capture_with_cfg(tmp_path):
    cap, cfg, made = write_capture(tmp_path, garbage=b"\x07" * 37)
    with make_source(f"ti-capture:{cap},device=xwr18xx,cfg={cfg},speed=0") as src:
        frames = list(src)
        st = src.status
    # Then the five complete packets come back, the cut one is not delivered
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    assert frames[0].config.n_samples == 256 and frames[0].bins.shape == (4, 256)
    assert st.bytes_discarded >= 6 * 37 and st.frames == 5
    np.testing.assert_allclose(
        frames[2].bins, np.round(made[2][1].real) + 1j * np.round(made[2][1].imag), atol=1
    )


def test_capture_without_cfg_infers_sizes(tmp_path):
    cap, _, _ = write_capture(tmp_path)
    with make_source(f"ti-capture:{cap},device=xwr18xx,speed=0") as src:
        frames = list(src)
    assert (
        len(frames) == 5 and frames[0].profile.shape == (256,) and frames[0].bins.shape == (4, 256)
    )


def test_probe_on_capture(tmp_path, capsys):
    cap, cfg, _ = write_capture(tmp_path)
    out = tmp_path / "probe.json"
    assert (
        main(
            [
                "probe",
                f"ti-capture:{cap},device=xwr18xx,cfg={cfg}",
                "--frames",
                "3",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    assert doc["status"]["frames"] == 3 and len(doc["frames"][0]["bins_re"]) == 4
    assert "antennas    4 RX x 1 TX" in capsys.readouterr().out


def test_missing_capture_file(tmp_path, capsys):
    assert main(["probe", f"ti-capture:{tmp_path}/none.bin"]) == 2
    assert "none.bin" in capsys.readouterr().err


def test_a_file_gives_every_packet_a_read_holds(tmp_path):
    # Given every packet of the file in one read
    cap, cfg, _ = write_capture(tmp_path)
    with make_source(f"ti-capture:{cap},device=xwr18xx,cfg={cfg},chunk=1000000,speed=0") as src:
        frames = list(src)
        st = src.status
    # Then all five complete ones come, nothing counted lost, the cut last one said as such
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    assert (st.dropped_frames, st.shed_frames, st.partial_packets) == (0, 0, 1)


def test_a_live_reader_behind_the_radar_sheds_the_oldest_and_counts_them(tmp_path):
    from radar_driver.source import parse_source_spec
    from radar_driver.ti_uart import TiCaptureSource, TiUartSource

    class Behind(TiCaptureSource):  # the live sources' bounded queue, fed by a file
        queue_frames = TiUartSource.queue_frames

    cap, cfg, _ = write_capture(tmp_path)
    with Behind(
        parse_source_spec(f"ti-capture:{cap},device=xwr18xx,cfg={cfg},chunk=1000000,speed=0")
    ) as src:
        frames = list(src)
        st = src.status
    # Then the newest four are kept; the one shed is counted apart from the radar's losses
    assert TiUartSource.queue_frames == 4
    assert [f.seq for f in frames] == [1, 2, 3, 4]
    assert (st.shed_frames, st.dropped_frames) == (1, 0)


def test_probe_shows_the_range_gates(tmp_path, capsys):
    cap, cfg, _ = write_capture(tmp_path)
    out = tmp_path / "probe.json"
    assert (
        main(
            [
                "probe",
                f"ti-capture:{cap},device=xwr18xx,cfg={cfg}",
                "--frames",
                "2",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    # TI's demo defaults: the coupling peak's 4 bins and the end-of-range rise's 16 bins
    line = next(line for line in text.splitlines() if line.startswith("range gates"))
    assert "near 4 bins" in line and "far 16 bins" in line and "radar.gate_far_bins" in line
    assert json.loads(out.read_text())["range_gates"] == {"near_bins": 4, "far_bins": 16}
