"""`dca1000-file:`: recordings of a DCA1000EVM (mmWave Studio's ``_Raw_N.bin`` files) as a source.

Every recording here is made from a known signal: a beat tone per RX at a known range bin from
the simulator's `if_signal`, put into wire order by `radar_driver.dca1000_signal.interleave` and split
into ``_Raw_0.bin``, ``_Raw_1.bin`` (, ...) at bytes that are not frame boundaries.
"""

import json

import numpy as np
import pytest

from avoid.cli import main
from radar_driver.dca1000_file import raw_files, read_layout, setup_to_cfg
from radar_driver.dca1000_signal import ClutterFilter, deinterleave, frame_from_adc, interleave
from radar_driver.sim.signal import Paths, if_signal
from radar_driver.source import (
    DEFAULT_RANGE_GATES,
    NOISE_KINDS,
    SourceError,
    SourceState,
    make_source,
)
from tests.faults.flight import SimulatedTime

BIN = 21  # the target's range bin
PERIOD_MS = 62.5  # exactly 62,500,000 ns and 0.0625 s: simulated sleeps are exact


def cfg_text(tx_masks=(1, 4), rx_mask=15, adc_fmt=1, samples=64, loops=16, gui=True, adc_cfg=True):
    tx_en = 0
    for m in tx_masks:
        tx_en |= m
    lines = [
        f"channelCfg {rx_mask} {tx_en} 0",
        f"profileCfg 0 77 7 6 60 0 0 30 1 {samples} 5000 0 0 30",
    ]
    lines += [f"chirpCfg {i} {i} 0 0 0 0 0 {m}" for i, m in enumerate(tx_masks)]
    lines.append(f"frameCfg 0 {len(tx_masks) - 1} {loops} 0 {PERIOD_MS} 1 0")
    if adc_cfg:
        lines.append(f"adcCfg 2 {adc_fmt}")
    if gui:
        lines.append("guiMonitor -1 1 1 0 0 0 1")
    return "\n".join(["% a test configuration", *lines, "sensorStart"]) + "\n"


def mmwave_json(
    tx_masks=(1, 4),
    rx_mask="0xF",
    adc_fmt=1,
    lanes="0x3",
    iq_swap=0,
    interleave_=1,
    samples=64,
    loops=16,
):
    return {
        "mmWaveDevices": [
            {
                "mmWaveDeviceId": 0,
                "rfConfig": {
                    "rlChanCfg_t": {
                        "rxChannelEn": rx_mask,
                        "txChannelEn": hex(sum(set(tx_masks))),
                        "cascading": 0,
                    },
                    "rlAdcOutCfg_t": {
                        "fmt": {"b2AdcBits": 2, "b8FullScaleReducFctr": 0, "b2AdcOutFmt": adc_fmt}
                    },
                    "rlProfiles": [
                        {
                            "rlProfileCfg_t": {
                                "profileId": 0,
                                "startFreqConst_GHz": 77.0,
                                "idleTimeConst_usec": 7.0,
                                "adcStartTimeConst_usec": 6.0,
                                "rampEndTime_usec": 60.0,
                                "txOutPowerBackoffCode": "0x0",
                                "txPhaseShifter": "0x0",
                                "freqSlopeConst_MHz_usec": 30.0,
                                "txStartTime_usec": 1.0,
                                "numAdcSamples": samples,
                                "digOutSampleRate": 5000,
                                "hpfCornerFreq1": 0,
                                "hpfCornerFreq2": 0,
                                "rxGain_dB": "0x1E",
                            }
                        }
                    ],
                    "rlChirps": [
                        {
                            "rlChirpCfg_t": {
                                "chirpStartIdx": i,
                                "chirpEndIdx": i,
                                "profileId": 0,
                                "startFreqVar_MHz": 0.0,
                                "freqSlopeVar_KHz_usec": 0.0,
                                "idleTimeVar_usec": 0.0,
                                "adcStartTimeVar_usec": 0.0,
                                "txEnable": hex(m),
                            }
                        }
                        for i, m in enumerate(tx_masks)
                    ],
                    "rlFrameCfg_t": {
                        "chirpStartIdx": 0,
                        "chirpEndIdx": len(tx_masks) - 1,
                        "numLoops": loops,
                        "numFrames": 0,
                        "framePeriodicity_msec": PERIOD_MS,
                        "triggerSelect": 1,
                        "frameTriggerDelay": 0.0,
                    },
                },
                "rawDataCaptureConfig": {
                    "rlDevDataFmtCfg_t": {"iqSwapSel": iq_swap, "chInterleave": interleave_},
                    "rlDevDataPathCfg_t": {
                        "intfSel": 1,
                        "transferFmtPkt0": "0x1",
                        "transferFmtPkt1": "0x0",
                    },
                    "rlDevLaneEnable_t": {"laneEn": lanes},
                },
            }
        ]
    }


