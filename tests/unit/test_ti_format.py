"""TI OOB demo bytes (radar_driver.ti_format): golden packets, framer resync, cfgs, scaling."""

import struct
from dataclasses import replace

import numpy as np
import pytest

from avoid.beamform import angle_grid, doa_bartlett, steering_matrix
from avoid.frames import RadarConfig
from radar_driver import ti_format as tf
from radar_driver import ti_signal as ts
from radar_driver.source import SourceError

MAGIC = bytes([2, 1, 4, 3, 6, 5, 8, 7])

# A 14xx SDK 1.2 cfg in the style of the SDK's xwr14xx/mmw/profiles/profile_2d.cfg: 2 azimuth TX
# (mask 5).
CFG_14XX_SDK12 = """\
% xWR14xx, SDK 1.2, 2D (azimuth only)
sensorStop
flushCfg
dfeDataOutputMode 1

channelCfg 15 5 0
adcCfg 2 1
adcbufCfg 0 1 0 1
profileCfg 0 77 7 7 58 0 0 68 1 225 4500 0 0 30   % 225 samples -> 256 bins
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
frameCfg 0 1 16 0 100 1 0
guiMonitor 1   1 1  0 0  1
cfarCfg 0 2 8 4 3 0 1200
peakGrouping  1 1 1 1 224
multiObjBeamForming 1 0.5
calibDcRangeSig 0 -5 8 256
clutterRemoval 0
compRangeBiasAndRxChanPhase 0.0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0
measureRangeBiasAndRxChanPhase 0 1.5 0.2
CQRxSatMonitor 0 3 4 127 0
CQSigImgMonitor 0 111 4
analogMonitor 1 1
sensorStart
"""

# An xWR18xx SDK 3 cfg (the command set of SDK 3.5 xwr18xx/mmw/mss/mmw_cli.c): TX0, TX2 azimuth +
# TX1 elevation.
CFG_18XX_SDK3 = """\
% ***************************************************************
% xWR18xx, SDK 03.05, 3 TX (TX1 = elevation), 4 RX
% ***************************************************************
sensorStop
flushCfg
dfeDataOutputMode 1
channelCfg 15 7 0
adcCfg 2 1
adcbufCfg -1 0 1 1 1
profileCfg 0 77 100 6 60 0 0 29.982 1 200 5000 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
chirpCfg 2 2 0 0 0 0 0 2
frameCfg 0 2 32 0 100 1 0
lowPower 0 0
guiMonitor -1 1 1 0 1 0 1
cfarCfg -1 0 2 8 4 3 0 15 1
cfarCfg -1 1 0 4 2 3 1 15 1
multiObjBeamForming -1 1 0.5
clutterRemoval -1 0
calibDcRangeSig -1 0 -5 8 256
extendedMaxVelocity -1 0
lvdsStreamCfg -1 0 0 0
compRangeBiasAndRxChanPhase 0.0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0
measureRangeBiasAndRxChanPhase 0 1.5 0.2
CQRxSatMonitor 0 3 5 121 0
CQSigImgMonitor 0 127 4
analogMonitor 0 0
aoaFovCfg -1 -90 90 -90 90
cfarFovCfg -1 0 0 8.92
cfarFovCfg -1 1 -1 1.00
sensorStart
"""


def header(
    total, n_tlvs, *, frame=7, platform=0xA1443, n_obj=0, sub=None, version=0x01020005, cycles=1234
):
    h = MAGIC + struct.pack("<7I", version, total, platform, frame, cycles, n_obj, n_tlvs)
    return h if sub is None else h + struct.pack("<I", sub)


def tlv(t, payload):
    return struct.pack("<II", t, len(payload)) + payload


def info_for(device="xwr14xx", n_chirps=32, **kw):
    cfg = replace(RadarConfig(n_chirps=n_chirps), **kw)
    if device == "xwr68xx":
        cfg = replace(cfg, carrier_hz=60e9)
    return tf.parse_cfg(tf.make_cfg(cfg, device, frame_period_ms=100), device=device)


