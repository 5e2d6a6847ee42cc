"""Every notebook runs, on a short horizon (LUMPTRACK_SHORT=1), in the venv's kernel."""

import os
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
SRC = Path(__file__).resolve().parents[1] / "src"


@pytest.mark.parametrize("name", ["rr_paper.ipynb"])
def test_notebook_is_stored_without_outputs_and_runs(name, monkeypatch):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, "strip the outputs"
    monkeypatch.setenv("LUMPTRACK_SHORT", "1")
    path = os.environ.get("PYTHONPATH", "")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(SRC), path) if p))
    client = NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    )
    client.execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.data]
    assert len(images) == 7
    snapshots = [o for o in outputs if "text/html" in o.get("data", {})]
    assert any("<iframe srcdoc=" in o.data["text/html"] and "meshcat" in o.data["text/html"]
               for o in snapshots)  # fmt: skip
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "robust_payload" in text and "RMS ws [mm]" in text and "error ÷" in text
    assert "np.float64" not in text and "None mm" not in text
    assert not re.search(r"\d\.\d{9,}", text), "floats printed with too many digits"