def write_cfg(tmp_path, name="radar.cfg", **kw):
    path = tmp_path / name
    path.write_text(cfg_text(**kw))
    return path


def signal_words(layout, n_frames, bin_=BIN, seed=0, scale=1000.0):
    """ADC words of ``n_frames`` frames, one echo at ``bin_``, and the adc cubes [frames]."""
    c = layout.config
    rng = np.random.default_rng(seed)
    words, cubes = [], []
    for i in range(n_frames):
        adc = if_signal(
            c,
            Paths.direct([bin_ * c.range_resolution_m], [0.2], 1.0 + 0.1 * i),
            noise_std=0.01,
            rng=rng,
        )
        if not layout.complex:
            adc = adc.real.astype(np.complex64)
        w = interleave(adc, layout.device, layout.complex, layout.iq_swap, n_tx=c.n_tx, scale=scale)
        words.append(w)
        cubes.append(
            deinterleave(
                w,
                layout.device,
                layout.complex,
                layout.iq_swap,
                c.n_samples,
                c.n_chirps,
                c.n_rx,
                c.n_tx,
            )
        )
    return np.concatenate(words), cubes


def write_parts(tmp_path, raw: bytes, cuts, base="adc_data"):
    """``raw`` split at the byte offsets ``cuts`` into BASE_Raw_0.bin, BASE_Raw_1.bin, ..."""
    edges = [0, *cuts, len(raw)]
    paths = []
    for i, (a, b) in enumerate(zip(edges, edges[1:])):
        p = tmp_path / f"{base}_Raw_{i}.bin"
        p.write_bytes(raw[a:b])
        paths.append(p)
    return paths


def read_all(spec, clock=None, sleep=None):
    with make_source(spec, clock=clock, sleep=sleep) as src:
        frames = list(src)
        return src, frames


