"""Thresholds that mean a false-alarm rate: each spec calibrated on noise-only profiles.

A detector's raw threshold has a meaning only for its own score (3.4 is one false obstacle
per frame for ``fused`` and detects nothing with ``peaks``). This module turns a per-bin
false-alarm rate ``pfa`` into the threshold of a spec, from a table stored with the package
(``thresholds.json``), made by ``make thresholds`` (``python -m
radar_driver.sim.threshold_table``, which adds the simulator's clutter profiles) and checked by
``tests/unit/test_thresholds.py``.

Noise-only profiles (`noise_profiles`), ``N_BINS`` = 256 bins, the simulator's range
processing (a periodic Hann window over the samples, then the DFT; radar_driver/sim/signal.py):

``exponential``
    complex white Gaussian noise through the window and the DFT: exponential power, Rayleigh
    magnitude, neighbouring bins correlated by the window (|rho_1|^2 = 4/9 in power).
``lognormal``
    log-normal power whose dB values are a Gaussian field with the exponential kind's power
    correlation (|rho_k|^2 of the window's spectrum) and a spread of ``LOGNORMAL_SIGMA_DB`` =
    5.57 dB: the standard deviation of 10 log10 of an exponential power, so that the two kinds
    differ in the shape of their tails, not in their spread.
``ti-q9``
    TI's out-of-box demo ``logMagRange``: ``TI_ANTENNAS`` = 4 receive antennas, each complex
    white noise through the window and the DFT, their log2 magnitudes *averaged* (the
    xWR14xx demo; SDK 3 sums them instead), in Q9 fixed point (rounded to 1/512, uint16),
    converted back to linear as ``radar_driver.ti_signal.profile_to_linear`` does
    (``2 ** (raw / 512)``; its constant gain drops out of the per-profile normalisation). The
    average of four log-magnitudes is a geometric mean: 2.8 dB of spread instead of 5.6.

Clutter-only profiles are passed in (this core does not import the simulator): the regeneration
command simulates the ``aisle`` scene with its labelled obstacles removed (floor, point clutter,
walls).

The rule (`choose_threshold`), for each spec, noise kind k and grid rate p (``PFA_GRID``, 17
rates from 1e-5 to 1e-1, four a decade):

1. ``t_k`` is the threshold whose measured P_FA on kind k's calibration profiles (score >
   threshold) is nearest to p in |ln(P_FA / p)| (the empirical 1 - p quantile, with discrete
   scores taken to the nearer step);
2. clutter constrains it from above: where the clutter-only profiles' P_FA at ``t_k``
   exceeds p (and they hold >= 10 expected false alarms at p), the threshold rises toward
   the clutter's own 1 - p quantile, but only as far as kind k's P_FA stays >= p / sqrt(2),
   so the noise rate stays within a factor sqrt(2) of p with room for sampling error;
3. the thresholds of one kind are made non-increasing in p.

The score distributions of the three kinds differ in shape, and no CFAR ratio is invariant to
that (CA-CFAR's 1 - 1e-3 quantile is 3.5 on exponential noise, 6.6 on log-normal and 2.2 on
TI's), so one threshold per spec cannot hold a rate on all three: the service picks the kind
of its front end (``detector.noise``). The table also keeps, per spec and rate, the
kind-agnostic minimax threshold (min over t of max_k |ln(P_FA_k(t) / p)|) and its worst factor,
which shows how far apart the kinds are. A grid rate whose best threshold misses p by more than
a factor 2 on the calibration data (a saturating or discrete score) is stored as unreachable
and refused by the lookup.

Lookup (`calibrated_threshold`) interpolates the threshold linearly in ln p between the grid
rates; a rate outside the grid, a spec not in the table and an unreachable rate raise
`ThresholdError`. A table is stale when its generation constants differ from this module's or
when a spec's scores on fixed probe profiles changed (`stale_entries`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from avoid.detectors import DETECTORS, DetectorSpec, parse_spec, score
from avoid.errors import SpecError


class ThresholdError(SpecError):
    """No calibrated threshold for a spec and rate (not in the table, unreachable, off grid)."""


TABLE_PATH = Path(__file__).resolve().parent / "thresholds.json"
TABLE_FORMAT = 1

#: The specs in the shipped table; a user adds theirs with ``make thresholds SPECS=...``.
CALIBRATED_SPECS: tuple[str, ...] = (
    "ca",
    "go",
    "so",
    "os",
    "or",
    "tsln",
    "cha",
    "safa",
    "peaks",
    "fused",
    "ca:peak=1",
    "go:peak=1",
    "so:peak=1",
    "os:peak=1",
    "or:peak=1",
    "tsln:peak=1",
    "cha:peak=1",
    "safa:D=9,train=10,guard=5",
    "peaks:mode=log",
    "peaks:mode=rel",
    "peaks:mode=floor",
    "peaks:mode=mean",
)

NOISE_KINDS: tuple[str, ...] = ("exponential", "lognormal", "ti-q9")
PFA_GRID: tuple[float, ...] = tuple(float(10.0 ** (e / 4.0)) for e in range(-20, -3))
N_BINS = 256
LOGNORMAL_SIGMA_DB = 10.0 / math.log(10.0) * math.pi / math.sqrt(6.0)  # 5.57 dB
TI_ANTENNAS = 4
TI_Q = 512  # Q9
TI_ADC_GAIN_LOG2 = 12  # noise magnitudes near 2**12 keep the uint16 log2 values off 0
CAL_PROFILES = 8192  # per kind: 2.1e6 bins, about 21 false alarms at 1e-5
CAL_SEED = 20261216
PROBE_SEED = 7
MAX_FACTOR = 2.0  # a grid rate missed by more than this on calibration data is unreachable
CLUTTER_MARGIN = math.sqrt(2.0)
CLUTTER_MIN_EXPECTED = 10.0
TOP_FRACTION = 0.25  # only the highest quarter of the scores matters for p <= 0.1


def generator() -> dict:
    """The constants a table was made with; a table with other constants is stale."""
    return {
        "format": TABLE_FORMAT,
        "kinds": list(NOISE_KINDS),
        "pfa_grid": list(PFA_GRID),
        "bins": N_BINS,
        "lognormal_sigma_db": LOGNORMAL_SIGMA_DB,
        "ti_antennas": TI_ANTENNAS,
        "ti_q": TI_Q,
        "ti_adc_gain_log2": TI_ADC_GAIN_LOG2,
        "profiles": CAL_PROFILES,
        "seed": CAL_SEED,
        "max_factor": MAX_FACTOR,
        "clutter_margin": CLUTTER_MARGIN,
        "clutter_min_expected": CLUTTER_MIN_EXPECTED,
    }


def canonical_spec(spec: str | DetectorSpec) -> str:
    """The spec with every parameter spelled out in the family's order: the table's key.

    >>> canonical_spec("os") == canonical_spec("os:k=0.7,train=10,guard=5")
    True
    >>> canonical_spec("os:guard=5")
    'os:train=10,guard=5,k=0.7,peak=0'
    """
    parsed = parse_spec(spec)
    params = DETECTORS[parsed.name].params
    items = ",".join(f"{key}={parsed.params[key]!r}".replace("'", "") for key in params)
    return f"{parsed.name}:{items}" if items else parsed.name


# -- noise-only profiles ------------------------------------------------------------------


def _window(n: int = N_BINS) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)  # periodic Hann (sim.signal.hann)


def _complex_noise(rng: np.random.Generator, shape) -> np.ndarray:
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / math.sqrt(2.0)


def _range_fft_magnitude(z: np.ndarray) -> np.ndarray:
    return np.abs(np.fft.fft(z * _window(z.shape[-1]), axis=-1))


@functools.lru_cache(maxsize=4)
def _lognormal_filter(n: int) -> np.ndarray:
    """sqrt of the spectrum of the power correlation |rho_k|^2 of the window (circular)."""
    w2 = _window(n) ** 2
    rho = np.fft.fft(w2) / np.sum(w2)
    spectrum = np.fft.fft(np.abs(rho) ** 2).real
    return np.sqrt(np.maximum(spectrum, 0.0))


def noise_profiles(kind: str, n_profiles: int, seed: int, n_bins: int = N_BINS) -> np.ndarray:
    """``n_profiles`` noise-only linear-magnitude profiles [n_profiles, n_bins] of ``kind``.

    Raises `ThresholdError` for an unknown kind.
    """
    rng = np.random.default_rng([int(seed), NOISE_KINDS.index(kind) if kind in NOISE_KINDS else 99])
    if kind == "exponential":
        return _range_fft_magnitude(_complex_noise(rng, (n_profiles, n_bins)))
    if kind == "lognormal":
        white = rng.standard_normal((n_profiles, n_bins))
        g = np.fft.ifft(_lognormal_filter(n_bins) * np.fft.fft(white, axis=-1), axis=-1).real
        return 10.0 ** (LOGNORMAL_SIGMA_DB * g / 20.0)  # power in dB = sigma g
    if kind == "ti-q9":
        mag = _range_fft_magnitude(_complex_noise(rng, (n_profiles, TI_ANTENNAS, n_bins)))
        log2 = np.log2(np.maximum(mag, 1e-300)).mean(axis=1) + TI_ADC_GAIN_LOG2
        raw = np.clip(np.rint(log2 * TI_Q), 0, 65535).astype(np.uint16)
        return np.exp2(raw.astype(np.float64) / TI_Q)
    raise ThresholdError(f"unknown noise kind {kind!r}; known: {', '.join(NOISE_KINDS)}")


# -- the rule -----------------------------------------------------------------------------


class Survival:
    """P_FA(t) = fraction of the scores > t, from the highest ``TOP_FRACTION`` of them."""

    def __init__(self, scores: np.ndarray):
        flat = np.asarray(scores, dtype=np.float64).ravel()
        flat = flat[np.isfinite(flat)] if not np.all(np.isfinite(flat)) else flat
        self.n = int(np.asarray(scores).size)
        k = min(flat.size, max(int(self.n * TOP_FRACTION), 1))
        top = np.partition(flat, flat.size - k)[flat.size - k :] if k < flat.size else flat
        self.ascending = np.sort(top)

    def __call__(self, t) -> np.ndarray:
        above = self.ascending.size - np.searchsorted(self.ascending, t, side="right")
        return above / self.n

    def candidates(self, pfa: float) -> np.ndarray:
        """The two score steps around the 1 - pfa quantile (the thresholds worth trying)."""
        k = int(round(pfa * self.n))
        idx = np.clip(self.ascending.size - np.array([k + 1, k, k - 1]), 0, self.ascending.size - 1)
        return np.unique(self.ascending[idx])


def _err(p_measured, pfa: float) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.abs(np.log(np.asarray(p_measured, float) / pfa))


def choose_threshold(kind: Survival, pfa: float, clutter: Survival | None = None):
    """The rule's steps 1-2 for one kind and rate: ``(threshold, factor)``, the factor being
    exp |ln(P_FA / pfa)| on the calibration profiles (inf if no score step reaches pfa)."""
    cands = kind.candidates(pfa)
    errs = _err(kind(cands), pfa)
    t = float(cands[int(np.argmin(errs))])
    if clutter is not None and pfa * clutter.n >= CLUTTER_MIN_EXPECTED and clutter(t) > pfa:
        t_c = float(clutter.candidates(pfa)[-1])
        floor = pfa / CLUTTER_MARGIN
        hi = kind.ascending[kind.ascending > t]
        ok = hi[(kind(hi) >= floor) & (hi <= t_c)]
        if ok.size:
            t = float(ok[-1])
    return t, float(math.exp(_err(kind(t), pfa)))


def minimax_threshold(kinds: list[Survival], pfa: float):
    """min over t of max_k |ln(P_FA_k(t) / pfa)| by bisection on the crossing of the highest
    and the lowest rate: ``(threshold, worst factor)``."""
    lo = min(float(s.candidates(pfa)[0]) for s in kinds)
    hi = max(float(s.candidates(pfa)[-1]) for s in kinds)

    def worst(t: float) -> float:
        return float(max(_err(s(t), pfa) for s in kinds))

    for _ in range(60):
        mid = 0.5 * (lo + hi)
        over = max(float(s(mid)) for s in kinds) / pfa
        under = pfa / max(min(float(s(mid)) for s in kinds), 1e-300)
        if over > under:
            lo = mid
        else:
            hi = mid
    t = min((lo, hi), key=worst)
    return t, float(math.exp(worst(t)))


def probe_fingerprint(spec: str | DetectorSpec) -> str:
    """A hash of the spec's scores on fixed probe profiles: changes when its code changes."""
    probe = np.concatenate([noise_profiles(k, 4, PROBE_SEED) for k in NOISE_KINDS])
    s = score(probe, spec)
    text = ",".join(f"{v:.9g}" for v in s.ravel())
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def calibrate(
    spec: str, noise: dict[str, np.ndarray] | None = None, clutter: np.ndarray | None = None
) -> dict:
    """The table entry of one spec: per kind the thresholds over ``PFA_GRID`` (None where
    unreachable) and their calibration factors, the clutter P_FA, the minimax threshold.

    ``noise`` maps each kind to its calibration profiles (default: `noise_profiles` with
    ``CAL_PROFILES`` and ``CAL_SEED``); ``clutter`` are clutter-only profiles or None.
    """
    canon = canonical_spec(spec)
    if noise is None:
        noise = {k: noise_profiles(k, CAL_PROFILES, CAL_SEED) for k in NOISE_KINDS}
    surv = {k: Survival(score(noise[k], canon)) for k in NOISE_KINDS}
    clut = Survival(score(clutter, canon)) if clutter is not None else None
    entry: dict = {"spec": spec, "probe": probe_fingerprint(canon), "kinds": {}}
    for k in NOISE_KINDS:
        ts, fs = [], []
        for p in PFA_GRID:
            t, f = choose_threshold(surv[k], p, clut)
            ts.append(t)
            fs.append(f)
        ts = list(np.minimum.accumulate(np.asarray(ts)))  # step 3: non-increasing in pfa
        fs = [float(math.exp(_err(surv[k](t), p))) for t, p in zip(ts, PFA_GRID)]
        entry["kinds"][k] = {
            "threshold": [float(t) if f <= MAX_FACTOR else None for t, f in zip(ts, fs)],
            "factor": fs,
            "clutter_pfa": [float(clut(t)) if clut is not None else None for t in ts],
        }
    mm = [minimax_threshold(list(surv.values()), p) for p in PFA_GRID]
    entry["minimax"] = {"threshold": [t for t, _ in mm], "factor": [f for _, f in mm]}
    return entry


