"""STL to OBJ conversion with normals, for meshes Drake can render.

Drake's renderers need OBJ (or glTF) with vertex normals ("OBJ has no normals" otherwise);
the Menagerie 2F-85 ships STL only.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from mirage_drake.core.errors import ModelError
from mirage_drake.models.asset_cache import write_atomically


def read_stl(path: Path) -> np.ndarray:
    """Reads a binary or ASCII STL file.

    Returns:
        Triangles as an (n, 3, 3) float array of vertex positions (file units).
    """
    data = Path(path).read_bytes()
    if len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if 84 + 50 * count == len(data):
            record = np.dtype(
                [("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attr", "<u2")]
            )
            return np.frombuffer(data, dtype=record, count=count, offset=84)["vertices"].astype(
                float
            )
    text = data.decode("ascii", errors="replace")
    vertices = [
        [float(x) for x in line.split()[1:4]]
        for line in text.splitlines()
        if line.strip().startswith("vertex")
    ]
    if not vertices or len(vertices) % 3:
        raise ModelError(f"{path} is neither a binary nor an ASCII STL file.")
    return np.asarray(vertices, dtype=float).reshape(-1, 3, 3)


def triangles_to_obj(triangles: np.ndarray, scale: float = 1.0) -> str:
    """Formats triangles as OBJ text with shared vertices and one normal per face.

    Face normals (not averaged ones) keep the CAD edges of the gripper sharp.
    """
    triangles = np.asarray(triangles, dtype=float) * scale
    vertices, index = np.unique(triangles.reshape(-1, 3), axis=0, return_inverse=True)
    faces = index.reshape(-1, 3)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    keep = lengths > 1e-18  # Degenerate triangles have no normal; drop them.
    faces, normals = faces[keep], normals[keep] / lengths[keep, None]
    lines = [f"v {x:.7g} {y:.7g} {z:.7g}" for x, y, z in vertices]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in normals]
    lines += [
        f"f {a + 1}//{n + 1} {b + 1}//{n + 1} {c + 1}//{n + 1}"
        for n, (a, b, c) in enumerate(faces)
    ]
    return "\n".join(lines) + "\n"


def convert_stl_to_obj(stl_path: Path, obj_path: Path, scale: float = 1.0) -> Path:
    """Writes ``obj_path`` from ``stl_path`` unless it exists already; returns it."""
    obj_path = Path(obj_path)
    if not obj_path.exists():
        write_atomically(obj_path, triangles_to_obj(read_stl(Path(stl_path)), scale))
    return obj_path