def good_packet(frame, device="xwr14xx", bins=256, nv=4, seed=0):
    rng = np.random.default_rng(seed + frame)
    heat = rng.integers(-2000, 2000, (nv, bins)) + 1j * rng.integers(-2000, 2000, (nv, bins))
    return tf.encode_packet(device, frame, profile_raw=rng.integers(0, 20000, bins), heatmap=heat)


# -- golden packets ---------------------------------------------------------------------


def test_golden_36_byte_header_and_padding():
    prof = struct.pack("<8H", *range(100, 108))
    body = tlv(2, prof)  # 8 + 16 = 24; 36 + 24 = 60 -> 4 pad bytes -> 64
    data = header(64, 1) + body + b"\x00" * 4
    assert len(data) == 64
    p = tf.parse_packet(data, "xwr14xx")
    assert (
        p.version,
        p.total_len,
        p.platform,
        p.frame_number,
        p.time_cpu_cycles,
        p.num_detected_obj,
        p.num_tlvs,
        p.sub_frame_number,
    ) == (0x01020005, 64, 0xA1443, 7, 1234, 0, 1, None)
    assert p.tlvs == {2: prof}
    assert tf.decode_profile(p.tlvs[2], 8).tolist() == list(range(100, 108))
    assert data == tf.encode_packet(
        "xwr14xx", 7, profile_raw=np.arange(100, 108), time_cpu_cycles=1234
    )


def test_golden_40_byte_header_subframe_and_pad_byte():
    body = tlv(6, struct.pack("<6I", 1, 2, 3, 4, 5, 6))  # 32 B; 40 + 32 = 72 -> 96
    data = header(96, 1, platform=0xA1843, sub=3, version=0x03050004) + body + b"\x0f" * 24
    p = tf.parse_packet(data, "xwr18xx")
    assert p.sub_frame_number == 3 and p.total_len == 96
    assert tf.decode_stats(p.tlvs[6]) == tf.Stats(1, 2, 3, 4, 5, 6)
    enc = tf.encode_packet(
        "xwr18xx",
        7,
        stats=(1, 2, 3, 4, 5, 6),
        sdk3=True,
        pad_byte=0x0F,
        sub_frame_number=3,
        time_cpu_cycles=1234,
    )
    assert enc == data


def test_zero_length_and_unknown_tlvs_are_accepted():
    body = tlv(1, b"") + tlv(0x1234, b"abcd") + tlv(2, struct.pack("<2H", 9, 10))
    n = 40 + len(body)
    total = n + (-n) % 32
    data = header(total, 3, platform=0xA1843, sub=0) + body + b"\x00" * (total - n)
    p = tf.parse_packet(data, "xwr18xx")
    assert p.tlvs[1] == b"" and p.tlvs[0x1234] == b"abcd" and p.tlvs[2] == b"\x09\x00\x0a\x00"
    assert len(tf.decode_points(p.tlvs[1], sdk3=True)) == 0
    fr = tf.PacketFramer("xwr18xx")
    assert len(fr.feed(data + data)) == 2


def test_points_sdk12_q_format():
    desc = struct.pack("<HH", 2, 9)
    pts = struct.pack("<HhHhhh", 10, -2, 500, 512, 1024, -256) + struct.pack(
        "<HhHhhh", 11, 3, 600, -512, 256, 0
    )
    got = tf.decode_points(desc + pts, sdk3=False)
    assert got.x_m.tolist() == [1.0, -1.0] and got.y_m.tolist() == [2.0, 0.5]
    assert got.z_m.tolist() == [-0.5, 0.0]
    assert got.range_idx.tolist() == [10, 11] and got.doppler_idx.tolist() == [-2, 3]
    assert got.peak_val.tolist() == [500, 600] and got.xyz_q_format == 9
    assert got.velocity_m_s is None
    enc = tf.encode_packet("xwr14xx", 1, points=[[1.0, 2.0, -0.5], [-1.0, 0.5, 0.0]])
    back = tf.decode_points(tf.parse_packet(enc, "xwr14xx").tlvs[1], sdk3=False)
    assert back.x_m.tolist() == [1.0, -1.0]
    with pytest.raises(tf.TiFormatError):
        tf.decode_points(desc + pts[:-1], sdk3=False)


