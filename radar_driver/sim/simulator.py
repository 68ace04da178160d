"""Scene -> propagation paths -> RadarFrame, with ground-truth labels per frame.

Echo amplitude of a path (the xi of eq. 2)::

    xi = sqrt(rcs) / (R_out * R_back) * 10^(-loss_db * n_reflections / 20)
         * sqrt(G(dep) G(arr))

with R_out, R_back the unfolded lengths of the outbound and return legs (R^2 for the direct
path: the R^-4 power law; bistatic paths use the monostatic RCS), and G a Gaussian power
pattern of the antenna with half-power beamwidths ``hpbw_az_rad`` and ``hpbw_el_rad``, zero
behind the radar. Paths beyond 0.98 of the unambiguous range, and paths more than 30 dB under
the noise per chirp, are dropped.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from avoid.errors import InputError
from avoid.frames import RadarConfig, RadarFrame
from avoid.multipath.images import specular_paths
from radar_driver.sim.scenes import RadarPose, Scene, make_scene
from radar_driver.sim.signal import (
    PROFILE_MODES,
    Paths,
    expected_profile_snr_db,
    frame_outputs,
    hann,
    noise_std_for_snr,
    range_cube,
)

LABEL_MODES = ("echo", "peak", "observed")

__all__ = [
    "Truth",
    "Simulator",
    "scene_paths",
    "radar_frame_dirs",
    "observed_peaks",
    "labeller_rng",
]


@dataclass(frozen=True)
class Truth:
    """Ground truth of one frame.

    Attributes
    ----------
    seq, t_sample_ns : int
        As the frame's.
    labels : int[K]
        Unique sorted bin indexes to score against: ``direct_labels``, plus
        ``multipath_labels`` when the simulator labels multipath.
    direct_labels, multipath_labels : int[.]
        Bins of target echoes (direct paths / wall images) whose expected profile SNR is at
        least ``label_snr_db``.
    path_bin, path_snr_db, path_n_reflections, path_scatterer, path_target : arrays [P]
        Every simulated path: nearest bin, expected profile SNR, reflections, scatterer
        index, whether its scatterer is a target.
    path_azimuth_rad : float[P]
        Arrival azimuth in the radar frame.
    radar_pose : RadarPose
    """

    seq: int
    t_sample_ns: int
    labels: np.ndarray
    direct_labels: np.ndarray
    multipath_labels: np.ndarray
    path_bin: np.ndarray
    path_snr_db: np.ndarray
    path_n_reflections: np.ndarray
    path_scatterer: np.ndarray
    path_target: np.ndarray
    path_azimuth_rad: np.ndarray
    radar_pose: RadarPose


def radar_frame_dirs(dirs_world: np.ndarray, yaw_rad: float, pitch_rad: float):
    """Azimuth and elevation [rad] in the radar frame of world unit vectors float[N, 3].

    The radar frame is the world rotated by ``yaw_rad`` about z (down) and then pitched by
    ``pitch_rad`` (nose up positive). Azimuth is positive to the right, elevation positive up.
    """
    d = np.asarray(dirs_world, dtype=float)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    x1 = cy * d[:, 0] + sy * d[:, 1]
    y1 = -sy * d[:, 0] + cy * d[:, 1]
    z1 = d[:, 2]
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    x2 = cp * x1 - sp * z1
    z2 = sp * x1 + cp * z1
    return np.arctan2(y1, x2), np.arctan2(-z2, np.hypot(x2, y1))


def _gain(az, el, hpbw_az, hpbw_el):
    """One-way Gaussian power pattern, 1/2 at +-hpbw/2; zero behind the radar."""
    g = 2.0 ** (-((az / (hpbw_az / 2)) ** 2) - (el / (hpbw_el / 2)) ** 2)
    return np.where(np.abs(az) < np.pi / 2, g, 0.0)


def scene_paths(
    scene: Scene,
    t_s: float,
    config: RadarConfig,
    max_order: int = 2,
    reflection_loss_db: float = 3.0,
    hpbw_az_rad: float = np.radians(120.0),
    hpbw_el_rad: float = np.radians(30.0),
):
    """Propagation paths of ``scene`` at time ``t_s`` for the radar ``config``.

    Returns
    -------
    paths : Paths
        Radar-frame angles, amplitudes as in the module docstring.
    info : dict of arrays [P]
        ``n_reflections``, ``scatterer``, ``target`` (bool), ``elevation_rad`` (arrival).
    """
    pose = scene.radar_pose(t_s)
    sc = scene.scatterers(t_s)
    m = config.mount
    yaw = pose.yaw_rad + m.yaw_rad
    pitch = pose.pitch_rad + m.pitch_rad
    cy, sy = np.cos(pose.yaw_rad), np.sin(pose.yaw_rad)
    off = np.asarray(m.position_m, dtype=float)
    radar = np.asarray(pose.position_m, dtype=float) + np.array(
        [cy * off[0] - sy * off[1], sy * off[0] + cy * off[1], off[2]]
    )
    v_radar = np.asarray(pose.velocity_m_s, dtype=float)
    sets = []
    mp = np.nonzero(sc.multipath)[0]
    dp = np.nonzero(~sc.multipath)[0]
    if mp.size:
        sets.append(
            (
                mp,
                specular_paths(
                    radar, sc.position_m[mp], scene.walls, max_order, scene.check_occlusion
                ),
            )
        )
    if dp.size:
        sets.append((dp, specular_paths(radar, sc.position_m[dp], [], 0)))
    cols = {k: [] for k in ("len", "amp", "rate", "daz", "aaz", "ael", "nref", "scat")}
    for idx, ps in sets:
        s = idx[ps.scatterer]
        daz, delv = radar_frame_dirs(ps.departure_dir, yaw, pitch)
        aaz, aelv = radar_frame_dirs(ps.arrival_dir, yaw, pitch)
        g = np.sqrt(
            _gain(daz, delv, hpbw_az_rad, hpbw_el_rad) * _gain(aaz, aelv, hpbw_az_rad, hpbw_el_rad)
        )
        amp = (
            np.sqrt(sc.rcs_m2[s])
            / (ps.out_length_m * ps.back_length_m)
            * 10.0 ** (-reflection_loss_db * ps.n_reflections / 20.0)
            * g
        )
        v_t = sc.velocity_m_s[s]
        rate = (
            np.sum((ps.out_target_dir + ps.back_target_dir) * v_t, axis=1)
            - (ps.departure_dir + ps.arrival_dir) @ v_radar
        )
        for k, v in zip(cols, (ps.length_m, amp, rate, daz, aaz, aelv, ps.n_reflections, s)):
            cols[k].append(v)
    cat = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in cols.items()}
    scat = cat["scat"].astype(np.int64)
    paths = Paths(cat["len"], cat["amp"].astype(complex), cat["rate"], cat["daz"], cat["aaz"])
    info = dict(
        n_reflections=cat["nref"].astype(np.int64),
        scatterer=scat,
        target=sc.target[scat] if scat.size else np.zeros(0, bool),
        elevation_rad=cat["ael"],
    )
    return paths, info


def labeller_rng(seed: int, seq: int) -> np.random.Generator:
    """The stream of the ``observed`` labeller's judgement noise for frame ``seq``: apart
    from the receiver noise, so the labels of one profile do not depend on the frames before
    it or on the labeller's settings."""
    return np.random.default_rng([int(seed), 0x1AB, int(seq)])