def calibrate_table(
    specs=CALIBRATED_SPECS,
    clutter: np.ndarray | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> dict:
    """The whole table: `generator` constants and one `calibrate` entry per canonical spec."""
    noise = {k: noise_profiles(k, CAL_PROFILES, CAL_SEED) for k in NOISE_KINDS}
    entries = {}
    specs = list({canonical_spec(s): s for s in reversed(list(specs))}.values())[::-1]
    for i, spec in enumerate(specs):  # specs that name one entry are calibrated once
        if progress is not None:
            progress(i, len(specs), spec)
        entries[canonical_spec(spec)] = calibrate(spec, noise, clutter)
    if progress is not None:
        progress(len(specs), len(specs), "")
    return {
        "generator": generator(),
        "clutter_profiles": None if clutter is None else int(np.asarray(clutter).shape[0]),
        "entries": entries,
    }


# -- the stored table and its lookup ------------------------------------------------------


@functools.lru_cache(maxsize=4)
def _load(path: str, stamp: tuple) -> dict:
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError) as exc:
        raise ThresholdError(f"threshold table {path}: cannot read: {exc}") from None


def load_table(path: str | Path | None = None) -> dict:
    """The stored table (``thresholds.json`` next to this module unless ``path``)."""
    path = str(path or TABLE_PATH)
    try:
        st = Path(path).stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = ()
    return _load(path, stamp)  # read again when the file changed