def test_points_sdk3_float_and_side_info():
    payload = struct.pack("<4f", 1.5, 2.25, -0.5, -0.75)
    got = tf.decode_points(payload, sdk3=True)
    assert got.x_m.tolist() == [1.5] and got.velocity_m_s.tolist() == [-0.75]
    assert got.range_idx is None
    side = tf.decode_side_info(struct.pack("<2h", 153, -20))
    assert side.snr_db[0] == pytest.approx(15.3) and side.noise_db[0] == pytest.approx(-2.0)
    with pytest.raises(tf.TiFormatError):
        tf.decode_points(payload[:-1], sdk3=True)
    enc = tf.encode_packet(
        "xwr18xx", 2, points=[[1.5, 2.25, -0.5, -0.75]], side_info=[[15.3, -2.0]], sdk3=True
    )
    p = tf.parse_packet(enc, "xwr18xx")
    assert list(p.tlvs) == [1, 7] and p.num_detected_obj == 1


def test_temperature():
    payload = struct.pack("<iI10h", 0, 5000, 40, 41, 42, 43, 50, 51, 52, 45, 38, 39)
    t = tf.decode_temperature(payload)
    assert t.valid and t.time_ms == 5000 and t.rx_c == (40, 41, 42, 43)
    assert t.tx_c == (50, 51, 52) and t.pm_c == 45 and t.dig_c == (38, 39)
    with pytest.raises(tf.TiFormatError):
        tf.decode_temperature(payload[:-2])


def test_heatmap_imag_first_golden():
    # range bin 0: ant0 = 1 + 2j, ant1 = -3 + 4j; range bin 1: ant0 = 5 - 6j, ant1 = 7 + 8j
    payload = struct.pack("<8h", 2, 1, 4, -3, -6, 5, 8, 7)
    bins = ts.heatmap_to_bins(payload, n_range_bins=2, n_virtual=2)
    assert bins.dtype == np.complex64 and bins.shape == (2, 2)
    assert bins.tolist() == [[1 + 2j, 5 - 6j], [-3 + 4j, 7 + 8j]]
    with pytest.raises(tf.TiFormatError):
        ts.heatmap_to_bins(payload, 2, 3)


@pytest.mark.parametrize("n_virtual", [4, 8])
def test_plane_wave_angle_sign_through_beamformer(n_virtual):
    """A target at +20 deg (to the right) must come back at +20, not -20 (module docstring)."""
    theta = np.deg2rad(20.0)
    v = np.arange(n_virtual)
    x = 10000 * np.exp(1j * np.pi * v * np.sin(theta))  # TI virtual index v = tx * 4 + rx
    n_bins, r = 16, 5
    payload = bytearray(4 * n_bins * n_virtual)
    for ant in range(n_virtual):  # hand-packed: int16 imag, then int16 real
        struct.pack_into(
            "<hh",
            payload,
            4 * (r * n_virtual + ant),
            int(round(x[ant].imag)),
            int(round(x[ant].real)),
        )
    bins = ts.heatmap_to_bins(bytes(payload), n_bins, n_virtual)
    grid = angle_grid(np.deg2rad(60.0), np.deg2rad(0.25))
    a = steering_matrix(n_virtual, grid)
    peak = np.rad2deg(grid[np.argmax(doa_bartlett(bins[:, r], a))])
    assert peak == pytest.approx(20.0, abs=0.5)
    # reading the first int16 as real (TI Visualizer, pymmw) mirrors the angle: j * conj(x)
    misread = 1j * np.conj(bins[:, r])
    mirrored = np.rad2deg(grid[np.argmax(doa_bartlett(misread, a))])
    assert mirrored == pytest.approx(-20.0, abs=0.5)
    # and encode_packet writes the same bytes
    enc = tf.encode_packet(
        "xwr14xx",
        0,
        heatmap=np.where(np.arange(n_bins) == r, 1, 0)[None] * np.round(x.real)[:, None]
        + 1j * np.where(np.arange(n_bins) == r, 1, 0)[None] * np.round(x.imag)[:, None],
    )
    assert tf.parse_packet(enc, "xwr14xx").tlvs[4] == bytes(payload)


