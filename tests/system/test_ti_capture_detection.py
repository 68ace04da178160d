"""A TI out-of-box demo capture through the parser and the service's default detector: no
phantom at the end of range, few false alarms in noise-only bins, every strong echo found."""

import numpy as np

from avoid.frames import RadarConfig
from radar_driver import ti_format, ti_signal
from radar_driver.source import make_source
from service.config import load_config
from service.runner import make_detector

DEVICE = "xwr16xx"
ECHOES = {40: 30.0, 90: 10.0, 130: 5.0}  # bin: amplitude over the noise floor (+30, +20, +14 dB)
NOISE = slice(160, 240)  # bins that hold only noise (the gates cut 240-255)
N_FRAMES = 100


def ti_like_profile(rng, n_bins=256, n_virtual=8):
    """What TI's demo shows: noise averaged in log2 over the virtual antennas, a coupling peak
    in the first bins, three echoes (Hann main lobes), and the rise over the last 16 bins."""
    noise = np.exp(np.log(rng.rayleigh(1.0, (n_virtual, n_bins))).mean(axis=0))
    p = noise.copy()
    p[:3] += [200.0, 600.0, 200.0]
    for b, a in ECHOES.items():
        p[b - 1 : b + 2] += a * np.array([0.5, 1.0, 0.5])
    p[-16:] *= np.geomspace(1.0, 30.0, 16)
    return p


def write_capture(tmp_path, rng):
    cfg = RadarConfig(n_samples=256, n_chirps=32, n_rx=4, n_tx=2)
    lines = ti_format.make_cfg(cfg, DEVICE, frame_period_ms=100.0)
    info = ti_format.parse_cfg(lines, device=DEVICE)
    sdk = ti_format.DEVICES[DEVICE].default_sdk
    packets = [
        ti_format.encode_packet(
            DEVICE,
            k,
            profile_raw=ti_signal.profile_from_linear(ti_like_profile(rng), info, DEVICE, sdk),
            sdk3=True,
        )
        for k in range(N_FRAMES)
    ]
    (tmp_path / "radar.cfg").write_text("\n".join(lines) + "\n")
    (tmp_path / "capture.bin").write_bytes(b"".join(packets))
    return tmp_path / "capture.bin", tmp_path / "radar.cfg"


def test_default_detector_on_a_ti_capture(tmp_path, rng):
    cap, cfg_file = write_capture(tmp_path, rng)
    # speed=0: the capture's frames as fast as they parse, not paced at its 100 ms period
    source = f"ti-capture:{cap},device={DEVICE},cfg={cfg_file},chunk=512,speed=0"
    cfg = load_config(None, {}, [f"radar.source={source}"])
    detector = make_detector(cfg)  # the default spec, its threshold for TI's noise, TI's gates
    with make_source(source) as src:
        frames = list(src)
    assert len(frames) == N_FRAMES
    found = {b: 0 for b in ECHOES}
    noise_hits = gated_hits = 0
    for frame in frames:
        bins = {d.bin for d in detector.update(frame, 0).detections}
        gated_hits += sum(b < 4 or b >= 240 for b in bins)
        noise_hits += sum(NOISE.start <= b < NOISE.stop for b in bins)
        for b in ECHOES:
            found[b] += any(abs(d - b) <= 1 for d in bins)
    # Then nothing in the gates: no coupling peak, no end-of-range phantom
    assert gated_hits == 0
    # at most 0.5 false alarms a frame in the 80 noise-only bins (calibrated for 1e-3 a bin:
    # 0.08 expected; Poisson over 100 frames, 0.5 a frame is far outside chance)
    assert noise_hits / N_FRAMES <= 0.5
    # and every echo, down to +14 dB, in at least 95 % of the frames
    assert all(n >= 0.95 * N_FRAMES for n in found.values()), found
