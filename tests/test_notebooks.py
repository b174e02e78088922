"""Checks on the notebooks in notebooks/: committed clean, and they run.

Every notebook must be committed without outputs or execution counts, and its
first code cell must be tagged ``parameters`` and define ``quick``. Each one is
then executed with papermill in quick mode (``quick=True``), from
``notebooks/`` as working directory, with the ``python3`` kernel. Deselect the
executions with ``pytest -m "not notebooks"``.
"""

import ast
from pathlib import Path

import nbformat
import papermill
import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
IDS = [path.stem for path in NOTEBOOKS]


def _code_cells(path):
    notebook = nbformat.read(path, as_version=4)
    return [cell for cell in notebook.cells if cell.cell_type == "code"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_committed_without_outputs(path):
    dirty = [i for i, cell in enumerate(_code_cells(path))
             if cell.get("outputs") or cell.get("execution_count") is not None]
    assert not dirty, f"{path.name}: code cells {dirty} have outputs or counts"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_first_code_cell_is_parameters(path):
    cells = _code_cells(path)
    assert cells, f"{path.name} has no code cell"
    first = cells[0]
    assert "parameters" in first.metadata.get("tags", []), (
        f"{path.name}: first code cell is not tagged 'parameters'")
    assigned = {target.id
                for node in ast.walk(ast.parse(first.source))
                if isinstance(node, (ast.Assign, ast.AnnAssign))
                for target in (node.targets if isinstance(node, ast.Assign)
                               else [node.target])
                if isinstance(target, ast.Name)}
    assert "quick" in assigned, f"{path.name}: parameters cell lacks `quick`"


@pytest.mark.notebooks
@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs_in_quick_mode(path, tmp_path, monkeypatch):
    # Run as the book does: with no MPLBACKEND, ipykernel picks the headless
    # inline backend (MPLBACKEND=Agg, set for the unit tests, drops figures).
    monkeypatch.delenv("MPLBACKEND", raising=False)
    papermill.execute_notebook(
        str(path),
        str(tmp_path / path.name),
        parameters={"quick": True},
        kernel_name="python3",
        cwd=str(NOTEBOOK_DIR),
        progress_bar=False,
    )