def test_parse_packet_rejects():
    good = good_packet(1)
    with pytest.raises(tf.TiFormatError):
        tf.parse_packet(good[:-40], "xwr14xx")
    with pytest.raises(tf.TiFormatError):
        tf.parse_packet(b"\x00" + good, "xwr14xx")
    bad = bytearray(good)
    struct.pack_into("<I", bad, 12, 100)  # not a multiple of 32
    with pytest.raises(tf.TiFormatError):
        tf.parse_packet(bytes(bad), "xwr14xx")


# -- framer ---------------------------------------------------------------------------------


def frames_of(packets):
    return [p.frame_number for p in packets]


def test_framer_clean_stream_4096_chunks():
    data = b"".join(good_packet(i) for i in range(10))
    fr = tf.PacketFramer("xwr14xx")
    out = []
    for i in range(0, len(data), 4096):
        out += fr.feed(data[i : i + 4096])
    assert frames_of(out) == list(range(10))
    assert (fr.packets, fr.resyncs, fr.bytes_discarded, fr.bad_packets, fr.dropped_frames) == (
        10,
        0,
        0,
        0,
        0,
    )
    assert out[0].total_len == 4672 and out[0].consumed == 4672


def test_framer_garbage_before_between_and_after():
    garbage = bytes(range(256)) * 3
    data = garbage + good_packet(0) + b"\xff" * 50 + good_packet(1) + garbage
    fr = tf.PacketFramer("xwr14xx")
    assert frames_of(fr.feed(data)) == [0, 1]
    assert fr.resyncs == 2  # found again after the leading garbage and after the 50 B
    assert fr.bad_packets == 0
    assert fr.bytes_discarded == len(garbage) + 50 + len(garbage) - 7
    out = fr.feed(good_packet(2))
    assert frames_of(out) == [2] and fr.resyncs == 3 and fr.bytes_discarded == 768 * 2 + 50


def test_framer_garbage_inside_packet_drops_only_that_packet():
    p1 = bytearray(good_packet(1))
    p1[100:100] = b"\x55" * 37  # noise (baud mismatch burst) inside TLV 2: TLV walk breaks
    # (noise inside the last TLV's payload that does not cross totalPacketLen cannot be told
    # from noise after the packet: such a packet is delivered with shifted samples)
    data = good_packet(0) + bytes(p1) + good_packet(2) + good_packet(3)
    fr = tf.PacketFramer("xwr14xx")
    got = frames_of(fr.feed(data))
    assert got[0] == 0 and got[-2:] == [2, 3] and 1 not in got
    assert fr.bad_packets >= 1 and fr.dropped_frames == 1


def test_framer_truncated_packet_then_good_one():
    data = good_packet(0)[:3000] + good_packet(1) + good_packet(2)
    fr = tf.PacketFramer("xwr14xx")
    out = fr.feed(data)
    assert frames_of(out) == [1, 2]
    assert fr.bad_packets == 1 and fr.bytes_discarded == 3000


def test_framer_truncated_packet_resyncs_before_its_claimed_length():
    """The next magic inside a truncated packet resyncs at once, not after totalPacketLen."""
    fr = tf.PacketFramer("xwr14xx")
    assert fr.feed(good_packet(0)[:1000]) == []
    out = fr.feed(good_packet(1)[: 4672 - 100] + b"")  # fewer bytes than packet 0 claimed
    assert out == []
    assert frames_of(fr.feed(good_packet(1)[4672 - 100 :])) == [1]


def test_framer_impossible_total_len():
    bad = bytearray(good_packet(0))
    struct.pack_into("<I", bad, 12, 4672 + 7)  # not a multiple of 32
    huge = bytearray(good_packet(1))
    struct.pack_into("<I", huge, 12, 1 << 30)  # beyond max_packet_bytes
    small = bytearray(good_packet(2))
    struct.pack_into("<I", small, 12, 32)  # smaller than the header
    fr = tf.PacketFramer("xwr14xx")
    out = fr.feed(bytes(bad) + bytes(huge) + bytes(small) + good_packet(3))
    assert frames_of(out) == [3]
    assert fr.bad_packets == 3 and fr.bytes_discarded == 3 * 4672