def calibrated_threshold(
    spec: str | DetectorSpec, pfa: float, noise: str = "exponential", table: dict | None = None
) -> float:
    """The threshold of ``spec`` for the per-bin false-alarm rate ``pfa`` on ``noise``.

    Raises `ThresholdError`: ``pfa`` outside ``PFA_GRID``, an unknown noise kind, a spec not
    in the table, or a rate its score cannot reach within a factor 2.
    """
    table = load_table() if table is None else table
    grid = np.asarray(table["generator"]["pfa_grid"], dtype=np.float64)
    pfa = float(pfa)
    if not (math.isfinite(pfa) and grid[0] * (1 - 1e-9) <= pfa <= grid[-1] * (1 + 1e-9)):
        raise ThresholdError(
            f"pfa {pfa:g} is outside the calibrated range {grid[0]:g} .. {grid[-1]:g}"
        )
    if noise not in table["generator"]["kinds"]:
        raise ThresholdError(
            f"unknown noise kind {noise!r}; known: {', '.join(table['generator']['kinds'])}"
        )
    canon = canonical_spec(spec)
    entry = table["entries"].get(canon)
    if entry is None:
        raise ThresholdError(
            f"{spec}: no calibrated threshold (the table holds "
            f"{len(table['entries'])} specs; add it with `make thresholds "
            f"SPECS='{canon}'`) and no explicit detector.threshold"
        )
    kind = entry["kinds"][noise]
    x = np.log(grid)
    i = int(np.clip(np.searchsorted(x, math.log(pfa)), 1, len(grid) - 1))
    lo, hi = kind["threshold"][i - 1], kind["threshold"][i]
    exact = [j for j in (i - 1, i) if abs(x[j] - math.log(pfa)) < 1e-9]
    if exact:
        lo = hi = kind["threshold"][exact[0]]
        i = exact[0] + 1
    if lo is None or hi is None:
        j = i - 1 if lo is None else i
        factor = kind["factor"][j]
        best = (
            f"a factor {factor:.3g} off"
            if math.isfinite(factor)
            else "its scores saturate: too many noise bins reach its maximum score"
        )
        raise ThresholdError(
            f"{spec}: no threshold reaches pfa {pfa:g} on {noise} noise "
            f"within a factor {MAX_FACTOR:g} ({best}); set detector.threshold "
            "explicitly"
        )
    if lo == hi:
        return float(lo)
    w = (math.log(pfa) - x[i - 1]) / (x[i] - x[i - 1])
    return float(lo + w * (hi - lo))


def stale_entries(table: dict | None = None, specs=None) -> list[str]:
    """One message per reason the table no longer matches the code (empty: current)."""
    table = load_table() if table is None else table
    if table.get("generator") != generator():
        return [
            "threshold table is stale: its generation constants differ from "
            "avoid/detectors/thresholds.py; run `make thresholds`"
        ]
    out = []
    for canon, entry in table["entries"].items():
        if specs is not None and canon not in {canonical_spec(s) for s in specs}:
            continue
        if entry["probe"] != probe_fingerprint(canon):
            out.append(
                f"threshold table is stale for {entry['spec']!r}: its scores on the "
                f"probe profiles changed (the detector's code, defaults or fitted "
                f"parameters changed since the table was made); run `make thresholds`"
            )
    return out


__all__ = [
    "CALIBRATED_SPECS",
    "NOISE_KINDS",
    "PFA_GRID",
    "ThresholdError",
    "calibrate",
    "calibrate_table",
    "calibrated_threshold",
    "canonical_spec",
    "choose_threshold",
    "load_table",
    "minimax_threshold",
    "noise_profiles",
    "probe_fingerprint",
    "stale_entries",
]
