"""DCA1000 pieces without sockets: commands, data packets, frame assembly, sample orders, DSP."""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import RadarConfig
from radar_driver.dca1000 import (
    CMD_CONFIG_FPGA,
    CMD_CONFIG_RECORD,
    CMD_START_RECORD,
    Dca1000ProtocolError,
    FrameAssembler,
    config_fpga_payload,
    config_record_payload,
    decode_command,
    decode_response,
    encode_command,
    encode_data_packet,
    encode_frame_packets,
    encode_response,
    parse_data_packet,
)
from radar_driver.dca1000_signal import ClutterFilter, deinterleave, frame_from_adc, interleave
from radar_driver.sim.signal import Paths, if_signal
from radar_driver.source import SourceError, make_source


# -- commands -----------------------------------------------------------------------------------
def test_start_record_bytes_are_the_documented_frame():
    assert encode_command(CMD_START_RECORD) == bytes.fromhex("5aa5 0500 0000 aaee")


def test_config_fpga_payloads_for_both_lane_counts():
    pkt = encode_command(CMD_CONFIG_FPGA, config_fpga_payload("xwr16xx"))
    assert pkt.hex() == "5aa50300060001020102031eaaee"
    assert config_fpga_payload("xwr14xx") == bytes([1, 1, 1, 2, 3, 30])
    cmd, body = decode_command(encode_command(CMD_CONFIG_RECORD, config_record_payload(1456)))
    assert cmd == CMD_CONFIG_RECORD and body == bytes.fromhex("b005 350c 0000")  # 1456 B, 25 us


def test_response_round_trip_and_errors():
    assert decode_response(encode_response(5, 0)) == (5, 0)
    assert decode_response(encode_response(3, 1)) == (3, 1)
    with pytest.raises(Dca1000ProtocolError, match="8 B"):
        decode_response(b"\x5a\xa5\x05\x00")
    with pytest.raises(Dca1000ProtocolError, match="0xA55A"):
        decode_response(bytes.fromhex("0000050000000000"))
    with pytest.raises(Dca1000ProtocolError, match="< 504"):
        encode_command(3, bytes(504))
    with pytest.raises(Dca1000ProtocolError, match="footer"):
        decode_command(bytes.fromhex("5aa5050000000000"))


# -- data packets -------------------------------------------------------------------------------
def test_data_packet_header_is_u32_seq_and_48_bit_count():
    pkt = encode_data_packet(7, 0x0102_0304_0506, b"\x01\x00\xff\xff")
    assert pkt[:10].hex() == "07000000" + "060504030201"
    seq, count, payload = parse_data_packet(pkt)
    assert (seq, count) == (7, 0x0102_0304_0506)
    assert np.frombuffer(payload, "<i2").tolist() == [1, -1]


def test_parse_from_a_larger_buffer_and_bad_packets():
    buf = bytearray(100)
    pkt = encode_data_packet(1, 0, b"\x02\x00")
    buf[: len(pkt)] = pkt
    assert parse_data_packet(buf, len(pkt))[2].tobytes() == b"\x02\x00"
    with pytest.raises(Dca1000ProtocolError, match="header"):
        parse_data_packet(b"\x00" * 9)
    with pytest.raises(Dca1000ProtocolError, match="int16"):
        parse_data_packet(b"\x00" * 11)


def test_encode_frame_packets_sizes():
    pkts = encode_frame_packets(
        np.arange(1000, dtype=np.int16), start_seq=5, start_byte_count=100, payload_bytes=600
    )
    assert [len(p) - 10 for p in pkts] == [600, 600, 600, 200]
    assert [parse_data_packet(p)[:2] for p in pkts] == [(5, 100), (6, 700), (7, 1300), (8, 1900)]


# -- frame assembly -----------------------------------------------------------------------------
def _stream(n_frames, frame_words, payload_bytes, seed=0):
    """Packets of ``n_frames`` consecutive random frames streamed as one byte stream."""
    rng = np.random.default_rng(seed)
    frames = rng.integers(-2000, 2000, (n_frames, frame_words)).astype(np.int16)
    frames[frames == 0] = 1  # zero marks a lost sample in the checks below
    return frames, encode_frame_packets(frames.reshape(-1), payload_bytes=payload_bytes)


def _feed(asm, packets):
    out = []
    for pkt in packets:
        seq, count, payload = parse_data_packet(pkt)
        out.extend(asm.add(seq, count, payload))
    return out


def test_frames_not_a_multiple_of_the_payload_are_split_across_packets():
    frames, pkts = _stream(5, 1000, 1456)  # 2000 B frames, 1456 B packets
    asm = FrameAssembler(2000)
    out = _feed(asm, pkts)
    assert [(i, c) for i, _, c in out] == [(i, True) for i in range(5)]
    for i, words, _ in out:
        np.testing.assert_array_equal(words, frames[i])
    assert asm.lost_packets == asm.out_of_order == asm.incomplete_frames == 0