def test_framer_tlv_length_beyond_packet():
    bad = bytearray(good_packet(0))
    struct.pack_into("<I", bad, 36 + 4, 10_000)  # TLV 2 length > totalPacketLen
    fr = tf.PacketFramer("xwr14xx")
    assert frames_of(fr.feed(bytes(bad) + good_packet(1))) == [1]
    assert fr.bad_packets == 1 and "TLV length" in fr.last_error


def test_framer_one_byte_at_a_time_with_noise():
    data = b"\x01\x02\x03" + good_packet(0) + b"\x02\x01\x04" + good_packet(1)
    fr = tf.PacketFramer("xwr14xx")
    out = []
    for b in data:
        out += fr.feed(bytes([b]))
    assert frames_of(out) == [0, 1] and fr.bytes_discarded == 6
    assert fr.buffered_bytes == 0


def test_framer_frame_number_gap_and_restart():
    fr = tf.PacketFramer("xwr14xx")
    fr.feed(good_packet(10) + good_packet(11) + good_packet(15))
    assert fr.dropped_frames == 3
    fr.feed(good_packet(1))  # a demo restart: not counted
    assert fr.dropped_frames == 3 and fr.packets == 4


def test_framer_magic_in_padding_and_deleted_pad_byte():
    # a packet whose padding holds a stale magic word: the packet and the next are kept
    body = tlv(2, struct.pack("<8H", *range(8)))
    n = 36 + len(body)
    stale = (MAGIC + b"\x00" * 32)[: 64 - n]
    p0 = header(64, 1, frame=0) + body + stale
    fr = tf.PacketFramer("xwr14xx")
    assert frames_of(fr.feed(p0 + good_packet(1))) == [0, 1]
    # a packet that lost one padding byte: it and the next packet are both delivered
    p = good_packet(2)
    short = p[:-1]
    assert frames_of(fr.feed(short + good_packet(3))) == [2, 3]


def test_framer_bounded_buffer_and_never_raises():
    fr = tf.PacketFramer("xwr14xx", max_packet_bytes=8192)
    rng = np.random.default_rng(0)
    fr.feed(rng.integers(0, 256, 300_000, dtype=np.uint8).tobytes())
    assert fr.buffered_bytes <= fr.buffer_limit_bytes
    fake = header(8192, 0)  # a header that waits for 8 KiB that never make a packet
    fr.feed(fake + b"\x00" * 20_000)
    assert fr.buffered_bytes <= fr.buffer_limit_bytes
    assert fr.feed(None) == [] and fr.feed("text") == []  # wrong types: counted, not raised
    assert frames_of(fr.feed(good_packet(5))) == [5]


def test_framer_rejects_bad_arguments():
    with pytest.raises(tf.TiConfigError):
        tf.PacketFramer("xwr99xx")
    with pytest.raises(SourceError):
        tf.PacketFramer("xwr14xx", max_packet_bytes=10)


# -- configuration --------------------------------------------------------------------------


@pytest.mark.parametrize("device", list(tf.DEVICES))
def test_make_cfg_each_device_round_trips(device):
    cfg = RadarConfig(n_chirps=32, n_tx=2)
    if device == "xwr68xx":
        cfg = replace(cfg, carrier_hz=60e9)
    lines = tf.make_cfg(cfg, device, frame_period_ms=100)
    assert lines[:2] == ["sensorStop", "flushCfg"] and lines[-1] == "sensorStart"
    assert not any("%" in line for line in lines)
    gui = [line.split()[1:] for line in lines if line.startswith("guiMonitor")]
    assert len(gui) == 1 and len(gui[0]) == tf.DEVICES[device].guimonitor_args
    comp = [line for line in lines if line.startswith("compRangeBias")][0].split()
    assert len(comp) == 2 + 2 * 4 * tf.DEVICES[device].max_tx
    info = tf.parse_cfg(lines, device=device)
    assert info.tlvs == {tf.TLV_RANGE_PROFILE, tf.TLV_AZIMUTH_STATIC_HEATMAP}
    assert info.n_range_bins == 256 and info.n_doppler_bins == 32
    assert info.n_virtual_azimuth == 8 and info.n_tx_elevation == 0
    assert info.frame_period_ms == 100
    got, want = info.config, cfg
    for name in ("carrier_hz", "slope_hz_per_s", "sample_period_s", "chirp_period_s"):
        assert getattr(got, name) == pytest.approx(getattr(want, name), rel=1e-6)
    assert (got.n_samples, got.n_chirps, got.n_rx, got.n_tx) == (256, 32, 4, 2)
    assert info.sdk3 is (tf.DEVICES[device].default_sdk == 3)


