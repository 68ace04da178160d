"""Every subcommand of ``avoid`` against its known-bad inputs: one line on stderr, exit status 2,
no traceback, and nothing written.

The table has rows for every subcommand the parser has (`avoid.cli.build_parser`): a new
subcommand without rows fails `test_every_subcommand_has_rows`. The rows run in-process
through `avoid.cli.main` (a few milliseconds each: tiny inputs, refused before any work); a
few run as a user runs them, in a real process.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import avoid
from avoid.cli import build_parser, main
from radar_driver.sim import dataset as dataset_module
from radar_driver.sim.dataset import write_dataset

pytestmark = pytest.mark.system

LOG = Path(__file__).resolve().parents[1] / "data" / "aisle-flight-8s.mcap"


def subcommands(parser: argparse.ArgumentParser, prefix: str = "") -> set[str]:
    """The leaf subcommands of ``parser`` ("sim dataset", "roc", ...)."""
    out = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out |= subcommands(sub, f"{prefix}{name} ") or {f"{prefix}{name}"}
    return out


class _RunsCode:
    def __reduce__(self):
        return (exec, ("raise SystemExit('a .npy ran code')",))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The inputs of the table: a tiny dataset with a floor plan, a copy of a recorded flight,
    and bad files of every kind."""
    d = tmp_path_factory.mktemp("inputs")
    write_dataset(d / "ds", "corridor-corner", 2, 1)
    shutil.copy(LOG, d / "log.mcap")
    (d / "text.npy").write_text("0 1 2\n")
    (d / "empty").write_bytes(b"")
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00[radar]\n")
    (d / "exists.json").write_text("{}\n")
    (d / "a-dir").mkdir()
    arr = np.empty(2, dtype=object)
    arr[0], arr[1] = _RunsCode(), 1
    np.save(d / "code.npy", arr, allow_pickle=True)
    return d


