"""README's numbers are what the commands beside them print: the table of `make demo-roc`
(one layout of the validated scene) recomputed from the dataset that command makes."""

import re
from pathlib import Path

import pytest

from avoid.roc import evaluate
from radar_driver.sim.dataset import load_dataset, write_dataset

README = Path(__file__).resolve().parents[2] / "README.md"
MAKEFILE = README.parent / "Makefile"


def demo_roc_table() -> dict[str, list[str]]:
    """spec -> the three P_D README prints for `make demo-roc`."""
    text = README.read_text()
    block = text.split("`make demo-roc` simulates", 1)[1].split("```", 2)[1]
    rows = [line.split() for line in block.strip().splitlines()]
    return {row[0]: row[1:] for row in rows}


@pytest.mark.slow
def test_the_demo_roc_table_of_readme_is_what_make_demo_roc_prints(tmp_path):
    recipe = MAKEFILE.read_text().split("demo-roc: $(STAMP)", 1)[1].split("\n\n", 1)[0]
    # Given the dataset and detectors of the Makefile's recipe
    scene = re.search(r"--scene (\S+)", recipe).group(1)
    frames = int(re.search(r"--frames (\d+)", recipe).group(1))
    seed = int(re.search(r"--seed (\d+)", recipe).group(1))
    specs = re.findall(r"--detector (\S+)", recipe)
    table = demo_roc_table()
    assert list(table) == specs
    write_dataset(tmp_path / "d", scene, frames, seed)
    ds = load_dataset(tmp_path / "d")
    # When they are scored as `avoid roc` scores them
    result = evaluate(ds.profiles, ds.labels, specs)
    # Then README's digits are those
    for det in result["detectors"]:
        got = [f"{v:.3f}" for v in det["pd_at_pfa"].values()]
        assert got == table[det["spec"]], det["spec"]