def test_make_cfg_device_specifics():
    cfg = RadarConfig(n_chirps=32, n_tx=2)
    l14 = tf.make_cfg(cfg, "xwr14xx", frame_period_ms=100, sdk=1)
    assert "channelCfg 15 5 0" in l14 and "adcbufCfg 0 1 0 1" in l14
    assert "guiMonitor 0 1 0 1 0 0" in l14 and "chirpCfg 1 1 0 0 0 0 0 4" in l14
    assert "profileCfg 0 77 31.04 7 48.96 0 0 50 1 256 6250 0 0 30" in l14
    l16 = tf.make_cfg(cfg, "xwr16xx", frame_period_ms=100)
    assert "channelCfg 15 3 0" in l16 and "guiMonitor -1 0 1 0 1 0 0" in l16
    l18 = tf.make_cfg(cfg, "xwr18xx", frame_period_ms=200, sdk=3, noise_profile=True, stats=True)
    assert "guiMonitor -1 0 1 1 1 0 1" in l18
    assert tf.parse_cfg(l18).tlvs == {2, 3, 4, 6, 9}
    l18_2 = tf.make_cfg(cfg, "xwr18xx", frame_period_ms=100, sdk=2)
    assert any(line.startswith("peakGrouping -1") for line in l18_2)
    assert tf.parse_cfg(l18_2, device="xwr18xx").sdk3 is False


def test_awr1443_refuses_the_paper_cube():
    with pytest.raises(tf.TiConfigError) as err:
        tf.make_cfg(RadarConfig(), "xwr14xx", frame_period_ms=100)
    assert str(err.value).startswith(
        "radar cube 256 samples x 128 chirps x 4 antennas = 524288 B does not fit the xwr14xx "
        "demo's 262144 B: at 256 samples use at most 64 chirps"
    )
    assert isinstance(err.value, SourceError)
    tf.make_cfg(RadarConfig(n_chirps=64), "xwr14xx", frame_period_ms=100)  # fits exactly
    tf.make_cfg(RadarConfig(), "xwr18xx", frame_period_ms=100)  # 1 MiB L3: fits


def test_make_cfg_other_refusals():
    cfg = RadarConfig(n_chirps=32)
    with pytest.raises(tf.TiConfigError, match="band"):
        tf.make_cfg(cfg, "xwr68xx", frame_period_ms=100)  # 77 GHz on a 60 GHz part
    with pytest.raises(tf.TiConfigError, match="ms at 921600 baud"):
        tf.make_cfg(cfg, "xwr14xx", frame_period_ms=40)  # 4672 B need 50.7 ms
    tf.make_cfg(cfg, "xwr14xx", frame_period_ms=40, baud_rate=None)
    with pytest.raises(tf.TiConfigError, match="idle"):
        tf.make_cfg(replace(cfg, chirp_period_s=40e-6), "xwr14xx", frame_period_ms=100)
    with pytest.raises(tf.TiConfigError, match="azimuth TX"):
        tf.make_cfg(replace(cfg, n_tx=3), "xwr18xx", frame_period_ms=100)
    with pytest.raises(tf.TiConfigError, match="SDK 3"):
        tf.make_cfg(cfg, "xwr14xx", frame_period_ms=100, sdk=3)
    with pytest.raises(tf.TiConfigError, match="unknown TI device"):
        tf.make_cfg(cfg, "awr2944", frame_period_ms=100)