def peak(frame, complex_=True):
    profile = np.asarray(frame.profile)
    if not complex_:  # a real tone has its mirror at L - bin: look at the first half
        profile = profile[: profile.size // 2]
    return int(np.argmax(profile))


# -- layouts ------------------------------------------------------------------------------------
LAYOUTS = {
    "2-lane complex IIQQ": dict(opts={}, kw={}, complex_=True),
    "2-lane complex iq_swap": dict(opts={"iq_swap": True}, kw={}, complex_=True),
    "4-lane complex": dict(opts={"device": "xwr14xx"}, kw={}, complex_=True),
    "2-lane real": dict(opts={}, kw=dict(adc_fmt=0, tx_masks=(1,)), complex_=False),
    "4-lane real": dict(opts={"device": "xwr14xx"}, kw=dict(adc_fmt=0), complex_=False),
}


def layout_of(cfg, **opts):
    return read_layout({"cfg": str(cfg), **opts}, set(opts))


@pytest.mark.parametrize("name", LAYOUTS)
def test_each_layout_reads_back_every_frame_at_the_known_bin(tmp_path, name):
    case = LAYOUTS[name]
    cfg = write_cfg(tmp_path, **case["kw"])
    layout = layout_of(cfg, **case["opts"])
    assert (layout.device, layout.complex) == (
        case["opts"].get("device", "xwr16xx"),
        case["complex_"],
    )
    extra = "".join(f",{k}={int(v) if isinstance(v, bool) else v}" for k, v in case["opts"].items())
    spec = f"dca1000-file:{tmp_path}/adc_data_Raw_0.bin,cfg={cfg},speed=0{extra}"
    n = 7
    words, cubes = signal_words(layout, n)
    raw = words.tobytes()
    fb = layout.frame_bytes
    assert len(raw) == n * fb
    write_parts(tmp_path, raw, [3 * fb + 1001])  # an odd byte inside frame 3
    src, frames = read_all(spec)
    assert len(frames) == n == src.frames_total and src.exhausted
    assert [f.seq for f in frames] == list(range(n))
    assert [peak(f, case["complex_"]) for f in frames] == [BIN] * n
    # the same numbers as the live path's DSP on the in-memory frames
    for f, adc in zip(frames, cubes):
        ref = frame_from_adc(adc, layout.config)
        np.testing.assert_array_equal(f.bins, ref.bins)
    assert frames[0].bins.shape == (layout.config.n_virtual, 64)


def test_a_wrong_iq_order_mirrors_the_target(tmp_path):
    # Given a 2-lane recording made Q first
    cfg = write_cfg(tmp_path)
    spec = f"dca1000-file:{tmp_path}/adc_data,cfg={cfg},speed=0"
    layout = layout_of(cfg, iq_swap=True)
    words, _ = signal_words(layout, 2)
    write_parts(tmp_path, words.tobytes(), [12345])
    # Then read as Q first the echo is at its bin, read as I first at the mirror bin
    assert [peak(f) for f in read_all(spec + ",iq_swap=1")[1]] == [BIN, BIN]
    assert [peak(f) for f in read_all(spec)[1]] == [64 - BIN, 64 - BIN]


def test_frames_crossing_several_parts_equal_the_single_file(tmp_path):
    # Given one recording as one file, and split into 4 parts, one part shorter than a frame
    cfg = write_cfg(tmp_path)
    layout = layout_of(cfg)
    words, _ = signal_words(layout, 5, seed=3)
    raw = words.tobytes()
    fb = layout.frame_bytes
    (tmp_path / "whole.bin").write_bytes(raw)
    write_parts(tmp_path, raw, [fb - 1, fb + 7, 2 * fb + fb // 3], base="split")
    _, whole = read_all(f"dca1000-file:{tmp_path}/whole.bin,cfg={cfg},speed=0")
    src, split = read_all(f"dca1000-file:{tmp_path}/split.bin,cfg={cfg},speed=0")
    # Then the parts are found in order and give the same frames
    assert [p.name for p in src.paths] == [f"split_Raw_{i}.bin" for i in range(4)]
    assert len(split) == len(whole) == 5
    for a, b in zip(whole, split):
        np.testing.assert_array_equal(a.bins, b.bins)
        np.testing.assert_array_equal(a.profile, b.profile)


def test_the_base_name_and_part_0_name_the_same_series(tmp_path):
    for n in range(3):
        (tmp_path / f"rec_Raw_{n}.bin").write_bytes(b"\0\0")
    (tmp_path / "rec_Raw_x.bin").write_bytes(b"\0\0")  # not a part
    (tmp_path / "other_Raw_3.bin").write_bytes(b"\0\0")  # another recording
    want = [tmp_path / f"rec_Raw_{n}.bin" for n in range(3)]
    assert raw_files(tmp_path / "rec") == want
    assert raw_files(tmp_path / "rec.bin") == want
    assert raw_files(tmp_path / "rec_Raw_0.bin") == want


# -- refusals -----------------------------------------------------------------------------------
def test_a_mis_sized_recording_is_refused_with_the_remainder(tmp_path):
    cfg = write_cfg(tmp_path)
    layout = layout_of(cfg)
    words, _ = signal_words(layout, 3)
    write_parts(tmp_path, words.tobytes() + bytes(1000), [40_000])
    with pytest.raises(SourceError) as exc:
        make_source(f"dca1000-file:{tmp_path}/adc_data_Raw_0.bin,cfg={cfg}").open()
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("dca1000-file: ")
    assert "99,304 B" in msg and "32,768-byte frames" in msg
    assert "3 frames and 1,000 B left over" in msg
    assert "3 frames = 98,304 B, 4 frames = 131,072 B" in msg


def test_the_refusal_names_a_geometry_that_fits(tmp_path):
    # Given a real-only recording (16 KiB frames) read with a complex cfg (32 KiB frames)
    cfg = write_cfg(tmp_path)
    (tmp_path / "adc_data.bin").write_bytes(bytes(3 * 16384))
    with pytest.raises(
        SourceError,
        match=r"a geometry of 64 samples x 16 chirps x 2 TX x 4 RX "
        r"real int16 \(3 frames\)",
    ):
        make_source(f"dca1000-file:{tmp_path}/adc_data.bin,cfg={cfg}").open()


@pytest.mark.parametrize(
    "files, path, match",
    [
        ([], "none.bin", r"none.bin: no such file, nor none_Raw_0.bin beside it"),
        ([], "none_Raw_0.bin", r"none_Raw_0.bin: no such file"),
        (["e_Raw_0.bin:0"], "e.bin", r"e_Raw_0.bin is empty"),
        (
            ["h_Raw_0.bin:8", "h_Raw_2.bin:8"],
            "h_Raw_0.bin",
            r"h_Raw_1.bin is missing: the recording has _Raw_0, _Raw_2",
        ),
        (["p_Raw_0.bin:8", "p_Raw_1.bin:8"], "p_Raw_1.bin", r"part 1 of a split recording"),
        (["empty.bin:0"], "empty.bin", r"empty.bin is empty"),
    ],
)
def test_bad_files_are_refused_in_one_line(tmp_path, files, path, match):
    cfg = write_cfg(tmp_path)
    for item in files:
        name, size = item.split(":")
        (tmp_path / name).write_bytes(bytes(int(size)))
    with pytest.raises(SourceError, match=match) as exc:
        make_source(f"dca1000-file:{tmp_path}/{path},cfg={cfg}").open()
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "opts, match",
    [
        ("", r"give cfg=FILE.cfg \(mmWave SDK\) or setup=FILE.json"),
        (",cfg=CFG,setup=CFG", r"not both"),
        (",cfg=CFG,foo=1", r"unknown option 'foo'; known: cfg, setup"),
        (",cfg=CFG,speed=-1", r"speed=-1.0 must be >= 0"),
        (",cfg=CFG,device=xwr99xx", r"unknown device 'xwr99xx'"),
        (",cfg=CFG,clutter_tau_s=-1", r"clutter_tau_s=-1.0 must be >= 0"),
        (",cfg=CFG,complex=0", r"complex=0 contradicts cfg .*adcCfg"),
        (",cfg=NOCFG", r"none.cfg: cannot read the configuration"),
    ],
)
def test_bad_options_are_refused_in_one_line(tmp_path, opts, match):
    cfg = write_cfg(tmp_path)
    (tmp_path / "adc_data.bin").write_bytes(bytes(32768))
    opts = opts.replace("NOCFG", str(tmp_path / "none.cfg")).replace("CFG", str(cfg))
    with pytest.raises(SourceError, match=match) as exc:
        make_source(f"dca1000-file:{tmp_path}/adc_data.bin{opts}").open()
    assert "\n" not in str(exc.value) and str(exc.value).startswith("dca1000-file: ")


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(tx_masks=(1, 2, 4)), r"1 elevation TX besides 2 azimuth TX"),
        (dict(tx_masks=(1, 1)), r"2 chirps per loop on 1 TX"),
        (dict(gui=False, adc_cfg=False), None),  # neither is needed: accepted
    ],
)
def test_chirp_plans(tmp_path, kw, match):
    cfg = write_cfg(tmp_path, **kw)
    if match is None:
        assert read_layout({"cfg": str(cfg)}).config.n_tx == 2
        return
    with pytest.raises(SourceError, match=match):
        read_layout({"cfg": str(cfg)})


