"""The notebooks are committed executed, top to bottom, and build on the package and the recipes' config.

(They run in scripts/test.sh through nbmake at small budgets; this checks what is committed.)
"""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")  # the notebooks extra

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def code_cells(path: Path) -> list:
    return [c for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]


def test_there_are_notebooks():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_with_outputs_of_one_run_top_to_bottom(path):
    cells = code_cells(path)
    assert [c.execution_count for c in cells] == list(range(1, len(cells) + 1)), "run top to bottom, once"
    assert all(c.outputs for c in cells[:-1] if "close()" not in c.source), "every result cell has its output"
    errors = [o for c in cells for o in c.outputs if o.output_type == "error"]
    assert not errors, errors


def test_the_short_run_composes_the_quick_preset_through_hydra():
    source = "\n".join(c.source for c in code_cells(NOTEBOOKS[1]))
    assert 'compose("train", overrides=overrides' in source and '"preset=quick"' in source
    assert "initialize_config_dir" in source and "to_config(composed)" in source
    assert "TrainConfig()" not in source  # not rebuilt by hand