def test_parse_cfg_14xx_sdk12():
    info = tf.parse_cfg(CFG_14XX_SDK12)
    c = info.config
    assert info.n_adc_samples == 225 and info.n_range_bins == 256 and c.n_samples == 256
    assert info.n_doppler_bins == 16 and c.n_chirps == 16
    assert (c.n_rx, c.n_tx, info.n_virtual_azimuth, info.n_tx_elevation) == (4, 2, 8, 0)
    assert info.tlvs == {1, 2, 3, 6} and info.sdk3 is False
    assert info.frame_period_ms == 100 and info.gui_monitor == (1, 1, 1, 0, 0, 1)
    assert c.carrier_hz == 77e9 and c.slope_hz_per_s == pytest.approx(68e12)
    assert c.sample_period_s == pytest.approx(1 / 4.5e6)
    assert c.chirp_period_s == pytest.approx(65e-6)
    assert info.lines[0] == "sensorStop" and "guiMonitor 1 1 1 0 0 1" in info.lines
    assert not any("%" in line for line in info.lines)


def test_parse_cfg_18xx_sdk3():
    info = tf.parse_cfg(CFG_18XX_SDK3.splitlines())
    c = info.config
    assert info.n_adc_samples == 200 and info.n_range_bins == 256
    assert info.n_doppler_bins == 32
    assert (c.n_rx, c.n_tx, info.n_virtual_azimuth, info.n_tx_elevation) == (4, 2, 8, 1)
    assert info.sdk3 is True
    assert info.tlvs == {1, 7, 2, 4, 6, 9}
    assert c.slope_hz_per_s == pytest.approx(29.982e12) and c.chirp_period_s == pytest.approx(
        160e-6
    )


def test_parse_cfg_errors():
    with pytest.raises(tf.TiConfigError, match="lacks"):
        tf.parse_cfg(["sensorStop", "% nothing"])
    lines = CFG_14XX_SDK12.replace("frameCfg 0 1 16", "frameCfg 0 2 16")
    with pytest.raises(tf.TiConfigError, match="chirp 2"):
        tf.parse_cfg(lines)
    with pytest.raises(tf.TiConfigError, match="non-numeric"):
        tf.parse_cfg(CFG_14XX_SDK12.replace("channelCfg 15 5 0", "channelCfg x 5 0"))
    with pytest.raises(tf.TiConfigError, match="advanced"):
        tf.parse_cfg(CFG_14XX_SDK12.replace("dfeDataOutputMode 1", "dfeDataOutputMode 3"))


# -- scaling and frames ---------------------------------------------------------------------


def test_profile_scaling_awr1443_formula():
    info = info_for("xwr14xx")
    raw = np.array([0, 512, 5120], np.uint16)
    lin = ts.profile_to_linear(raw, info, "xwr14xx", 2)
    db = 20 * np.log10(lin)
    assert db == pytest.approx(raw / 512 * 6.0206 - 18.06, abs=0.01)  # Visualizer's (docs/TI.md)
    assert lin.dtype == np.float32
    assert np.all(
        np.isfinite(ts.profile_to_linear(np.array([65535], np.uint16), info, "xwr14xx", 2))
    )


def test_profile_scale_per_platform():
    i18 = info_for("xwr18xx")
    assert ts.profile_scale(i18, "xwr18xx", 3) == (pytest.approx(1 / 256), pytest.approx(1 / 8))
    assert ts.profile_scale(i18, "xwr18xx", 3.1)[0] == pytest.approx(1 / 512)
    i68 = info_for("xwr68xx", n_tx=2)  # Nv = 8; 2D comp 16 / 32 from SDK 3.2
    assert ts.profile_scale(i68, "xwr68xx", 3) == (
        pytest.approx(1 / 256),
        pytest.approx(32 / 256 * 16 / 32),
    )
    i18e = tf.parse_cfg(CFG_18XX_SDK3)  # Nv = 12 -> 2**4 / 12
    assert ts.profile_scale(i18e, "xwr18xx", 3)[0] == pytest.approx(16 / 12 / 256)
    i14e = tf.parse_cfg(
        CFG_14XX_SDK12.replace("chirpCfg 1 1 0 0 0 0 0 4", "chirpCfg 1 1 0 0 0 0 0 2")
    )
    assert i14e.n_tx_elevation == 1
    assert ts.profile_scale(i14e, "xwr14xx", 1)[0] == pytest.approx(4 / 3 / 512)
    i16 = info_for("xwr16xx")  # comp1(64, 256) = (3**2/256) / (2**2/64)
    assert ts.profile_scale(i16, "xwr16xx", 3)[1] == pytest.approx(9 / 256 / (4 / 64) * 0.5)