# -- mmWave Studio's JSON -----------------------------------------------------------------------
def test_a_json_setup_and_a_cfg_give_the_same_frames(tmp_path):
    cfg = write_cfg(tmp_path)
    (tmp_path / "cap.mmwave.json").write_text(json.dumps(mmwave_json()))
    # the .setup.json as mmWave Studio writes it, with paths of the Windows machine
    (tmp_path / "cap.setup.json").write_text(
        json.dumps(
            {
                "configUsed": "C:\\ti\\mmwave_studio\\PostProc\\cap.mmwave.json",
                "mmWaveDevice": "awr1843",
                "captureHardware": "DCA1000",
                "DCA1000Config": {"dataLoggingMode": "raw"},
                "capturedFiles": {
                    "fileBasePath": "C:\\ti\\mmwave_studio\\PostProc",
                    "files": [{"rawFileName": "adc_data_Raw_0.bin"}],
                },
            }
        )
    )
    layout = layout_of(cfg)
    words, _ = signal_words(layout, 4)
    write_parts(tmp_path, words.tobytes(), [50_001])
    base = f"dca1000-file:{tmp_path}/adc_data_Raw_0.bin,speed=0"
    _, by_cfg = read_all(f"{base},cfg={cfg}")
    for setup in ("cap.mmwave.json", "cap.setup.json"):
        src, by_json = read_all(f"{base},setup={tmp_path / setup}")
        assert src.layout.config == layout.config and src.frame_period_s == 0.0625
        assert len(by_json) == len(by_cfg) == 4
        for a, b in zip(by_cfg, by_json):
            assert (
                a.config == b.config
                and a.t_sample_ns - by_cfg[0].t_sample_ns == b.t_sample_ns - by_json[0].t_sample_ns
            )
            np.testing.assert_array_equal(a.bins, b.bins)


