"""Range-profile detectors behind one signature, chosen by spec strings.

Every family is a pure function ``score(profiles, **params) -> scores`` on float arrays
[frames, bins]; a bin is detected where ``score > threshold``. Scores are computed once per
profile, so a ROC sweep only moves the threshold. Profiles are linear magnitudes, normalised
to max 1 per frame before scoring; borders are mirrored; ``train`` and ``guard`` count cells
on *each* side of the cell under test (so N_tc = 2 * train training cells in all).

=========  ==========================================================  ===============
family     score                                                       paper
=========  ==========================================================  ===============
``ca``     CUT / mean of the training cells                            sec. III-B
``go``     CUT / greater of the left and right means                   sec. III-B
``so``     CUT / smaller of the left and right means                   sec. III-B
``os``     CUT / k-th smallest training cell                           sec. III-B
``or``     (CUT - mu) / sigma after truncation (outlier-robust CFAR)   eqs. (3)-(6)
``tsln``   (ln CUT - mu_ln) / sigma_ln, truncated log-normal CFAR      eq. (7)
``cha``    CUT / censored harmonic mean of the training cells          eq. (8)
``safa``   one-hot code minus the weighted centroid (reference code)  eqs. (16)-(21)
``peaks``  prominence of each local maximum, 0 elsewhere               (scipy's)
``fused``  fitted linear score of prominence, level, CA/GO/SO ratios   fitted on sim
=========  ==========================================================  ===============

Every family but ``peaks`` takes ``peak=1``: its score kept at the local maxima of the
profile only (`avoid.detectors.peaks.keep_peaks` says why that is the score-form of "the
strongest bin of each run of detected bins").

Spec strings: ``NAME[:KEY=VALUE,...]``, e.g. ``safa:D=9,train=10,guard=5``,
``os:k=0.7,train=10,guard=5``, ``cha:m=0.4,train=16,guard=4``, ``safa:weights=uniform``.

Examples
--------
>>> import numpy as np
>>> from avoid.detectors import score
>>> profile = np.full((1, 64), 0.01); profile[0, 30] = 1.0
>>> s = score(profile, "safa:D=9,train=8,guard=2")
>>> int(np.argmax(s[0]))
30
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from avoid.detectors import cfar_ca, cfar_cha, cfar_os, cfar_trunc, fused, peaks, safa
from avoid.errors import SpecError


@dataclass(frozen=True)
class Param:
    """One detector parameter: its type, default and allowed range or choices."""

    kind: type
    default: Any
    low: float | None = None  # inclusive
    high: float | None = None  # inclusive
    choices: tuple[str, ...] | None = None
    doc: str = ""

    def parse(self, family: str, key: str, text: str) -> Any:
        try:
            value = self.kind(text) if self.kind is not int else int(text, 10)
        except ValueError:
            kind = {int: "an integer", float: "a number"}.get(self.kind, self.kind.__name__)
            raise SpecError(f"{family}: {key}={text!r} is not {kind}") from None
        self.check(family, key, value)
        return value

    def check(self, family: str, key: str, value: Any) -> None:
        if self.choices is not None and value not in self.choices:
            raise SpecError(f"{family}: {key}={value!r} is not one of {', '.join(self.choices)}")
        if isinstance(value, float) and not np.isfinite(value):
            raise SpecError(f"{family}: {key} must be finite, got {value}")
        if self.low is not None and value < self.low:
            raise SpecError(f"{family}: {key}={value} is below its minimum {self.low}")
        if self.high is not None and value > self.high:
            raise SpecError(f"{family}: {key}={value} is above its maximum {self.high}")


@dataclass(frozen=True)
class Family:
    """A detector family: its scoring function and its parameters."""

    name: str
    fn: Callable[..., np.ndarray]
    params: dict[str, Param]
    summary: str
    check: Callable[[dict[str, Any]], str | None] | None = None  # a reason when params clash


_WINDOW = {
    "train": Param(int, 10, low=1, doc="training cells on each side of the cell under test"),
    "guard": Param(int, 5, low=0, doc="guard cells on each side of the cell under test"),
}

DETECTORS: dict[str, Family] = {
    "ca": Family("ca", cfar_ca.score_ca, dict(_WINDOW), "cell-averaging CFAR"),
    "go": Family("go", cfar_ca.score_go, dict(_WINDOW), "greatest-of CA-CFAR"),
    "so": Family("so", cfar_ca.score_so, dict(_WINDOW), "smallest-of CA-CFAR"),
    "os": Family(
        "os",
        cfar_os.score_os,
        {**_WINDOW, "k": Param(float, 0.7, low=1e-9, high=1.0, doc="order as a fraction of N_tc")},
        "ordered-statistics CFAR",
    ),
    "or": Family(
        "or",
        cfar_trunc.score_or,
        {
            **_WINDOW,
            "gamma": Param(float, 1.3, low=0.1, high=10.0, doc="truncation depth, eq. (3)"),
        },
        "outlier-robust CFAR (truncated Gaussian ML)",
    ),
    "tsln": Family(
        "tsln",
        cfar_trunc.score_tsln,
        {
            **_WINDOW,
            "gamma": Param(float, 1.8, low=0.1, high=10.0, doc="truncation depth, eq. (7)"),
        },
        "truncated-statistics log-normal CFAR",
    ),
    "cha": Family(
        "cha",
        cfar_cha.score_cha,
        {**_WINDOW, "m": Param(float, 0.4, low=0.0, high=0.95, doc="censored fraction of N_tc")},
        "censored harmonic-averaging CFAR",
    ),
    "safa": Family(
        "safa",
        safa.score_safa,
        {
            **_WINDOW,
            "D": Param(int, 9, low=2, high=256, doc="one-hot levels, eq. (21)"),
            "weights": Param(
                str, "centroid", choices=("centroid", "uniform"), doc="eq. (16) or (14)"
            ),
            "norm": Param(
                str, "linf", choices=("linf", "l2"), doc="norm of eq. (20) (l2: slots only)"
            ),
            "quant": Param(
                str,
                "paper",
                choices=("paper", "slots"),
                doc="paper: the reference code's quantiser and weights; slots: "
                "uniform slots, mirrored borders",
            ),
        },
        "one-hot KRX-derived detector of Safa et al. 2021",
        lambda p: (
            "norm=l2 needs quant=slots (the reference code's score is a signed maximum)"
            if p["quant"] == "paper" and p["norm"] != "linf"
            else None
        ),
    ),
    "peaks": Family(
        "peaks",
        peaks.score_peaks,
        {
            "wlen": Param(int, 0, low=0, high=4096, doc="base search window [bins], 0 = all"),
            "mode": Param(
                str,
                "abs",
                choices=peaks.MODES,
                doc="abs | rel (of height) | log (dB) | floor, mean (over the frame's median, mean)",
            ),
        },
        "local maxima scored by their topographic prominence",
    ),
    "fused": Family(
        "fused",
        fused.score_fused,
        {},
        "linear score of the prominence, the level and the CA/GO/SO ratios of "
        "each peak, fitted on simulated data (tools/fit_fused.py)",
    ),
}

#: The modifier every family takes: ``peak=1`` keeps the family's score at the local maxima of
#: the profile only (`peaks.keep_peaks`).
PEAK_MODIFIER = Param(int, 0, low=0, high=1, doc="1: score only the profile's local maxima")
for _family in DETECTORS.values():
    if _family.name != "peaks":
        _family.params["peak"] = PEAK_MODIFIER


@dataclass(frozen=True)
class DetectorSpec:
    """A parsed spec string: the family name and every parameter (defaults filled in)."""

    name: str
    params: dict[str, Any]
    text: str

    def __str__(self) -> str:
        return self.text


def parse_spec(spec: str | DetectorSpec) -> DetectorSpec:
    """Parse ``NAME[:KEY=VALUE,...]`` into a `DetectorSpec`; raise `SpecError` when invalid."""
    if isinstance(spec, DetectorSpec):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise SpecError(f"a detector spec must be a non-empty string like 'safa:D=9', got {spec!r}")
    text = spec.strip()
    name, colon, rest = text.partition(":")
    name = name.strip()
    family = DETECTORS.get(name)
    if family is None:
        raise SpecError(f"unknown detector {name!r}; known: {', '.join(DETECTORS)}")
    params = {key: p.default for key, p in family.params.items()}
    items = [s.strip() for s in rest.split(",")] if colon else []
    if colon and not any(items):
        raise SpecError(f"{name}: nothing after ':' (give {name} alone, or {name}:KEY=VALUE)")
    for item in items:
        if not item:
            raise SpecError(f"{name}: empty parameter in {text!r} (a doubled or trailing ',')")
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq:
            raise SpecError(f"{name}: parameter {item!r} must be KEY=VALUE")
        if key not in family.params:
            raise SpecError(f"{name}: unknown parameter {key!r}; known: {', '.join(family.params)}")
        params[key] = family.params[key].parse(name, key, value.strip())
    reason = family.check(params) if family.check is not None else None
    if reason:
        raise SpecError(f"{name}: {reason}")
    return DetectorSpec(name, params, text)


def score(profiles, spec: str | DetectorSpec) -> np.ndarray:
    """Scores [frames, bins] of the detector named by ``spec``; detected where score > threshold."""
    parsed = parse_spec(spec)
    params = dict(parsed.params)
    keep = params.pop("peak", 0)
    out = DETECTORS[parsed.name].fn(profiles, **params)
    return peaks.keep_peaks(out, profiles) if keep else out


def detect(profiles, spec: str | DetectorSpec, threshold: float) -> np.ndarray:
    """Boolean mask [frames, bins] of the bins whose score exceeds ``threshold``."""
    return score(profiles, spec) > threshold


__all__ = ["DETECTORS", "DetectorSpec", "Family", "Param", "detect", "parse_spec", "score"]