def test_loss_zero_fills_and_flags_the_frame():
    frames, pkts = _stream(4, 1000, 600)  # 8000 B in 14 packets
    lost = 5  # bytes 3000..3600 of frame 1 (bytes 1000..1600)
    out = _feed(asm := FrameAssembler(2000), pkts[:lost] + pkts[lost + 1 :])
    assert [(i, c) for i, _, c in out] == [(0, True), (1, False), (2, True), (3, True)]
    words = out[1][1]
    assert np.all(words[500:800] == 0) and np.all(words[:500] != 0) and np.all(words[800:] != 0)
    assert asm.lost_packets == 1 and asm.incomplete_frames == 1 and asm.missing_bytes == 600
    assert asm.last_missing[1] == 600


def test_reordering_and_duplicates_are_counted_and_harmless():
    frames, pkts = _stream(3, 1000, 600)
    order = list(range(len(pkts)))
    order[2], order[3] = order[3], order[2]
    order[7], order[9] = order[9], order[7]
    sent = [pkts[i] for i in order] + [pkts[4]] * 0
    sent.insert(6, pkts[5])  # a duplicate
    asm = FrameAssembler(2000)
    out = _feed(asm, sent)
    assert [(i, c) for i, _, c in out] == [(0, True), (1, True), (2, True)]
    for i, words, _ in out:
        np.testing.assert_array_equal(words, frames[i])
    assert asm.out_of_order == 3 and asm.duplicates == 1 and asm.lost_packets == 0


def test_a_late_packet_after_its_frame_was_pushed_out():
    frames, pkts = _stream(6, 1000, 2000)  # one packet per frame
    asm = FrameAssembler(2000, max_in_flight=2)
    out = _feed(asm, [pkts[0], pkts[2], pkts[3], pkts[4], pkts[1], pkts[5]])
    assert [(i, c) for i, _, c in out] == [(0, True), (2, True), (3, True), (4, True), (5, True)]
    assert asm.missing_frames == 1 and asm.late_packets == 1


def test_bounded_memory_pushes_out_old_incomplete_frames():
    frames, pkts = _stream(10, 1000, 600)
    sent = [p for k, p in enumerate(pkts) if k % 4 != 1]  # loses a piece of every frame
    asm = FrameAssembler(2000, max_in_flight=3)
    out = []
    for pkt in sent:
        out.extend(_feed(asm, [pkt]))
        assert len(asm._pending) <= 3
    assert [i for i, _, _ in out] == list(range(len(out)))
    assert asm.incomplete_frames >= 1


def test_restart_of_the_sequence_delivers_and_starts_over():
    frames, pkts = _stream(3, 1000, 400)
    asm = FrameAssembler(2000)
    out = _feed(asm, pkts[:12])  # 2.4 frames, then the FPGA restarts from seq 1
    assert [(i, c) for i, _, c in out] == [(0, True), (1, True)]
    out = _feed(asm, pkts)
    assert [(i, c) for i, _, c in out] == [(2, False), (0, True), (1, True), (2, True)]
    assert asm.restarts == 1


def test_joining_a_running_stream_skips_the_partial_frame():
    frames, pkts = _stream(4, 1000, 600)
    asm = FrameAssembler(2000)
    out = _feed(asm, pkts[2:])  # byte 1200 of frame 0
    assert [(i, c) for i, _, c in out] == [(1, True), (2, True), (3, True)]
    assert asm.skipped_partial == 1 and asm.lost_packets == 0 and asm.late_packets == 0


def test_byte_count_inconsistency_is_counted():
    asm = FrameAssembler(8)
    asm.add(1, 0, b"\x01\x00\x02\x00")
    asm.add(2, 6, b"\x01\x00")  # should be at 4
    assert asm.byte_count_errors == 1


# -- sample orders ------------------------------------------------------------------------------
def test_two_lane_iiqq_by_hand():
    # 1 chirp, 2 RX, 2 samples: RX0: I0 I1 Q0 Q1, RX1: I0 I1 Q0 Q1
    w = np.array([1, 2, 10, 20, 3, 4, 30, 40], dtype=np.int16)
    x = deinterleave(w, "xwr18xx", True, False, n_samples=2, n_chirps=1, n_rx=2)
    assert x.dtype == np.complex64 and x.shape == (1, 2, 2)
    assert x[0].tolist() == [[1 + 10j, 2 + 20j], [3 + 30j, 4 + 40j]]
    swapped = deinterleave(w, "xwr68xx", True, True, n_samples=2, n_chirps=1, n_rx=2)
    assert swapped[0].tolist() == [[10 + 1j, 20 + 2j], [30 + 3j, 40 + 4j]]


def test_four_lane_iq_blocks_by_hand():
    # 1 chirp, 4 RX, 2 samples: per sample I_rx0..3 then Q_rx0..3
    w = np.array([1, 2, 3, 4, 10, 20, 30, 40, 5, 6, 7, 8, 50, 60, 70, 80], dtype=np.int16)
    x = deinterleave(w, "xwr14xx", True, False, n_samples=2, n_chirps=1, n_rx=4)
    assert x[0].tolist() == [
        [1 + 10j, 5 + 50j],
        [2 + 20j, 6 + 60j],
        [3 + 30j, 7 + 70j],
        [4 + 40j, 8 + 80j],
    ]
    swapped = deinterleave(w, "xwr14xx", True, True, n_samples=2, n_chirps=1, n_rx=4)
    assert swapped[0, 0].tolist() == [10 + 1j, 50 + 5j]


