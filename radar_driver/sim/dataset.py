"""Labelled simulator datasets (DESIGN.md, "Dataset format"): write, load, CLI.

A dataset directory holds

- ``profiles.npy``: float32 [frames, bins], the range profiles;
- ``labels.npy``: object array [frames] of sorted unique int64 bin indexes;
- ``bins.npy``: complex64 [frames, V, bins], the first chirp loop per virtual antenna;
- ``meta.json``: radar config, scene name and parameters, seed, SNR, label threshold, for
  scenes with moving targets ``"targets"``: per frame a list of ``{"x_m", "y_m"}`` (floor-plan
  coordinates, the truth of ``avoid locate``), software version;
- ``plan.toml`` for scenes with a floor plan (``corridor-corner``, ``t-junction``): its walls, the radar and
  the area the target walks in (`avoid.multipath.plan`), for ``avoid locate``.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import avoid
from avoid.errors import DatasetError, InputError
from avoid.frames import Mount, RadarConfig
from avoid.multipath.plan import Plan, plan_to_toml
from radar_driver.sim.scenes import make_scene
from radar_driver.sim.simulator import Simulator
from replay.outputs import nearest_existing
from replay.progress import job_progress

__all__ = [
    "Dataset",
    "config_to_dict",
    "dataset_bytes",
    "load_dataset",
    "load_npy",
    "run_cli",
    "write_dataset",
]

FORMAT_VERSION = 1

# A dataset is simulated into memory, then written: past this size, refused before any work
DATASET_MAX_BYTES = 8 * 10**9
LABEL_BYTES_PER_FRAME = 256  # a pickled int64 array of a few labels (~120 bytes empty)


@dataclass(frozen=True)
class Dataset:
    """A loaded dataset: ``profiles`` [F, L], ``labels`` object [F], ``bins`` [F, V, L] or
    None, and ``meta`` (the parsed meta.json, {} when absent)."""

    profiles: np.ndarray
    labels: np.ndarray
    bins: np.ndarray | None
    meta: dict


def config_to_dict(config: RadarConfig) -> dict:
    """RadarConfig as a JSON-able dict, with the derived range resolution and max range."""
    d = dataclasses.asdict(config)
    d["mount"]["position_m"] = list(d["mount"]["position_m"])
    d["range_resolution_m"] = config.range_resolution_m
    d["max_range_m"] = config.max_range_m
    return d


def config_from_dict(d: dict) -> RadarConfig:
    """The RadarConfig of `config_to_dict` (derived keys ignored); `DatasetError` if bad."""

    names = {f.name for f in dataclasses.fields(RadarConfig)}
    try:
        kwargs = {k: v for k, v in d.items() if k in names}
        if "mount" in kwargs:
            m = dict(kwargs["mount"])
            m["position_m"] = tuple(m.get("position_m", (0.0, 0.0, 0.0)))
            kwargs["mount"] = Mount(**m)
        return RadarConfig(**kwargs)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"meta.json radar_config: {exc}") from None


def plan_of_scene(scene_name: str, seed: int, config: RadarConfig):
    """The floor plan (`avoid.multipath.plan.Plan`) of a scene with walls and moving targets,
    for `avoid locate`: its walls, the radar's start position and heading, and the area the
    targets move in (None for scenes without one)."""

    # (area min, max, cell side) [m]. corridor-corner: the side corridor, around the corner
    # (the main corridor is symmetric about the radar's line, so a cell there and its mirror
    # image have the same delays: an ambiguity no single-antenna delay method resolves).
    # t-junction: the street behind the corner around the walk's out-of-sight part (x =
    # 15.5 m, y = 12.75 to 21.75 m), 40 x 52 cells of the paper's 0.1875 m (sec. VI-C; its
    # Table I grid is 40 x 40)
    areas = {
        "corridor-corner": ((6.0, 1.0), (8.0, 10.0), 0.25),
        "t-junction": ((11.75, 12.0), (19.25, 21.75), 0.1875),
    }
    if scene_name not in areas:
        return None
    scene = make_scene(scene_name, seed)
    pose = scene.radar_pose(0.0)
    lo, hi, step = areas[scene_name]
    # The simulator traces at most 2 reflections per round trip (1 + 1 or 2 + 0); a plan of 1
    # bounce per leg models the 1 + 1 and single-bounce paths and, unlike 2 per leg, no path
    # the data lack (docs/LOCATE.md measures both)
    return Plan(
        walls=tuple(scene.walls),
        radar_xy_m=(pose.position_m[0], pose.position_m[1]),
        area_min_m=lo,
        area_max_m=hi,
        step_m=step,
        radar_yaw_rad=float(pose.yaw_rad),
        max_bounces=1,
        n_bins=int(config.n_samples),
        name=scene_name,
    )


def write_dataset(
    out_dir,
    scene: str,
    n_frames: int,
    seed: int,
    snr_db: float | None = None,
    label_snr_db: float | None = None,
    label_multipath: bool = False,
    n_tx: int | None = None,
    config: RadarConfig | None = None,
    progress=None,
    difficulty: float | None = None,
    **sim_kwargs,
) -> Path:
    """Simulate ``n_frames`` of ``scene`` and write the dataset to ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Created if missing; existing dataset files are overwritten (``avoid sim dataset``
        refuses a non-empty one without ``--force``).
    scene : str
        A name of :data:`radar_driver.sim.scenes.SCENES`.
    n_frames, seed : int
    snr_db, label_snr_db : float, optional
        Reference SNR and label threshold (None = scene default, see :class:`Simulator`).
    label_multipath : bool
        Also label target wall images.
    n_tx : int, optional
        TX antennas (virtual array n_rx * n_tx).
    config : RadarConfig, optional
        Radar; default ``RadarConfig()`` (Table I).
    progress : callable (done, total) -> None, optional
        Called after each frame.
    difficulty : float, optional
        Clutter and obstacle density of scenes that have the knob (``aisle``; default 1, the
        calibrated scene); recorded in meta.json's ``scene_params``.
    **sim_kwargs
        Passed to :class:`Simulator` (profile_mode, zero_doppler_removal, ...).

    Returns
    -------
    Path
        The dataset directory.

    Raises
    ------
    InputError
        ``n_frames < 1``, ``seed < 0``, unknown scene, a bad parameter, a difficulty the scene
        has no knob for, or a dataset larger than `DATASET_MAX_BYTES` or the free disk space
        (`dataset_bytes`), refused before anything is simulated.
    """
    if int(n_frames) < 1:
        raise InputError(f"frames must be >= 1, got {n_frames}")
    if int(seed) < 0:
        raise InputError(f"seed must be >= 0, got {seed}")
    extra = {} if difficulty is None else {"difficulty": difficulty}
    sim = Simulator(
        make_scene(scene, seed, **extra),
        seed=seed,
        config=config,
        n_tx=n_tx,
        snr_db=snr_db,
        label_snr_db=label_snr_db,
        label_multipath=label_multipath,
        **sim_kwargs,
    )
    cfg = sim.config
    _check_size(out_dir, n_frames, cfg)
    profiles = np.empty((n_frames, cfg.n_samples), dtype=np.float32)
    bins = np.empty((n_frames, cfg.n_virtual, cfg.n_samples), dtype=np.complex64)
    labels = np.empty(n_frames, dtype=object)
    targets = []  # moving targets per frame, floor-plan coordinates
    for i, (frame, truth) in enumerate(sim.frames(n_frames)):
        profiles[i] = frame.profile
        bins[i] = frame.bins
        labels[i] = truth.labels.astype(np.int64)
        targets.append([{"x_m": x, "y_m": y} for x, y in sim.target_positions(frame.seq)])
        if progress is not None:
            progress(i + 1, n_frames)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "profiles.npy", profiles)
    np.save(out / "labels.npy", labels, allow_pickle=True)
    np.save(out / "bins.npy", bins)
    meta = dict(
        format_version=FORMAT_VERSION,
        software="radar-avoid",
        software_version=avoid.__version__,
        frames=int(n_frames),
        seed=int(seed),
        radar_config=config_to_dict(cfg),
        **sim.meta(),
    )
    if any(targets):
        meta["targets"] = targets
    (out / "meta.json").write_text(json.dumps(meta, indent=2, default=_json_default) + "\n")
    plan = plan_of_scene(scene, seed, cfg)
    if plan is not None:  # the floor plan of avoid locate, in the targets' coordinates
        (out / "plan.toml").write_text(plan_to_toml(plan))
    return out


def dataset_bytes(n_frames: int, config: RadarConfig) -> int:
    """Bytes of a dataset of ``n_frames`` of ``config`` on disk (and in memory while it is
    simulated): the float32 profiles, the complex64 bins of every virtual antenna, the labels
    (`LABEL_BYTES_PER_FRAME`); meta.json and the plan are small."""
    n, v = int(config.n_samples), int(config.n_virtual)
    return int(n_frames) * (4 * n + 8 * v * n + LABEL_BYTES_PER_FRAME)


def _check_size(out_dir, n_frames: int, config: RadarConfig) -> None:
    need = dataset_bytes(n_frames, config)
    what = f"{n_frames} frames would take {need / 1e9:,.2f} GB (profiles, bins, labels)"
    if need > DATASET_MAX_BYTES:
        raise InputError(
            f"{what}, over the {DATASET_MAX_BYTES / 1e9:.0f} GB limit of one dataset (it is "
            "simulated in memory); write fewer frames"
        )
    where = nearest_existing(out_dir)
    free = shutil.disk_usage(where).free
    if need > free:
        raise InputError(f"{what}, more than the {free / 1e9:,.2f} GB free on {where}")


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


# What a pickled object array of arrays (the labels) may name: numpy's array reconstruction,
# nothing that runs code (a .npy from elsewhere is loaded without trusting it)
_NPY_GLOBALS = {
    ("numpy._core.multiarray", "_reconstruct"): np.ndarray.__reduce__(np.zeros(0))[0],
    ("numpy.core.multiarray", "_reconstruct"): np.ndarray.__reduce__(np.zeros(0))[0],
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}


class _ArrayUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        try:
            return _NPY_GLOBALS[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"refused pickled object {module}.{name}") from None


def load_npy(path, what: str = "") -> np.ndarray:
    """A ``.npy`` file as an array, loaded without ``allow_pickle``: a numeric array as
    ``np.load`` reads it, an object array (the dataset's labels: one index array per frame)
    through an unpickler that builds numpy arrays and plain lists and nothing else.

    ``what`` prefixes the file in the error (``--labels``). `DatasetError`, one line naming the
    file, for a missing file, a directory, a file that is no ``.npy`` (text, a bare pickle), a
    truncated one, or an object array holding anything but arrays, lists and numbers.
    """
    p = Path(path)
    name = f"{what} {p}" if what else str(p)
    if p.is_dir():
        raise DatasetError(f"{name}: is a directory, not a .npy file")
    if not p.is_file():
        raise DatasetError(f"{name}: no such file")
    try:
        with open(p, "rb") as fh:
            try:
                version = np.lib.format.read_magic(fh)
            except ValueError:
                raise DatasetError(f"{name}: not a .npy file (no NPY header)") from None
            fh.seek(0)
            try:
                return np.load(fh, allow_pickle=False)
            except ValueError as exc:
                if "allow_pickle" not in str(exc):
                    raise
            fh.seek(0)
            np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise DatasetError(f"{name}: object array in .npy version {version}: unsupported")
            arr = _ArrayUnpickler(fh).load()
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 (a truncated or foreign file: one clear line)
        raise DatasetError(f"{name}: not a readable .npy file ({exc})") from None
    if not isinstance(arr, np.ndarray) or arr.shape != shape or arr.dtype != dtype:
        raise DatasetError(f"{name}: not a readable .npy file (its data is no {dtype} {shape})")
    return arr


def load_dataset(directory) -> Dataset:
    """Load and validate a dataset directory written by :func:`write_dataset`.

    ``profiles.npy`` and ``labels.npy`` are required; ``bins.npy`` and ``meta.json`` are
    optional (bins is None, meta is {} when absent).

    Raises
    ------
    DatasetError
        Missing directory or file, unreadable file, ``profiles`` not a finite real 2-D float
        array, ``labels`` not a 1-D object array of 1-D integer arrays, a label count that
        differs from the frame count, a label index outside ``0..bins-1``, ``bins`` not
        complex [frames, V, bins], or a malformed meta.json.
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise DatasetError(f"{d}: not a directory (a dataset is a directory of .npy files)")
    if not d.is_dir():
        raise DatasetError(f"{d}: dataset directory not found")
    profiles = load_npy(d / "profiles.npy")
    if profiles.ndim != 2 or profiles.dtype.kind != "f":
        raise DatasetError(
            f"{d / 'profiles.npy'}: expected a float array [frames, bins], got "
            f"{profiles.dtype} with shape {profiles.shape}"
        )
    if not np.all(np.isfinite(profiles)):
        raise DatasetError(f"{d / 'profiles.npy'}: contains NaN or inf")
    n_frames, n_bins = profiles.shape
    raw = load_npy(d / "labels.npy")
    if raw.ndim != 1 or raw.dtype != object:
        raise DatasetError(
            f"{d / 'labels.npy'}: expected a 1-D object array of index arrays, "
            f"got {raw.dtype} with shape {raw.shape}"
        )
    if raw.shape[0] != n_frames:
        raise DatasetError(
            f"{d / 'labels.npy'}: {raw.shape[0]} label arrays for {n_frames} profiles"
        )
    labels = np.empty(n_frames, dtype=object)
    for i, lab in enumerate(raw):
        arr = np.asarray(lab)
        if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
            raise DatasetError(
                f"{d / 'labels.npy'}: frame {i}: expected a 1-D integer array, "
                f"got {arr.dtype} with shape {arr.shape}"
            )
        arr = arr.astype(np.int64)
        if arr.size and (arr.min() < 0 or arr.max() >= n_bins):
            raise DatasetError(
                f"{d / 'labels.npy'}: frame {i}: label index out of range "
                f"0..{n_bins - 1} (got {arr.min()}..{arr.max()})"
            )
        labels[i] = arr
    bins = None
    if (d / "bins.npy").exists():
        bins = load_npy(d / "bins.npy")
        if (
            bins.ndim != 3
            or bins.dtype.kind != "c"
            or bins.shape[0] != n_frames
            or bins.shape[2] != n_bins
        ):
            raise DatasetError(
                f"{d / 'bins.npy'}: expected complex [{n_frames}, V, {n_bins}], "
                f"got {bins.dtype} with shape {bins.shape}"
            )
    meta: dict = {}
    if (d / "meta.json").exists():
        try:
            meta = json.loads((d / "meta.json").read_text())
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{d / 'meta.json'}: malformed JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise DatasetError(f"{d / 'meta.json'}: expected a JSON object")
    return Dataset(profiles, labels, bins, meta)


def run_cli(args) -> int:
    """``avoid sim dataset``: write a dataset; options left None take the scene defaults."""
    extra = {}
    if getattr(args, "frame_period_s", None) is not None:
        extra["frame_period_s"] = args.frame_period_s
    with job_progress("sim dataset") as progress:
        out = write_dataset(
            args.out,
            args.scene,
            args.frames,
            args.seed,
            snr_db=args.snr_db,
            label_snr_db=args.label_snr_db,
            label_multipath=bool(args.label_multipath),
            n_tx=args.n_tx,
            progress=progress,
            label_mode=args.label_mode,
            label_prominence_db=args.label_prominence_db,
            label_level_db=getattr(args, "label_level_db", None),
            label_jitter_db=getattr(args, "label_jitter_db", None),
            difficulty=getattr(args, "difficulty", None),
            **extra,
        )
    print(f"wrote {args.frames} frames of {args.scene!r} to {out}")
    return 0
