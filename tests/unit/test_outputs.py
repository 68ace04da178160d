"""`replay.outputs.check_output`: the output paths of a command, checked before any work."""

import os

import pytest

from avoid.errors import InputError
from replay.outputs import check_output, nearest_existing


def test_a_new_file_in_an_existing_directory_is_accepted(tmp_path):
    assert check_output(tmp_path / "new.json", False, "--json") == tmp_path / "new.json"


def test_a_new_directory_may_need_its_parents(tmp_path):
    assert check_output(tmp_path / "a" / "b", False, "--out", "dir") == tmp_path / "a" / "b"
    assert nearest_existing(tmp_path / "a" / "b") == tmp_path
    (tmp_path / "empty").mkdir()
    check_output(tmp_path / "empty", False, "--out", "dir")  # an empty directory is no data


@pytest.mark.parametrize(
    "kind, name, force, message",
    [
        ("file", "exists.json", False, "--json {p}: exists (--force to overwrite)"),
        ("file", "full", True, "--json {p}: is a directory, not a file"),
        ("file", "nowhere/x.json", True, "--json {p}: directory {t}/nowhere does not exist"),
        (
            "file",
            "exists.json/x.json",
            True,
            "--json {p}: directory {t}/exists.json is not a directory",
        ),
        ("dir", "full", False, "--json {p}: exists and is not empty (--force to overwrite)"),
        ("dir", "exists.json", True, "--json {p}: exists and is not a directory"),
        ("dir", "exists.json/sub", True, "--json {p}: {t}/exists.json is not a directory"),
        ("file", " ", True, "--json: empty path"),
    ],
)
def test_refused(tmp_path, kind, name, force, message):
    (tmp_path / "exists.json").write_text("{}")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    path = tmp_path / name if name.strip() else name
    with pytest.raises(InputError) as info:
        check_output(path, force, "--json", kind)
    assert str(info.value) == message.format(p=path, t=tmp_path)


def test_force_allows_what_exists(tmp_path):
    (tmp_path / "exists.json").write_text("{}")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    check_output(tmp_path / "exists.json", True, "--json")
    check_output(tmp_path / "full", True, "--out", "dir")


def test_an_input_is_never_an_output(tmp_path):
    log = tmp_path / "log.mcap"
    log.write_bytes(b"x")
    with pytest.raises(InputError, match="is also an input of the command"):
        check_output(tmp_path / "." / "log.mcap", True, "--out", inputs=[str(log)])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_a_directory_that_is_not_writable(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    with pytest.raises(InputError, match="is not writable"):
        check_output(ro / "x.png", False, "--plot")