def test_the_json_says_lanes_and_iq_order(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps(mmwave_json(lanes="0xF", interleave_=0, iq_swap=1)))
    layout = read_layout({"setup": str(tmp_path / "a.json")})
    assert (layout.device, layout.iq_swap, layout.complex) == ("xwr14xx", True, True)
    # an option that contradicts it is refused
    with pytest.raises(SourceError, match=r"iq_swap=0 contradicts setup .*iqSwapSel"):
        read_layout({"setup": str(tmp_path / "a.json"), "iq_swap": False}, {"iq_swap"})
    with pytest.raises(SourceError, match=r"4 LVDS lanes \(laneEn 0xF\), xwr16xx has 2"):
        read_layout({"setup": str(tmp_path / "a.json"), "device": "xwr16xx"}, {"device"})


def drop(doc, dotted):
    keys = dotted.split(".")
    obj = doc["mmWaveDevices"][0]
    for k in keys[:-1]:
        obj = obj[k][0] if isinstance(obj[k], list) else obj[k]
    del obj[keys[-1]]
    return doc


@pytest.mark.parametrize(
    "doc, match",
    [
        (
            drop(mmwave_json(), "rfConfig.rlFrameCfg_t.framePeriodicity_msec"),
            r"lacks mmWaveDevices\[0\]\.rfConfig\.rlFrameCfg_t\.framePeriodicity_msec",
        ),
        (
            drop(mmwave_json(), "rfConfig.rlProfiles.rlProfileCfg_t.digOutSampleRate"),
            r"lacks mmWaveDevices\[0\]\.rfConfig\.rlProfiles\[0\]\.rlProfileCfg_t\.digOutSampleRate",
        ),
        (
            drop(mmwave_json(), "rfConfig.rlAdcOutCfg_t"),
            r"lacks mmWaveDevices\[0\]\.rfConfig\.rlAdcOutCfg_t\.fmt\.b2AdcBits",
        ),
        ({"something": 1}, r"neither mmWaveDevices \(an .mmwave.json\) nor configUsed"),
        (mmwave_json(interleave_=0), r"chInterleave=0 on 2 LVDS lanes"),
        ({"configUsed": "D:\\gone.mmwave.json"}, r"configUsed .* is not a file"),
    ],
)
def test_json_faults_name_the_field(tmp_path, doc, match):
    (tmp_path / "a.json").write_text(json.dumps(doc))
    with pytest.raises(SourceError, match=match) as exc:
        setup_to_cfg(tmp_path / "a.json")
    assert "\n" not in str(exc.value)


def test_not_json_is_refused(tmp_path):
    (tmp_path / "a.json").write_text("{ not json")
    with pytest.raises(SourceError, match=r"a.json: not JSON"):
        setup_to_cfg(tmp_path / "a.json")


# -- stamps and pacing --------------------------------------------------------------------------
def paced(tmp_path, opts, n=5):
    cfg = write_cfg(tmp_path)
    layout = layout_of(cfg)
    words, _ = signal_words(layout, n)
    write_parts(tmp_path, words.tobytes(), [7])
    clock = SimulatedTime()
    sleeps = []

    def sleep(s):
        sleeps.append(s)
        clock.sleep(s)

    src = make_source(
        f"dca1000-file:{tmp_path}/adc_data.bin,cfg={cfg}{opts}", clock=clock.now_ns, sleep=sleep
    )
    return src, clock, sleeps


def test_speed_0_never_waits_and_stamps_on_the_frame_period(tmp_path):
    src, clock, sleeps = paced(tmp_path, ",speed=0")
    with src:
        frames = list(src)
    assert sleeps == [] and len(frames) == 5
    assert [f.t_sample_ns - clock.start_ns for f in frames] == [k * 62_500_000 for k in range(5)]
    assert [f.seq for f in frames] == list(range(5))


