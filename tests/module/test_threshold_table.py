"""`make thresholds` end to end on a subset: the stored entries equal a regeneration with the
simulator's clutter profiles, bit for bit (same seeds, same code, same machine arithmetic; the
JSON keeps floats exactly), and the entry point writes a table the lookup reads."""

import json

import pytest

from avoid.detectors import thresholds as th
from radar_driver.sim import threshold_table

SUBSET = ("ca:peak=1", "fused")


@pytest.fixture(scope="module")
def regenerated():
    return th.calibrate_table(SUBSET, threshold_table.clutter_profiles())


@pytest.mark.slow
def test_stored_entries_equal_a_regeneration(regenerated):
    stored = th.load_table()
    assert regenerated["generator"] == stored["generator"]
    assert regenerated["clutter_profiles"] == stored["clutter_profiles"]
    for canon, entry in regenerated["entries"].items():
        # round trip through JSON as the file does (inf factors stay inf)
        assert json.loads(json.dumps(entry)) == stored["entries"][canon], canon


@pytest.mark.slow
def test_entry_point_adds_a_spec(tmp_path, capsys):
    out = tmp_path / "table.json"
    threshold_table.write_table(th.load_table(), out)
    assert threshold_table.main(["--out", str(out), "--add", "os:k=0.5"]) == 0
    err = capsys.readouterr().err.splitlines()  # stderr is no terminal: no progress bar
    assert len(err) == 1 and err[0].startswith(f"wrote {out}: "), err
    table = th.load_table(out)
    assert th.calibrated_threshold("os:k=0.5", 1e-3, table=table) > 1.0
    assert th.calibrated_threshold("ca", 1e-3, table=table) == th.calibrated_threshold("ca", 1e-3)
    assert threshold_table.main(["--out", str(out), "--check"]) == 0
