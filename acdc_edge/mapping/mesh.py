"""A triangle mesh as numpy arrays, its area-weighted sampling and its PLY file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Mesh:
    """Vertices (N, 3) float32 metres (world frame), triangles (M, 3) int32, vertex
    colours (N, 3) float32 0..1 (or None)."""

    vertices: np.ndarray
    triangles: np.ndarray
    colours: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.triangles)

    @property
    def area(self) -> float:
        """Total surface area, m^2."""
        return float(self._areas().sum())

    def _areas(self) -> np.ndarray:
        v = self.vertices.astype(np.float64)
        a, b, c = (v[self.triangles[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def vertex_normals(self) -> np.ndarray:
        """(N, 3) unit normals: the area-weighted sum of the faces around each vertex."""
        v = self.vertices.astype(np.float64)
        a, b, c = (v[self.triangles[:, k]] for k in range(3))
        face = np.cross(b - a, c - a)  # length = 2 x area: area weighting for free
        idx = self.triangles.ravel()  # each face adds to its three corners
        n = np.stack([np.bincount(idx, np.repeat(face[:, d], 3), minlength=len(v))
                      for d in range(3)], axis=1)
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return (n / np.where(norm > 0, norm, 1.0)).astype(np.float32)

    def sample(self, count: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """``count`` points (count, 3) uniformly on the surface (area-weighted triangles,
        uniform barycentric coordinates); none for an empty mesh."""
        if len(self) == 0 or count <= 0:
            return np.zeros((0, 3), np.float32)
        rng = rng if rng is not None else np.random.default_rng(0)
        areas = self._areas()
        tri = rng.choice(len(areas), size=count, p=areas / areas.sum())
        r1, r2 = rng.random(count), rng.random(count)
        s = np.sqrt(r1)
        w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
        v = self.vertices.astype(np.float64)[self.triangles[tri]]
        return np.einsum("nk,nkd->nd", w, v).astype(np.float32)

    def write_ply(self, path: str | Path) -> Path:
        """Binary PLY with vertex colours (uchar) when present."""
        path = Path(path)
        n, m = len(self.vertices), len(self.triangles)
        vfields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
        if self.colours is not None:
            vfields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        vert = np.empty(n, dtype=vfields)
        for k, name in enumerate("xyz"):
            vert[name] = self.vertices[:, k]
        if self.colours is not None:
            c = np.clip(np.round(self.colours * 255), 0, 255).astype(np.uint8)
            vert["red"], vert["green"], vert["blue"] = c[:, 0], c[:, 1], c[:, 2]
        faces = np.empty(m, dtype=[("n", "u1"), ("i", "<i4", (3,))])
        faces["n"], faces["i"] = 3, self.triangles
        props = "".join(f"property {'float' if t == '<f4' else 'uchar'} {nm}\n"
                        for nm, t in vfields)
        header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n{props}"
                  f"element face {m}\nproperty list uchar int vertex_indices\nend_header\n")
        with open(path, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(vert.tobytes())
            f.write(faces.tobytes())
        return path