def test_speed_1_sleeps_exactly_the_frame_period(tmp_path):
    src, clock, sleeps = paced(tmp_path, "")
    with src:
        frames, at = [], []
        for f in src:
            frames.append(f)
            at.append(clock.now_ns())
    assert sleeps == [0.0625] * 4
    assert (
        at == [f.t_sample_ns for f in frames] == [clock.start_ns + k * 62_500_000 for k in range(5)]
    )
    assert [f.t_publish_ns for f in frames] == at


def test_pacing_starts_at_the_first_read_and_stamps_at_open(tmp_path):
    # Given a source opened 1 s before its first read
    src, clock, sleeps = paced(tmp_path, "")
    with src:
        clock.sleep(1.0)
        sleeps.clear()
        frames = list(src)
    # Then the frames still come one period apart (no burst of overdue ones)
    assert sleeps == [0.0625] * 4
    # stamped from the clock at open
    assert [f.t_sample_ns for f in frames] == [clock.start_ns + k * 62_500_000 for k in range(5)]
    assert [f.t_publish_ns - f.t_sample_ns for f in frames] == [1_000_000_000] * 5


def test_speed_2_sleeps_half_the_period_and_keeps_the_recorded_stamps(tmp_path):
    src, clock, sleeps = paced(tmp_path, ",speed=2")
    with src:
        frames = list(src)
    assert sleeps == [0.03125] * 4
    assert np.all(np.diff([f.t_sample_ns for f in frames]) == 62_500_000)


def test_a_timeout_shorter_than_the_wait_returns_none_then_the_frame(tmp_path):
    src, clock, sleeps = paced(tmp_path, "", n=2)
    with src:
        assert src.read_frame(0.1).seq == 0
        assert src.read_frame(0.05) is None and src.status.state is SourceState.NO_DATA
        assert sleeps == [0.05]
        f = src.read_frame(0.05)
        assert f.seq == 1 and f.t_sample_ns == clock.now_ns() == clock.start_ns + 62_500_000
        assert src.exhausted and src.read_frame(0.05) is None
        assert src.status.frames == 2


def test_the_clutter_filter_is_the_live_one(tmp_path):
    # Given the same frame twice and a clutter time constant
    cfg = write_cfg(tmp_path)
    layout = layout_of(cfg)
    words, _ = signal_words(layout, 1)
    (tmp_path / "rec.bin").write_bytes(words.tobytes() * 2)
    _, plain = read_all(f"dca1000-file:{tmp_path}/rec.bin,cfg={cfg},speed=0")
    _, filtered = read_all(f"dca1000-file:{tmp_path}/rec.bin,cfg={cfg},speed=0,clutter_tau_s=0.5")
    # Then the first passes and the second is what ClutterFilter makes of it
    filt = ClutterFilter(0.5, 0.0625)
    np.testing.assert_array_equal(filtered[0].bins, plain[0].bins)
    np.testing.assert_allclose(
        filtered[1].bins, (1 - filt.alpha) * plain[1].bins, rtol=1e-5, atol=1e-3
    )


def test_the_kind_is_registered_like_the_live_dca1000():
    assert DEFAULT_RANGE_GATES["dca1000-file"].near_bins == 4
    assert DEFAULT_RANGE_GATES["dca1000-file"].far_bins == 0
    assert NOISE_KINDS["dca1000-file"] == "exponential"


# -- avoid probe --------------------------------------------------------------------------------
def test_probe_prints_the_frames(tmp_path, capsys):
    cfg = write_cfg(tmp_path)
    layout = layout_of(cfg)
    words, _ = signal_words(layout, 4)
    write_parts(tmp_path, words.tobytes(), [33_333])
    assert (
        main(
            [
                "probe",
                f"dca1000-file:{tmp_path}/adc_data_Raw_0.bin,cfg={cfg},speed=0",
                "--frames",
                "3",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "frame rate  16.00 Hz on the radar's clock over 3 frames" in out
    assert f"strongest   bin {BIN} " in out and "antennas    4 RX x 2 TX" in out
    assert "range gates near 4 bins" in out


def test_probe_on_a_bad_spec_says_one_line_and_exits_2(tmp_path, capsys):
    assert main(["probe", f"dca1000-file:{tmp_path}/none.bin"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dca1000-file:" in err
