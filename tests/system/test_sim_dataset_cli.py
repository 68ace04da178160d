"""`avoid sim dataset` end to end (in-process) and `load_dataset` validation."""

import json

import numpy as np
import pytest

import avoid
from avoid.cli import main
from avoid.errors import DatasetError
from radar_driver.sim.dataset import load_dataset, write_dataset


def test_cli_writes_a_dataset_that_round_trips(tmp_path):
    out = tmp_path / "ds"
    rc = main(
        [
            "sim",
            "dataset",
            "--scene",
            "aisle",
            "--frames",
            "4",
            "--seed",
            "3",
            "--out",
            str(out),
            "--n-tx",
            "2",
            "--label-snr-db",
            "8",
        ]
    )
    assert rc == 0
    ds = load_dataset(out)
    assert ds.profiles.shape == (4, 256) and ds.profiles.dtype == np.float32
    assert ds.bins.shape == (4, 8, 256) and ds.bins.dtype == np.complex64
    assert len(ds.labels) == 4 and all(lab.dtype == np.int64 for lab in ds.labels)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["scene"] == "aisle" and meta["seed"] == 3
    assert meta["label_snr_db"] == 8.0 and meta["snr_db"] == 70.0  # the aisle's calibrated SNR
    assert meta["radar_config"]["n_tx"] == 2 and meta["software_version"] == avoid.__version__
    # same arguments, same dataset
    again = write_dataset(tmp_path / "ds2", "aisle", 4, 3, label_snr_db=8.0, n_tx=2)
    ds2 = load_dataset(again)
    np.testing.assert_array_equal(ds.profiles, ds2.profiles)
    assert all(np.array_equal(a, b) for a, b in zip(ds.labels, ds2.labels))


@pytest.mark.parametrize(
    "argv",
    [
        ["--scene", "warehouse", "--frames", "2"],
        ["--scene", "aisle", "--frames", "0"],
    ],
)
def test_cli_bad_input_exits_2(tmp_path, capsys, argv):
    rc = main(["sim", "dataset", *argv, "--seed", "1", "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]


@pytest.fixture
def small(tmp_path):
    return write_dataset(tmp_path / "small", "people", 2, 1)


def test_load_dataset_rejects_broken_datasets(small, tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "nothing")
    labels = np.load(small / "labels.npy", allow_pickle=True)
    np.save(small / "labels.npy", labels[:1], allow_pickle=True)
    with pytest.raises(DatasetError, match="1 label arrays for 2 profiles"):
        load_dataset(small)
    bad = np.empty(2, dtype=object)
    bad[0], bad[1] = np.array([3]), np.array([256])
    np.save(small / "labels.npy", bad, allow_pickle=True)
    with pytest.raises(DatasetError, match="out of range"):
        load_dataset(small)
    np.save(small / "labels.npy", labels, allow_pickle=True)
    np.save(small / "profiles.npy", np.zeros((2, 256), dtype=np.complex64))
    with pytest.raises(DatasetError, match="float"):
        load_dataset(small)
    np.save(small / "profiles.npy", np.zeros((2, 256), dtype=np.float32))
    np.save(small / "bins.npy", np.zeros((2, 4, 100), dtype=np.complex64))
    with pytest.raises(DatasetError, match="bins.npy"):
        load_dataset(small)
    (small / "bins.npy").unlink()
    assert load_dataset(small).bins is None
    (small / "profiles.npy").unlink()
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(small)
