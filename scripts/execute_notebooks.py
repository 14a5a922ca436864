"""Executes the notebooks headless and saves them with their outputs, as they are committed:
`python scripts/execute_notebooks.py [notebooks/NAME.ipynb ...]` (default: all of them).
tests/test_notebooks.py checks that executing them again gives the same outputs."""

import os
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
# Machine noise a reader of the committed notebook has no use for.
NOISE = ("Warp CUDA warning: Could not find or load the NVIDIA CUDA driver",)


def execute(path: Path) -> nbformat.NotebookNode:
    """The notebook at `path`, executed top to bottom with TELEOP_DRAKE_HEADLESS=1 (no Meshcat)."""
    os.environ["TELEOP_DRAKE_HEADLESS"] = "1"  # the kernel inherits it
    notebook = nbformat.read(path, as_version=4)
    NotebookClient(notebook, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    for cell in notebook.cells:
        cell["outputs"] = [o for o in cell.get("outputs", [])
                           if not (o.get("name") == "stderr" and o["text"].startswith(NOISE))]
    return notebook


if __name__ == "__main__":
    for name in sys.argv[1:] or sorted(NOTEBOOKS.glob("*.ipynb")):
        path = Path(name)
        nbformat.write(execute(path), path)
        print(f"executed and saved {path}")