# (subcommand, argv with {d} for the inputs' folder, what the line must say)
SIM = ["sim", "dataset", "--scene", "aisle", "--seed", "1"]
NEW = ["--out", "{d}/new-ds"]
ROC = ["roc", "--detector", "ca"]
PAIR = ["--profiles", "{d}/ds/profiles.npy", "--labels"]
RUN = ["--set", "zenoh.enabled=false", "--set", "log.enabled=false"]
LOC = ["locate", "--plan", "{d}/ds/plan.toml", "--dataset", "{d}/ds"]
TABLE = [
    # sim dataset
    ("sim dataset", [*SIM, "--frames", "2", "--out", "{d}/new-ds", "--seed", "-1"], "--seed"),
    ("sim dataset", [*SIM, "--frames", "0", *NEW], "integer >= 1"),
    ("sim dataset", [*SIM, "--frames", "10000000000", *NEW], "over the 8 GB limit"),
    ("sim dataset", [*SIM, "--frames", "3000000", *NEW], "28.42 GB"),
    ("sim dataset", [*SIM, "--frames", "2", "--out", "{d}/exists.json"], "not a directory"),
    ("sim dataset", [*SIM, "--frames", "2", "--out", "{d}/ds"], "not empty (--force"),
    ("sim dataset", [*SIM, "--frames", "2", "--out", "{d}/exists.json/ds"], "not a directory"),
    ("sim dataset", [*SIM, "--frames", "2", "--snr-db", "nan", *NEW], "--snr-db"),
    ("sim dataset", [*SIM, "--frames", "2", "--label-snr-db", "nan", *NEW], "--label-snr-db"),
    ("sim dataset", [*SIM, "--frames", "2", "--difficulty", "-1", *NEW], "--difficulty"),
    ("sim dataset", [*SIM[:3], "nope", "--seed", "1", "--frames", "2", *NEW], "unknown scene"),
    # roc
    ("roc", [*ROC, *PAIR, "{d}/text.npy"], "--labels {d}/text.npy: not a .npy file"),
    ("roc", [*ROC, *PAIR, "{d}/code.npy"], "refused pickled object builtins.exec"),
    ("roc", [*ROC, *PAIR, "{d}/empty"], "--labels {d}/empty: not a .npy file"),
    ("roc", [*ROC, *PAIR, "{d}/a-dir"], "is a directory"),
    ("roc", [*ROC, *PAIR, "{d}/nope.npy"], "no such file"),
    ("roc", [*ROC, "--dataset", "{d}/nope"], "not found"),
    ("roc", [*ROC, "--dataset", "{d}/exists.json"], "not a directory"),
    ("roc", ["roc", "--dataset", "{d}/ds", "--detector", "safa:"], "nothing after ':'"),
    ("roc", ["roc", "--dataset", "{d}/ds", "--detector", "safa:D=15,,train=5"], "empty param"),
    ("roc", ["roc", "--dataset", "{d}/ds", "--detector", "bogus"], "unknown detector 'bogus'"),
    ("roc", [*ROC, "--dataset", "{d}/ds", "--plot", "/nonexistdir/x.png"], "does not exist"),
    ("roc", [*ROC, "--dataset", "{d}/ds", "--json", "{d}/exists.json"], "exists (--force"),
    ("roc", [*ROC, "--dataset", "{d}/ds", "--json", "{d}/a-dir"], "is a directory"),
    ("roc", [*ROC, "--dataset", "{d}/ds", "--tolerance", "-1"], "--tolerance"),
    ("roc", [*ROC, "{d}/empty"], "empty"),
    ("roc", [*ROC, "{d}/text.npy"], "not an MCAP file"),
    # probe
    ("probe", ["probe", "sim:aisle,frames=-5"], "frames='-5' must be >= 0"),
    ("probe", ["probe", "sim:aisle,snr_db=nan"], "must be finite"),
    ("probe", ["probe", "sim:aisle", "--timeout", "-1"], "--timeout"),
    ("probe", ["probe", "sim:aisle", "--timeout", "nan"], "--timeout"),
    ("probe", ["probe", "sim:aisle", "--frames", "0"], "--frames"),
    ("probe", ["probe", "bogus:x"], "unknown source 'bogus'"),
    ("probe", ["probe", "ti-capture:{d}/nope.bin"], "nope.bin"),
    ("probe", ["probe", "sim:aisle", "--json", "/nonexistdir/p.json"], "does not exist"),
    ("probe", ["probe", "sim:aisle", "--json", "{d}/exists.json"], "exists (--force"),
    # run
    *[("run", ["run", *RUN, "--duration", v], "--duration") for v in ("0", "-1", "nan", "inf")],
    ("run", ["run", "--config", "{d}/binary.toml"], "{d}/binary.toml: not a UTF-8 text file"),
    ("run", ["run", "--config", "{d}/nope.toml"], "cannot read"),
    ("run", ["run", "--config", "{d}/a-dir"], "cannot read"),
    ("run", ["run", "--config", "{d}/text.npy"], "invalid TOML"),
    ("run", ["run", *RUN, "--detector", "bogus"], "error: --detector bogus: detector.spec"),
    ("run", ["run", *RUN, "--source", "bogus"], "error: --source bogus: radar.source"),
    ("run", ["run", *RUN, "--mavlink", "nope"], "error: --mavlink nope: mavlink.url"),
    ("run", ["run", *RUN, "--set", "nope"], "expected section.key=value"),
    ("run", ["run", *RUN, "--source", "sim:aisle,frames=-5"], "frames='-5' must be >= 0"),
    # node
    *[("node", ["node", "radar", *RUN, "--duration", v], "--duration") for v in ("0", "nan")],
    ("node", ["node", "planner", *RUN], "planner"),
    ("node", ["node", "radar", "--config", "{d}/binary.toml"], "not a UTF-8 text file"),
    # replay
    ("replay", ["replay", "{d}/nope.mcap"], "no such file"),
    ("replay", ["replay", "{d}/empty"], "empty"),
    ("replay", ["replay", "{d}/text.npy"], "not an MCAP file"),
    ("replay", ["replay", "{d}/a-dir"], "no .mcap"),
    ("replay", ["replay", "{d}/log.mcap", "--detector", "bogus"], "--detector bogus:"),
    ("replay", ["replay", "{d}/log.mcap", "--config", "{d}/binary.toml"], "not a UTF-8"),
    ("replay", ["replay", "{d}/log.mcap", "--out", "{d}/exists.json"], "exists (--force"),
    ("replay", ["replay", "{d}/log.mcap", "--out", "{d}/log.mcap", "--force"], "also an input"),
    ("replay", ["replay", "{d}/log.mcap", "--json", "/nonexistdir/r.json"], "does not exist"),
    # review
    ("review", ["review"], "no log files"),
    ("review", ["review", "{d}/nope.mcap"], "no such file"),
    ("review", ["review", "{d}/empty"], "empty"),
    ("review", ["review", "{d}/log.mcap", "--out", "{d}/exists.json"], "not a directory"),
    ("review", ["review", "{d}/log.mcap", "--json", "/nonexistdir/s.json"], "does not exist"),
    (
        "review",
        ["review", "{d}/log.mcap", "--label", "{d}/text.npy", "--out", "{d}/l.mcap"],
        "--label {d}/text.npy: not a .npy file",
    ),  # noqa: E501
    (
        "review",
        ["review", "{d}/log.mcap", "--label", "{d}/a-dir", "--out", "{d}/l.mcap"],
        "is a directory",
    ),  # noqa: E501
    (
        "review",
        ["review", "{d}/log.mcap", "--label", "{d}/ds/labels.npy", "--out", "{d}/exists.json"],
        "exists (--force",
    ),  # noqa: E501
    ("review", ["review", "--recover", "{d}/nope.mcap", "--out", "{d}/g.mcap"], "no such file"),
    (
        "review",
        ["review", "--recover", "{d}/log.mcap", "--out", "{d}/log.mcap", "--force"],
        "also an input",
    ),  # noqa: E501
    (
        "review",
        ["review", "--recover", "{d}/log.mcap", "--out", "/nonexistdir/g.mcap"],
        "does not exist",
    ),  # noqa: E501
    # locate
    ("locate", [*LOC, "--peaks", "0"], "--peaks"),
    ("locate", [*LOC, "--block", "0"], "--block"),
    ("locate", [*LOC, "--pfa", "2"], "--pfa"),
    ("locate", [*LOC, "--pfa", "nan"], "--pfa"),
    ("locate", ["locate", "--plan", "{d}/nope.toml", "--dataset", "{d}/ds"], "cannot read"),
    ("locate", ["locate", "--plan", "{d}/binary.toml", "--dataset", "{d}/ds"], "not a UTF-8"),
    ("locate", ["locate", "--plan", "{d}/ds/plan.toml", "--dataset", "{d}/nope"], "not found"),
    ("locate", [*LOC, "--plot", "/nonexistdir/x.png"], "does not exist"),
    ("locate", [*LOC, "--json", "{d}/exists.json"], "exists (--force"),
]


