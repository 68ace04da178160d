"""The shipped parameters against the scripts of tools/ that produce them.

- `avoid/detectors/fused_params.py`, written by tools/fit_fused.py;
- the ``aisle`` scene's defaults in `radar_driver/sim/scenes.py`, the result of the search of
  tools/calibrate_aisle.py;
- the ``dense-aisle`` scene's defaults there, the result of ``tools/validate_sim.py --fit``.

The scripts are loaded from their files (tools/ is not a package); loading one runs no search.
"""

import importlib.util
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from avoid.detectors import fused
from avoid.detectors.fused_params import PARAMS
from avoid.detectors.fused_params import __doc__ as PARAMS_DOC
from radar_driver.sim.scenes import make_scene

ROOT = Path(__file__).resolve().parents[2]


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(f"tools_{name}", ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _as_lists(params: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}


# --------------------------------------------------------------------------- fused_params.py


def test_fused_params_reproduce_the_fit_they_record():
    """The shipped weights, on the training data tools/fit_fused.py builds from the shipped
    ``fit_seeds``, reach the training objective and the peak count the file records.

    A full refit takes about 3 minutes (40 layouts, 60 direct-search steps) and a reduced one
    ends at other weights, so this re-runs the script's computation around the shipped weights
    instead (about 6 s): its `simulate` and the features of every training set (the peak count
    must be the recorded one exactly: the simulator is seeded), then its objective `mean_pd`.
    The file prints the objective with 3 decimals, hence the tolerance of half a unit of the
    last decimal (0.0005); the weights are rounded to 8 decimals, far below what moves a P_D.
    """
    ff = _tool("fit_fused")
    seeds = PARAMS["fit_seeds"]
    assert seeds == list(ff.FIT_SEEDS[: len(seeds)])
    assert PARAMS["window"] == ff.WINDOW
    assert f"{len(seeds)} layouts" in PARAMS_DOC.replace("\n", " ")
    peaks_recorded = int(re.search(r"(\d+) peaks", PARAMS_DOC).group(1))
    objective_recorded = float(
        re.search(r"([0-9.]+) after the direct search", PARAMS_DOC.replace("\n", " ")).group(1)
    )
    sets = []
    for part in np.array_split(np.array(seeds), ff.N_SETS):
        p, lab = ff.simulate(part.tolist())
        is_peak, f = fused.peak_features(p, **ff.WINDOW)
        sets.append((p, is_peak, f, lab))
    assert sum(int(s[1].sum()) for s in sets) == peaks_recorded
    objective = ff.mean_pd(sets, np.asarray(PARAMS["weights"], np.float64))
    assert objective == pytest.approx(objective_recorded, abs=5e-4)


def test_fit_fused_writes_a_module_of_the_shipped_format(tmp_path, monkeypatch):
    """A reduced run of tools/fit_fused.py (2 layouts, 1 search step, a few seconds) into a
    temp dir writes a module with the shipped file's keys, feature definitions and window,
    and a header of the same form (what the full run would write but for the weights and the
    numbers in the header: those the test above checks)."""
    ff = _tool("fit_fused")
    out = tmp_path / "fused_params.py"
    monkeypatch.setattr(
        sys, "argv", ["fit_fused.py", "--layouts", "2", "--iterations", "1", "--out", str(out)]
    )
    assert ff.main() == 0
    spec = importlib.util.spec_from_file_location("written_fused_params", out)
    written = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(written)
    assert list(written.PARAMS) == list(PARAMS)
    for key in ("features_version", "features", "window", "bias"):
        assert written.PARAMS[key] == PARAMS[key], key
    assert len(written.PARAMS["weights"]) == len(PARAMS["weights"]) == len(fused.FEATURES)
    assert written.PARAMS["fit_seeds"] == list(ff.FIT_SEEDS[:2])
    header = written.__doc__.splitlines()[:3]
    shipped = PARAMS_DOC.splitlines()[:3]
    assert header[0] == shipped[0]
    assert header[2].split("``")[1].replace("--layouts 2 --iterations 1", "") == shipped[2].split(
        "``"
    )[1].replace("--layouts 40 --iterations 60", "")


# --------------------------------------------------------------------------- aisle


def test_aisle_defaults_are_the_calibration_result():
    """The ``aisle`` scene's shipped defaults are what tools/calibrate_aisle.py records as the
    result of its search (``START``, from where a re-run sets out), and each searched parameter
    holds one of the values of its ``GRID`` (a search can only end on those).

    The search itself takes hours (20 calibration seeds per candidate, two passes over the
    grid) and a reduced one would measure other seeds, so it is not re-run: this checks the
    script's record against the shipped file, then runs the script's measure once at reduced
    size (one calibration seed, 5 frames, about a second) on the shipped scene, which must
    be within the path budget (a finite loss)."""
    ca = _tool("calibrate_aisle")
    shipped = make_scene("aisle", 0).params
    for key, value in _as_lists(ca.START).items():
        assert shipped[key] == value, key
    for key, values in ca.GRID.items():
        assert key in ca.START, key
        assert shipped[key] in [list(v) if isinstance(v, tuple) else v for v in values], key
    res = ca.evaluate(lambda s: make_scene("aisle", s), ca.CAL_SEEDS[:1], ca.FLIGHT_FRAMES // 5)
    assert res["ks"].shape == (1, 2)
    assert np.isfinite(ca.loss(res))


# --------------------------------------------------------------------------- dense-aisle


def test_dense_aisle_defaults_are_in_the_validation_search():
    """The ``dense-aisle`` scene's shipped defaults are the result of ``tools/validate_sim.py
    --fit`` (docs/VALIDATION.md), which starts from the defaults and can only move a parameter
    to a value of ``GRID`` or ``LABEL_GRID``, then ``snr_db`` to one of ``REFINE``: every
    searched parameter is a parameter of the scene and its shipped value is one of the values
    of the last stage that sets it. The report that
    docs/VALIDATION.md quotes (docs/results/validation.json, written by the script's default
    run) was made on the shipped scene.

    The search takes hours (its second stage alone simulates 120 layouts per candidate), so it
    is not re-run; the script's measure (`best_labeller` over ``LABEL_GRID`` on the four main
    specs) is run once at reduced size, one calibration layout of 5 frames (a few seconds),
    on the shipped scene."""
    vs = _tool("validate_sim")
    shipped = make_scene(vs.SCENE, 0).params
    last_stage = {**vs.GRID, **vs.LABEL_GRID, **vs.REFINE}  # REFINE sets snr_db again, last
    for key, values in last_stage.items():
        assert key in shipped, key
        assert shipped[key] in [list(v) if isinstance(v, tuple) else v for v in values], key
    report = json.loads((ROOT / "docs" / "results" / "validation.json").read_text())
    assert {k: v for k, v in report["scene_params"].items() if k != "seed"} == {
        k: v for k, v in shipped.items() if k != "seed"
    }
    seeds = vs.CAL_SEEDS[:1]
    per_seed, _ = vs.simulate({}, seeds, 5, vs.TEST_FRAME_PERIOD_S)
    loss, labeller, pd, _counts = vs.best_labeller(per_seed, seeds)
    assert np.isfinite(loss) and set(labeller) == set(vs.LABEL_GRID) and set(pd) == set(vs.MAIN)
