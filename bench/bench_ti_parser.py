"""Benchmark of the TI data-port parser: packets/s of a typical 4.7 kB packet on one core.

The packet is the UART budget case of `radar_driver.ti_format.make_cfg`: xWR14xx, 36-byte header,
range profile (256 bins) + azimuth heatmap (256 bins x 4 virtual antennas) = 4672 B. The
stream is fed in 4096-byte reads, as from a serial port, and every packet is converted to a
`RadarFrame` (profile to linear, heatmap to complex bins). Baseline in the same process: a
naive parser that handles every byte in a Python loop (magic-word state machine). Target: >= 2,000
packets/s.

    python bench/bench_ti_parser.py [--packets 5000] [--chunk 4096] [--repeats 3]
"""

import _common  # noqa: E402  (before numpy: one BLAS thread, the repo on sys.path)
from _common import best_time  # noqa: E402

import argparse  # noqa: E402
import struct  # noqa: E402
import sys  # noqa: E402


import numpy as np  # noqa: E402

from avoid.frames import RadarConfig  # noqa: E402
from radar_driver import ti_format as tf  # noqa: E402
from radar_driver import ti_signal as ts  # noqa: E402

DEVICE, SDK = "xwr14xx", 2
TARGET_RATE = 2_000.0


def make_stream(n_packets: int) -> tuple[bytes, tf.CfgInfo, int]:
    info = tf.parse_cfg(tf.make_cfg(RadarConfig(n_chirps=32), DEVICE, frame_period_ms=100))
    rng = np.random.default_rng(0)
    packets = []
    for k in range(16):
        heat = rng.integers(-3000, 3000, (4, 256)) + 1j * rng.integers(-3000, 3000, (4, 256))
        packets.append(
            tf.encode_packet(DEVICE, k, profile_raw=rng.integers(3000, 9000, 256), heatmap=heat)
        )
    # frame numbers increase through the stream (so no drops are counted)
    stream = bytearray()
    for i in range(n_packets):
        p = bytearray(packets[i % 16])
        struct.pack_into("<I", p, 20, i)
        stream += p
    return bytes(stream), info, len(packets[0])


def run_framer(stream: bytes, info, chunk: int) -> int:
    framer = tf.PacketFramer(DEVICE)
    n = 0
    for pos in range(0, len(stream), chunk):
        for packet in framer.feed(stream[pos : pos + chunk]):
            frame = ts.packet_to_frame(
                packet, info, DEVICE, SDK, radar_id="r0", t_sample_ns=0, t_publish_ns=0
            )
            n += frame is not None
    return n


def run_naive(stream: bytes, info, chunk: int) -> int:
    """A byte-at-a-time state machine in Python (the style of pymmw's reader, ``aux_buffer`` in
    ``source/mss/x8_mmw.py`` of github.com/m6c7l/pymmw)."""
    magic = tf.MAGIC
    n = 0
    matched = 0
    packet = bytearray()
    total = 0
    for pos in range(0, len(stream), chunk):
        for byte in stream[pos : pos + chunk]:
            if matched < 8:  # looking for the magic word, one byte at a time
                if byte == magic[matched]:
                    matched += 1
                    packet.append(byte)
                else:
                    matched = 1 if byte == magic[0] else 0
                    packet = bytearray(magic[:matched])
                continue
            packet.append(byte)
            if len(packet) == 16:
                total = struct.unpack_from("<I", packet, 12)[0]
            if len(packet) >= 16 and len(packet) == total:
                ts.packet_to_frame(
                    tf.parse_packet(bytes(packet), DEVICE),
                    info,
                    DEVICE,
                    SDK,
                    radar_id="r0",
                    t_sample_ns=0,
                    t_publish_ns=0,
                )
                n += 1
                matched, packet, total = 0, bytearray(), 0
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--packets", type=int, default=5000)
    ap.add_argument("--baseline-packets", type=int, default=300)
    ap.add_argument("--chunk", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    stream, info, size = make_stream(args.packets)
    assert run_framer(stream, info, args.chunk) == args.packets
    t = best_time(lambda: run_framer(stream, info, args.chunk), args.repeats)
    rate = args.packets / t
    base_stream = stream[: size * args.baseline_packets]
    assert run_naive(base_stream, info, args.chunk) == args.baseline_packets
    tb = best_time(lambda: run_naive(base_stream, info, args.chunk), 1)
    base_rate = args.baseline_packets / tb
    mb_s = rate * size / 1e6
    print(
        f"TI parser, {size} B packets (xwr14xx, 256 bins, 4 virtual antennas), "
        f"{args.chunk} B reads, to RadarFrame, one core"
    )
    print(
        f"  PacketFramer     {rate:10.0f} packets/s  ({mb_s:.1f} MB/s; 921600 baud is "
        f"{92160 / size:.1f} packets/s)"
    )
    print(f"  naive byte scan  {base_rate:10.0f} packets/s")
    print(f"  ratio            {rate / base_rate:10.1f} x")
    ok = rate >= TARGET_RATE
    print(f"  target >= {TARGET_RATE:.0f} packets/s: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