def test_real_only_both_layouts():
    w = np.arange(1, 9, dtype=np.int16)  # 1 chirp, 2 RX, 4 samples
    x = deinterleave(w, "xwr16xx", False, n_samples=4, n_chirps=1, n_rx=2)
    assert x[0].tolist() == [[1, 2, 3, 4], [5, 6, 7, 8]]
    y = deinterleave(w, "xwr14xx", False, n_samples=4, n_chirps=1, n_rx=2)
    assert y[0].tolist() == [[1, 3, 5, 7], [2, 4, 6, 8]]


def test_tdm_chirps_interleaved_by_tx_become_virtual_elements():
    # 2 chirp loops x 2 TX x 1 RX, 2 samples, 2-lane IQ: chirp slot s = q * n_tx + t
    slots = [np.array([s, s, 100 + s, 100 + s]) for s in range(4)]
    x = deinterleave(
        np.concatenate(slots).astype(np.int16),
        "xwr16xx",
        True,
        False,
        n_samples=2,
        n_chirps=2,
        n_rx=1,
        n_tx=2,
    )
    assert x.shape == (2, 2, 2)
    assert x[1, 0, 0] == 2 + 102j and x[1, 1, 0] == 3 + 103j  # loop 1: TX0 then TX1


@pytest.mark.parametrize("device", ["xwr16xx", "xwr14xx"])
@pytest.mark.parametrize("complex_, iq_swap", [(True, False), (True, True), (False, False)])
def test_interleave_is_the_inverse(device, complex_, iq_swap, rng):
    a = rng.integers(-500, 500, (3, 8, 6)) + (
        1j * rng.integers(-500, 500, (3, 8, 6)) if complex_ else 0
    )
    w = interleave(a, device, complex_, iq_swap, n_tx=2)
    np.testing.assert_array_equal(deinterleave(w, device, complex_, iq_swap, 6, 3, 4, 2), a)


def test_deinterleave_rejects_wrong_sizes_and_devices():
    with pytest.raises(InputError, match="words"):
        deinterleave(np.zeros(10, np.int16), n_samples=4, n_chirps=1, n_rx=1)
    with pytest.raises(InputError, match="unknown DCA1000 device"):
        deinterleave(np.zeros(8, np.int16), "awr9999", n_samples=4, n_chirps=1, n_rx=1)


# -- DSP ----------------------------------------------------------------------------------------
def test_target_comes_back_at_its_bin_and_phase_slope():
    cfg = RadarConfig(n_samples=128, n_chirps=16, n_rx=4, n_tx=2)
    theta = np.deg2rad(-25.0)
    r = 37 * cfg.range_resolution_m
    words = interleave(if_signal(cfg, Paths.direct(r, theta)), "xwr18xx", n_tx=2, scale=2000)
    f = frame_from_adc(deinterleave(words, "xwr18xx", True, False, 128, 16, 4, 2), cfg, seq=3)
    assert f.profile.dtype == np.float32 and f.bins.dtype == np.complex64
    assert f.bins.shape == (8, 128) and int(np.argmax(f.profile)) == 37 and f.seq == 3
    step = np.angle(f.bins[1:, 37] * np.conj(f.bins[:-1, 37]))
    np.testing.assert_allclose(step, np.pi * np.sin(theta), atol=0.02)
    assert f.complete


def test_clutter_filter_fades_static_echoes_not_new_ones():
    flt = ClutterFilter(tau_s=0.1, frame_period_s=0.05)
    static = np.full((2, 4), 10 + 0j, np.complex64)
    outs = [np.abs(flt(static)).max() for _ in range(40)]
    assert outs[0] > 5 and outs[-1] < 1e-3 * outs[0]
    fresh = static.copy()
    fresh[:, 2] += 5
    assert abs(flt(fresh)[0, 2]) > 4  # a new echo passes
    with pytest.raises(InputError):
        ClutterFilter(0.0, 0.05)


# -- spec errors (no socket traffic) ------------------------------------------------------------
@pytest.mark.parametrize(
    "spec, message",
    [
        ("dca1000:nope=1", "unknown option 'nope'"),
        ("dca1000:data_port=70000", "not a UDP port"),
        ("dca1000:cfg_port=0", "not a UDP port"),
        ("dca1000:data_port=x", "is not a int"),
        ("dca1000:device=xwr99xx", "unknown device"),
        ("dca1000:rx=5,device=xwr14xx", "4 LVDS lanes"),
        ("dca1000:bind=10.255.255.1,data_port=0,cfg_bind_port=0", "cannot be bound"),
        ("dca1000:host=no..such..host,data_port=0,cfg_bind_port=0,bind=127.0.0.1", "host="),
    ],
)
def test_bad_options_are_one_clear_source_error(spec, message):
    src = make_source(spec)
    with pytest.raises(SourceError, match=message) as exc:
        src.open()
    assert "\n" not in str(exc.value) and str(exc.value).startswith("dca1000")