def test_every_subcommand_has_rows():
    commands = subcommands(build_parser())
    assert commands == {row[0] for row in TABLE}
    assert len(commands) >= 8


def _snapshot(d: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(d)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(d.rglob("*"))
    }


@pytest.mark.parametrize(
    "command, argv, needle", TABLE, ids=[f"{r[0]}:{' '.join(r[1])[-60:]}" for r in TABLE]
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    files, tmp_path, monkeypatch, capsys, command, argv, needle
):
    monkeypatch.chdir(tmp_path)  # the service's default ./logs, if any, lands here
    for name in [k for k in os.environ if k.startswith("AVOID_")]:
        monkeypatch.delenv(name)
    before = _snapshot(files)
    rc = main([a.format(d=files) for a in argv])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("avoid") and " error: " in lines[0], err
    assert "Traceback" not in err
    assert needle.format(d=files) in lines[0]
    assert _snapshot(files) == before  # nothing made, nothing overwritten


def test_a_dataset_over_the_free_disk_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    # 1000 frames (9.5 MB) on a disk with 1 MB free
    usage = shutil.disk_usage(tmp_path)._replace(free=10**6)
    monkeypatch.setattr(dataset_module.shutil, "disk_usage", lambda path: usage)
    argv = [*SIM, "--frames", "1000", "--out", str(tmp_path / "ds")]
    assert main(argv) == 2
    line = capsys.readouterr().err.strip()
    assert line == (
        "avoid sim dataset: error: 1000 frames would take 0.01 GB (profiles, bins, labels), "
        f"more than the 0.00 GB free on {tmp_path}"
    )
    assert not (tmp_path / "ds").exists()


def test_force_overwrites_what_is_refused_without_it(files, tmp_path, capsys):
    out = tmp_path / "ds"
    argv = [*SIM, "--scene", "people", "--frames", "2", "--out", str(out)]
    assert main(argv) == 0
    first = (out / "profiles.npy").read_bytes()
    assert main([*argv[:-1], str(out), "--seed", "2"]) == 2
    assert (out / "profiles.npy").read_bytes() == first  # refused: the dataset is intact
    assert main([*argv, "--seed", "2", "--force"]) == 0
    assert (out / "profiles.npy").read_bytes() != first
    recovered = tmp_path / "good.mcap"
    recovered.write_bytes(b"old")
    assert main(["review", "--recover", str(files / "log.mcap"), "--out", str(recovered)]) == 2
    assert recovered.read_bytes() == b"old"
    argv = ["review", "--recover", str(files / "log.mcap"), "--out", str(recovered), "--force"]
    assert main(argv) == 0
    assert recovered.read_bytes()[:8] == (files / "log.mcap").read_bytes()[:8]
    assert not (tmp_path / "good.mcap.part").exists()
    capsys.readouterr()


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"avoid {avoid.__version__}\n"


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["roc", "--detector", "ca", *PAIR, "{d}/text.npy"], "--labels {d}/text.npy: not a .npy"),
        (["run", "--config", "{d}/binary.toml"], "{d}/binary.toml: not a UTF-8 text file"),
        (["sim", "dataset", "--scene", "aisle", "--frames", "1", "--seed", "-1", *NEW], "--seed"),
    ],
)
def test_in_a_real_process(files, tmp_path, argv, needle):
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    proc = subprocess.run(
        [sys.executable, "-m", "avoid.cli", *[a.format(d=files) for a in argv]],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert needle.format(d=files) in proc.stderr
