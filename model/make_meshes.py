"""Write the <visual> meshes of humanoid.urdf from its <tracker:cone> elements.

The URDF's cone parameters are the source of truth; this script turns each cone into a closed
triangle mesh (binary STL, in the cone frame, metres) at ``meshes/<link>.stl``, which the
URDF's <visual> elements reference with the cone's placement as their origin. Run it after
editing the cones:

    python model/make_meshes.py [path/to/humanoid.urdf]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

N_THETA = 48  # vertices around each end ellipse


def write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a binary STL of a triangle mesh (vertices (V, 3), faces (F, 3))."""
    tri = vertices[faces].astype(np.float32)  # (F, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    record = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record["n"], record["v"] = normals, tri
    with open(path, "wb") as f:
        f.write(b"tracker cone mesh".ljust(80, b" "))
        f.write(np.uint32(len(faces)).tobytes())
        f.write(record.tobytes())


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a binary STL: (F, 3, 3) triangle vertices and (F, 3) normals, float32."""
    data = Path(path).read_bytes()
    n = int(np.frombuffer(data, "<u4", 1, 80)[0])
    dtype = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record = np.frombuffer(data, dtype, n, 84)
    return record["v"].copy(), record["n"].copy()


def main(urdf: Path) -> None:
    from tracker.body.urdf import read_urdf

    desc = read_urdf(urdf)
    out = urdf.parent / "meshes"
    out.mkdir(exist_ok=True)
    for cone in desc.cones:
        vertices, faces = cone.shape.mesh(N_THETA)
        write_stl(out / f"{cone.link}.stl", vertices, faces)
    print(f"wrote {len(desc.cones)} meshes to {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent / "humanoid.urdf")