@pytest.mark.parametrize("device,sdk", [("xwr14xx", 2), ("xwr18xx", 3), ("xwr16xx", 3)])
def test_simulator_frame_round_trip(device, sdk):
    from radar_driver.sim.simulator import Simulator

    sim = Simulator("aisle", seed=3, config=RadarConfig(n_chirps=32))
    frame, _ = sim.frame(0)
    info = info_for(device)
    scale, comp = ts.profile_scale(info, device, sdk)
    profile = frame.profile.astype(np.float64) / frame.profile.max() * 1e4 * comp
    heat = frame.bins / np.abs(frame.bins).max() * 30000
    packet = tf.encode_packet(
        device, 42, profile_raw=ts.profile_from_linear(profile, info, device, sdk), heatmap=heat
    )
    fr = tf.PacketFramer(device)
    (p,) = fr.feed(packet)
    out = ts.packet_to_frame(p, info, device, sdk, radar_id="front", t_sample_ns=5, t_publish_ns=6)
    assert out.seq == 42 and out.radar_id == "front" and out.config.radar_id == "front"
    assert out.profile.dtype == np.float32 and out.profile.shape == (256,)
    rel = np.abs(out.profile / profile - 1)
    assert rel.max() <= 2 ** (0.5 * scale) - 1 + 1e-6  # half a quantisation step in log2
    assert out.bins.shape == (4, 256) and out.bins.dtype == np.complex64
    assert np.abs(out.bins - heat).max() <= np.sqrt(0.5) + 1e-3
    assert (out.t_sample_ns, out.t_publish_ns) == (5, 6)


def test_packet_to_frame_without_profile_and_mismatch():
    info = info_for("xwr14xx")
    p = tf.parse_packet(tf.encode_packet("xwr14xx", 1, stats=(0,) * 6), "xwr14xx")
    assert (
        ts.packet_to_frame(p, info, "xwr14xx", 2, radar_id="r", t_sample_ns=0, t_publish_ns=0)
        is None
    )
    p = tf.parse_packet(tf.encode_packet("xwr14xx", 1, profile_raw=np.zeros(128)), "xwr14xx")
    with pytest.raises(tf.TiFormatError, match="256 bins"):
        ts.packet_to_frame(p, info, "xwr14xx", 2, radar_id="r", t_sample_ns=0, t_publish_ns=0)
    p = tf.parse_packet(tf.encode_packet("xwr14xx", 1, profile_raw=np.zeros(256)), "xwr14xx")
    f = ts.packet_to_frame(p, info, "xwr14xx", 2, radar_id="r", t_sample_ns=0, t_publish_ns=0)
    assert f.bins is None


def test_range_doppler_decode():
    rd = np.arange(8 * 4, dtype=np.uint16).reshape(8, 4)
    p = tf.parse_packet(tf.encode_packet("xwr14xx", 1, range_doppler_raw=rd), "xwr14xx")
    assert np.array_equal(tf.decode_range_doppler(p.tlvs[5], 8, 4), rd)
    with pytest.raises(tf.TiFormatError):
        tf.decode_range_doppler(p.tlvs[5], 8, 5)


def test_devices_table():
    assert {
        d: (v.header_bytes, v.platform, v.guimonitor_args, v.l3_bytes)
        for d, v in tf.DEVICES.items()
    } == {
        "xwr14xx": (36, 0xA1443, 6, 262_144),
        "xwr16xx": (40, 0xA1642, 7, 786_432),
        "xwr18xx": (40, 0xA1843, 7, 1_048_576),
        "xwr68xx": (40, 0xA6843, 7, 786_432),
    }