def observed_peaks(
    profile: np.ndarray,
    prominence_db: float,
    level_db: float,
    jitter_db: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The peaks a reader of the plotted profile marks (the ``observed`` label mode).

    The paper's labeller looked at each profile normalised to [0, 1] and marked "each
    significant peak" (sec. V-A), whatever made it. Modelled as two judgements, both in dB of
    the profile normalised to its maximum:

    - tall enough to matter on the plot: level >= ``level_db`` (e.g. -20 dB = 0.1 of full
      scale);
    - a peak of its own, not a ripple on a stronger echo's flank: topographic prominence
      (`scipy.signal.find_peaks`) >= ``prominence_db``;

    each judged with an error: a person does not apply a threshold to a tenth of a dB. Both
    thresholds get an independent Gaussian offset of std ``jitter_db`` per peak (0 = a hard
    rule), so a peak just under a threshold is sometimes marked and one just over it
    sometimes skipped.

    Parameters
    ----------
    profile : float[L]
        A measured (noisy) linear-magnitude range profile; its scale does not matter.
    prominence_db, level_db, jitter_db : float
    rng : numpy.random.Generator, optional
        Source of the judgement noise; required when ``jitter_db > 0``
        (:func:`labeller_rng`).

    Returns
    -------
    int64[K]
        Sorted bin indexes.
    """
    from scipy.signal import find_peaks  # peak/observed labels only: ~0.5 s import

    x = np.asarray(profile, dtype=float)
    db = 20.0 * np.log10(np.maximum(x / max(float(x.max()), 1e-30), 1e-30))
    peaks, props = find_peaks(db, prominence=0.0)
    prom = props["prominences"]
    if jitter_db > 0:
        if rng is None:
            raise InputError("observed_peaks: jitter_db > 0 needs an rng")
        e = rng.normal(0.0, float(jitter_db), (2, peaks.size))
    else:
        e = np.zeros((2, peaks.size))
    keep = (db[peaks] >= float(level_db) + e[0]) & (prom >= float(prominence_db) + e[1])
    return peaks[keep].astype(np.int64)


def _select(paths: Paths, info: dict, keep: np.ndarray):
    p = Paths(*(np.asarray(getattr(paths, f))[keep] for f in Paths.__dataclass_fields__))
    return p, {k: v[keep] for k, v in info.items()}


class Simulator:
    """Frames and ground truth of a scene, one :class:`~avoid.frames.RadarFrame` per period.

    Parameters
    ----------
    scene : Scene or str
        A built scene, or a scene name (built with ``seed`` and ``difficulty``).
    seed : int
        Seeds the scene (when given by name) and the receiver noise.
    config : RadarConfig, optional
        Defaults to the scene's radar (``Scene.config``), else ``RadarConfig()`` (Table I),
        with ``n_tx``.
    n_tx : int, optional
        TX antennas when ``config`` is not given (default 1).
    snr_db : float, optional
        Reference SNR (post-range-FFT, per chirp and antenna, 1 m^2 at 1 m; see
        :mod:`radar_driver.sim.signal`); default the scene's.
    label_snr_db : float, optional
        Label echoes whose expected profile SNR is >= this [dB]; default the scene's (6 dB).
    label_multipath : bool
        Also label target wall images.
    label_mode : {"echo", "peak"}
        ``echo`` (default): every target echo whose expected SNR is at least
        ``label_snr_db``. ``peak``: the simulated counterpart of the paper's visual labelling
        of "each significant peak" (sec. V-A): a local maximum of the noise-free profile
        with SNR >= ``label_snr_db`` and a prominence >= ``label_prominence_db`` (in dB of
        the noise-free profile) is labelled when a target echo (direct, or a wall image when
        ``label_multipath``) above ``label_snr_db`` lies within one bin of it. An echo hidden
        in a stronger echo's main lobe, or a ripple on its shoulder, is then not a label.
        ``observed``: the paper's labeller as it worked, on the *measured* profile and blind
        to what made a peak (sec. V-A: the labeller cannot tell a clutter peak from an
        obstacle): every local maximum of the noisy profile whose prominence is at least
        ``label_prominence_db`` and whose level is at least ``label_level_db`` re the
        profile's maximum, each judged with a Gaussian error of std ``label_jitter_db``
        (:func:`observed_peaks`). Target flags,
        ``label_snr_db`` and ``label_multipath`` play no part. Default: the scene's
        (``echo`` for every scene but ``dense-aisle``).
    label_prominence_db : float, optional
        Prominence a peak needs in the ``peak`` and ``observed`` modes; default the scene's
        (3 dB).
    label_level_db : float, optional
        Level re the profile's maximum a peak needs in ``observed`` mode [dB]; default the
        scene's.
    label_jitter_db : float, optional
        Std of the labeller's judgement error on both thresholds in ``observed`` mode [dB];
        default the scene's.
    profile_mode, zero_doppler_removal : optional
        Profile processing (:func:`radar_driver.sim.signal.frame_outputs`); scene defaults.
    frame_period_s : float
        Frame period (default the scene's, else 1/30 s); frame ``seq`` is sampled at
        ``t0_ns + seq * period``.
    max_order, reflection_loss_db : int, float
        Multipath order (0..2, default 2) and loss per wall reflection (default 3 dB).
    difficulty : float, optional
        Clutter and obstacle density of a scene given by name (see
        :func:`radar_driver.sim.scenes.make_scene`; default 1, the calibrated scene). Not
        allowed with a built scene.
    """

    def __init__(
        self,
        scene: Scene | str,
        seed: int = 0,
        config: RadarConfig | None = None,
        n_tx: int | None = None,
        snr_db: float | None = None,
        label_snr_db: float | None = None,
        label_multipath: bool = False,
        label_mode: str | None = None,
        label_prominence_db: float | None = None,
        label_level_db: float | None = None,
        label_jitter_db: float | None = None,
        profile_mode: str | None = None,
        zero_doppler_removal: bool | None = None,
        frame_period_s: float | None = None,
        max_order: int = 2,
        reflection_loss_db: float = 3.0,
        t0_ns: int = 0,
        difficulty: float | None = None,
    ):
        if isinstance(scene, str):
            self.scene = make_scene(
                scene, seed, **({} if difficulty is None else {"difficulty": difficulty})
            )
        elif difficulty is not None:
            raise InputError(
                "difficulty applies to a scene given by name; build the scene "
                "with make_scene(name, seed, difficulty=...) instead"
            )
        else:
            self.scene = scene
        if config is None and self.scene.config is not None:
            config = self.scene.config
        if config is None:
            if n_tx is not None and int(n_tx) < 1:
                raise InputError(f"n_tx must be >= 1, got {n_tx}")
            config = RadarConfig(n_tx=int(n_tx or 1))
        elif n_tx is not None:
            config = replace(config, n_tx=int(n_tx))
        self.config = config
        self.snr_db = float(self.scene.snr_db if snr_db is None else snr_db)
        self.label_snr_db = float(self.scene.label_snr_db if label_snr_db is None else label_snr_db)
        self.label_multipath = bool(label_multipath)
        label_mode = self.scene.label_mode if label_mode is None else label_mode
        if label_mode not in LABEL_MODES:
            raise InputError(f"unknown label_mode {label_mode!r}; known: {', '.join(LABEL_MODES)}")
        self.label_mode = label_mode
        self.label_prominence_db = float(
            self.scene.label_prominence_db if label_prominence_db is None else label_prominence_db
        )
        self.label_level_db = float(
            self.scene.label_level_db if label_level_db is None else label_level_db
        )
        self.label_jitter_db = float(
            self.scene.label_jitter_db if label_jitter_db is None else label_jitter_db
        )
        if not (np.isfinite(self.label_jitter_db) and self.label_jitter_db >= 0):
            raise InputError(f"label_jitter_db must be >= 0, got {label_jitter_db}")
        self._seed = int(seed)
        self.profile_mode = profile_mode or self.scene.profile_mode
        if self.profile_mode not in PROFILE_MODES:
            raise InputError(
                f"unknown profile_mode {self.profile_mode!r}; known: {', '.join(PROFILE_MODES)}"
            )
        self.zero_doppler_removal = bool(
            self.scene.zero_doppler_removal
            if zero_doppler_removal is None
            else zero_doppler_removal
        )
        if self.profile_mode == "zero-doppler":
            self.zero_doppler_removal = False
        if frame_period_s is None:
            frame_period_s = self.scene.frame_period_s or 1.0 / 30.0
        if not frame_period_s > 0:
            raise InputError(f"frame_period_s must be > 0, got {frame_period_s}")
        self.frame_period_s = float(frame_period_s)
        self.max_order = int(max_order)
        self.reflection_loss_db = float(reflection_loss_db)
        self.t0_ns = int(t0_ns)
        self.noise_std = noise_std_for_snr(config, self.snr_db)
        self._rng = np.random.default_rng([int(seed), 0x5EED])

    def paths(self, t_s: float):
        """Pruned paths and their info at time ``t_s`` (see :func:`scene_paths`)."""
        beam = {}
        if self.scene.hpbw_az_deg is not None:  # the scene's radar has its own beam
            beam["hpbw_az_rad"] = np.radians(float(self.scene.hpbw_az_deg))
        paths, info = scene_paths(
            self.scene, t_s, self.config, self.max_order, self.reflection_loss_db, **beam
        )
        per_chirp_snr = np.abs(paths.amplitude) ** 2 * 10 ** (self.snr_db / 10)
        keep = (np.asarray(paths.length_m) / 2 < 0.98 * self.config.max_range_m) & (
            per_chirp_snr > 1e-3
        )
        return _select(paths, info, keep)

    def target_positions(self, seq: int) -> list[tuple[float, float]]:
        """Floor-plan (x, y) [m] of each moving target object at frame ``seq``: the first
        scatterer of every object with ``target`` set and a nonzero velocity (a person's
        torso), by object id. The truth of `avoid locate` (meta.json ``targets``)."""
        t_s = int(round(seq * self.frame_period_s * 1e9)) * 1e-9
        scat = self.scene.scatterers(t_s)
        moving = scat.target & (np.linalg.norm(scat.velocity_m_s, axis=1) > 0)
        out = []
        for obj in sorted(set(scat.object_id[moving].tolist())):
            i = int(np.flatnonzero(moving & (scat.object_id == obj))[0])
            out.append((float(scat.position_m[i, 0]), float(scat.position_m[i, 1])))
        return out

    def frame(self, seq: int) -> tuple[RadarFrame, Truth]:
        """Simulate frame ``seq`` (noise drawn from the simulator's stream)."""
        t_ns = self.t0_ns + int(round(seq * self.frame_period_s * 1e9))
        t_s = (t_ns - self.t0_ns) * 1e-9
        paths, info = self.paths(t_s)
        if self.label_mode == "peak":
            clean = range_cube(self.config, paths)
            cube = clean + range_cube(self.config, Paths.direct([]), self.noise_std, self._rng)
        else:
            cube = range_cube(self.config, paths, self.noise_std, self._rng)
        profile, bins = frame_outputs(cube, self.profile_mode, self.zero_doppler_removal)
        k, snr = expected_profile_snr_db(
            self.config, paths, self.noise_std, self.profile_mode, self.zero_doppler_removal
        )
        good = info["target"] & (snr >= self.label_snr_db)
        direct = np.unique(k[good & (info["n_reflections"] == 0)])
        multi = np.unique(k[good & (info["n_reflections"] > 0)])
        labels = np.union1d(direct, multi) if self.label_multipath else direct
        if self.label_mode == "peak":
            clean_profile, _ = frame_outputs(clean, self.profile_mode, self.zero_doppler_removal)
            labels = self._significant_peaks(clean_profile, labels)
        elif self.label_mode == "observed":
            labels = observed_peaks(
                profile,
                self.label_prominence_db,
                self.label_level_db,
                self.label_jitter_db,
                labeller_rng(self._seed, seq),
            )
        frame = RadarFrame(self.config.radar_id, int(seq), t_ns, t_ns, profile, self.config, bins)
        truth = Truth(
            int(seq),
            t_ns,
            labels.astype(np.int64),
            direct.astype(np.int64),
            multi.astype(np.int64),
            k,
            snr,
            info["n_reflections"],
            info["scatterer"],
            info["target"],
            np.asarray(paths.arrival_az_rad),
            self.scene.radar_pose(t_s),
        )
        return frame, truth

    def _significant_peaks(self, clean_profile: np.ndarray, echo_bins: np.ndarray) -> np.ndarray:
        """Peaks of the noise-free profile that are significant and have an echo within 1 bin."""
        from scipy.signal import find_peaks  # peak/observed labels only: ~0.5 s import

        noise_power = self.noise_std**2 * np.sum(hann(self.config.n_samples) ** 2)
        if self.zero_doppler_removal:
            noise_power *= 1.0 - 1.0 / self.config.n_chirps
        if self.profile_mode == "zero-doppler":
            noise_power /= self.config.n_chirps
        with np.errstate(divide="ignore"):
            snr_db = 10.0 * np.log10(np.asarray(clean_profile, float) ** 2 / noise_power)
        floor_db = self.label_snr_db - 30.0  # a finite floor for the prominence of dB values
        peaks, _ = find_peaks(np.maximum(snr_db, floor_db), prominence=self.label_prominence_db)
        peaks = peaks[snr_db[peaks] >= self.label_snr_db]
        if peaks.size == 0 or echo_bins.size == 0:
            return np.zeros(0, dtype=np.int64)
        near = np.abs(peaks[:, None] - echo_bins[None, :]).min(axis=1) <= 1
        return peaks[near].astype(np.int64)

    def frames(self, n_frames: int, start_seq: int = 0) -> Iterator[tuple[RadarFrame, Truth]]:
        """Yield ``(RadarFrame, Truth)`` for seq = start_seq .. start_seq + n_frames - 1."""
        if int(n_frames) < 1:
            raise InputError(f"frames must be >= 1, got {n_frames}")
        for seq in range(int(start_seq), int(start_seq) + int(n_frames)):
            yield self.frame(seq)

    def meta(self) -> dict:
        """Simulator settings as a JSON-able dict (for a dataset's meta.json)."""
        return dict(
            scene=self.scene.name,
            scene_params=self.scene.params,
            snr_db=self.snr_db,
            label_snr_db=self.label_snr_db,
            label_multipath=self.label_multipath,
            label_mode=self.label_mode,
            label_prominence_db=self.label_prominence_db,
            label_level_db=self.label_level_db,
            label_jitter_db=self.label_jitter_db,
            profile_mode=self.profile_mode,
            zero_doppler_removal=self.zero_doppler_removal,
            frame_period_s=self.frame_period_s,
            max_order=self.max_order,
            reflection_loss_db=self.reflection_loss_db,
            snr_definition="post-range-FFT SNR per chirp and virtual antenna of a "
            "1 m^2 scatterer at 1 m on boresight, at a bin centre",
        )
