"""Bad input at the command line and in dataset files: one line on stderr, exit status 2."""

import subprocess
import sys

import numpy as np
import pytest

from avoid.cli import main
from avoid.errors import DatasetError
from radar_driver.sim.dataset import load_dataset, write_dataset


@pytest.mark.parametrize(
    "argv",
    [
        ["roc"],  # --detector missing
        ["sim"],  # subcommand missing
        ["sim", "dataset", "--scene", "aisle", "--frames", "x", "--seed", "1", "--out", "o"],
        ["nope"],
    ],
)
def test_usage_errors_are_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("avoid") and "error:" in err[0]


def test_real_process_bad_spec_no_traceback(tmp_path):
    # Given a real dataset and an unknown detector parameter, run as a user would
    ds = write_dataset(tmp_path / "ds", "people", 2, 1)
    proc = subprocess.run(
        [sys.executable, "-m", "avoid.cli", "roc", "--dataset", str(ds), "--detector", "safa:Q=1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip()
        == "avoid roc: error: safa: unknown parameter 'Q'; known: train, guard, D, weights, norm, quant, peak"
    )
    assert "Traceback" not in proc.stderr


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    d = write_dataset(tmp_path_factory.mktemp("fuzz") / "ds", "people", 3, 2)
    return {
        name: (d / name).read_bytes()
        for name in ("profiles.npy", "labels.npy", "bins.npy", "meta.json")
    }


def test_fuzzed_dataset_files_raise_only_dataset_errors(pristine, tmp_path):
    # Given 300 datasets with one file truncated or with random bytes overwritten,
    # load_dataset either loads them or raises DatasetError: never another exception.
    rng = np.random.default_rng(7)
    names = list(pristine)
    outcomes = {"loaded": 0, "rejected": 0}
    for trial in range(300):
        d = tmp_path / f"t{trial}"
        d.mkdir()
        victim = names[trial % len(names)]
        for name, data in pristine.items():
            if name == victim:
                buf = bytearray(data)
                if rng.random() < 0.4:
                    buf = buf[: int(rng.integers(0, len(buf)))]
                else:
                    for _ in range(int(rng.integers(1, 8))):
                        buf[int(rng.integers(0, len(buf)))] = int(rng.integers(0, 256))
                data = bytes(buf)
            (d / name).write_bytes(data)
        try:
            ds = load_dataset(d)
        except DatasetError as exc:
            assert str(exc).startswith(str(d)), exc
            outcomes["rejected"] += 1
        else:
            assert ds.profiles.ndim == 2 and len(ds.labels) == ds.profiles.shape[0]
            outcomes["loaded"] += 1
    # both kinds happen: flipping payload bytes of an array is not detectable, headers are
    assert outcomes["rejected"] > 50 and outcomes["loaded"] > 10
