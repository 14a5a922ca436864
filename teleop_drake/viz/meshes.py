"""Mesh files in a form Drake's Meshcat draws: it takes .obj (tinted by the given colour) but not
.stl, and example-robot-data ships the Panda's collision meshes as binary STL."""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import numpy as np

CACHE = Path(tempfile.gettempdir()) / "teleop_drake_meshes"


def read_binary_stl(path) -> np.ndarray:
    """Triangles (n, 3, 3) of a binary STL file."""
    data = Path(path).read_bytes()
    count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    record = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
    return np.frombuffer(data, dtype=record, count=count, offset=84)["vertices"].astype(float)


def stl_as_obj(path) -> Path:
    """An OBJ copy of a binary STL (vertices shared, written once into a cache folder)."""
    path = Path(path)
    digest = hashlib.sha1(path.read_bytes()).hexdigest()[:12]
    out = CACHE / f"{path.stem}-{digest}.obj"
    if out.exists():
        return out
    triangles = read_binary_stl(path)
    vertices, faces = np.unique(triangles.reshape(-1, 3), axis=0, return_inverse=True)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.reshape(-1, 3)]
    CACHE.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".partial")
    partial.write_text("\n".join(lines) + "\n")
    partial.replace(out)  # atomic: a concurrent session never reads half a file
    return out
