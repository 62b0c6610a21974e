"""Every notebook runs top to bottom (nbclient), so none can rot; in git they carry no outputs.

nbformat and nbclient are imported by the tests, not the module: nbformat's import builds
jsonschema's URI grammar (~6 s of CPU), which every worker would pay while collecting."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from .conftest import REPO, SHARED_DATA

pytestmark = pytest.mark.xdist_group("notebooks")  # one worker imports nbformat
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
NEEDS_SHARED_DATA = {"3_real_sensors.ipynb"}
# What the suite runs in place of each notebook's "parameters" cell (papermill's convention):
# the same code on a plan a tenth the size and networks trained briefly, so the suite stays fast.
TEST_PARAMETERS = {
    "1_seed_geometric.ipynb": 'PLAN = "quick"',
    "2_neural_routes.ipynb": 'PLAN = "quick"\nMAX_EPOCHS = 40',
}


def read(path: Path) -> Any:
    import nbformat

    return nbformat.read(path, as_version=4)


def test_there_are_the_three_notebooks() -> None:
    assert [p.name for p in NOTEBOOKS] == [
        "1_seed_geometric.ipynb",
        "2_neural_routes.ipynb",
        "3_real_sensors.ipynb",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_stored_without_outputs(path: Path) -> None:
    nb = read(path)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, (
                f"{path.name}: outputs are committed; clear them (Kernel → Restart & Clear)"
            )


def test_the_install_provides_jupyter_and_the_kernel_the_notebooks_ask_for() -> None:
    """`make notebooks` opens JupyterLab from the project's venv, whose python3 kernel is the
    venv's own interpreter (with imulab), which is the kernel every notebook names."""
    venv_bin = Path(sys.executable).parent
    assert (venv_bin / "jupyter-lab").is_file(), "the install does not provide JupyterLab"
    listed = subprocess.run(
        [str(venv_bin / "jupyter"), "kernelspec", "list", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    kernels = json.loads(listed.stdout)["kernelspecs"]
    for path in NOTEBOOKS:
        name = read(path).metadata["kernelspec"]["name"]
        assert name in kernels, f"{path.name} asks for kernel {name!r}; jupyter has {list(kernels)}"
        spec = kernels[name]["spec"]
        # jupyter starts a "python" kernel with its own interpreter: the venv's
        assert spec["argv"][0] in ("python", "python3", sys.executable), spec["argv"]
        assert Path(kernels[name]["resource_dir"]).is_relative_to(venv_bin.parent)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path: Path) -> None:
    if path.name in NEEDS_SHARED_DATA and not SHARED_DATA.is_dir():
        pytest.skip(f"real-sensor data folder {SHARED_DATA} is absent (only beside the repo)")
    import nbformat
    from nbclient import NotebookClient

    nb = read(path)
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    if path.name in TEST_PARAMETERS:
        assert len(tagged) == 1, f"{path.name}: one cell must be tagged parameters"
        nb.cells.insert(tagged[0] + 1, nbformat.v4.new_code_cell(TEST_PARAMETERS[path.name]))
    client = NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()  # raises CellExecutionError, naming the cell, on any error
    printed = "".join(out.get("text", "") for cell in nb.cells for out in cell.get("outputs", []))
    assert "Traceback" not in printed
    if path.name == "1_seed_geometric.ipynb":  # the parameters reached the code
        assert "24 poses" in printed, printed[:500]
