"""The notebooks run top to bottom, headless, and give the outputs they are committed with: a
reader sees the same tables and figures on GitHub as they would get by running them."""

import base64
import io
import re
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
from execute_notebooks import NOTEBOOKS, execute  # noqa: E402

PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))
# Lines whose content is a wall-clock time (Warp's kernel loading) differ between runs.
TIMING = re.compile(r"^Module .* took [\d.]+ ms.*$", re.MULTILINE)


def test_there_are_notebooks():
    assert PATHS


def _texts(cell) -> list[str]:
    texts = []
    for output in cell.get("outputs", []):
        if output.get("output_type") == "stream" and output.get("name") == "stdout":
            texts.append(TIMING.sub("", output["text"]).strip())
        elif "data" in output and "text/plain" in output["data"] and "image/png" not in output["data"]:
            texts.append(output["data"]["text/plain"].strip())
    return [t for t in texts if t]


def _images(cell) -> list[np.ndarray]:
    from matplotlib.image import imread

    return [imread(io.BytesIO(base64.b64decode(o["data"]["image/png"])), format="png")
            for o in cell.get("outputs", []) if "image/png" in o.get("data", {})]


@pytest.mark.slow
@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.name)
def test_notebook_reproduces_its_committed_outputs(path):
    committed = nbformat.read(path, as_version=4)
    executed = execute(path)
    errors = [o for cell in executed.cells if cell.cell_type == "code"
              for o in cell.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors[0].get("evalue")
    code = [(a, b) for a, b in zip(committed.cells, executed.cells) if a.cell_type == "code"]
    assert any(cell.get("outputs") for cell, _ in code), \
        f"{path.name} is committed without outputs: run scripts/execute_notebooks.py"
    for i, (old, new) in enumerate(code):
        assert _texts(new) == _texts(old), f"{path.name}, code cell {i}: text output changed"
        old_images, new_images = _images(old), _images(new)
        assert len(new_images) == len(old_images), f"{path.name}, code cell {i}: figures changed"
        for a, b in zip(old_images, new_images):  # the same figure, up to antialiasing
            assert a.shape == b.shape and np.mean(np.abs(a - b)) < 0.01, \
                f"{path.name}, code cell {i}: a figure changed"
