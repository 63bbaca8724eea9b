"""A headless picture of meshes, side by side (numpy + OpenCV, no OpenGL).

Each mesh is drawn from one virtual camera: dense surface samples projected with a
z-buffer (nearest wins), shaded by a headlight on the vertex normals (Lambert), tinted
by the fused IR colour; empty pixels white.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from acdc_edge.mapping.mesh import Mesh


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(4, 4) T_world_cam of a camera at ``eye`` looking at ``target`` (x right, y down,
    z forward; ``up`` is the world's up)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, -np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:  # looking straight along up
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def overview_pose(mesh: Mesh, T_first: np.ndarray, back: float = 1.5,
                  rise: float = 1.2) -> np.ndarray:
    """A camera behind and above the sequence's first pose, looking at the mesh's centre."""
    R, t = T_first[:3, :3], T_first[:3, 3]
    up = -R[:, 1]  # the camera's -y
    eye = t - back * R[:, 2] + rise * up
    centre = np.median(mesh.vertices, axis=0) if len(mesh.vertices) else t + R[:, 2]
    return look_at(eye, centre, up)


def _rotate(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    # (N, 3) @ R.T by columns: no BLAS threads fighting over a loaded CPU
    return p[:, :1] * R[:, 0] + p[:, 1:2] * R[:, 1] + p[:, 2:] * R[:, 2]


def render(mesh: Mesh, T_world_cam: np.ndarray, size: tuple[int, int] = (480, 640),
           focal: float | None = None, samples_per_px: float = 2.5) -> np.ndarray:
    """(H, W, 3) uint8 BGR picture of ``mesh`` from camera ``T_world_cam``."""
    h, w = size
    f = focal if focal is not None else 0.55 * w
    img = np.full((h, w, 3), 255, np.uint8)
    if len(mesh) == 0:
        return img
    normals = mesh.vertex_normals()
    # Dense samples: vertices plus the faces' interiors, coloured by their nearest vertex.
    n = int(samples_per_px * h * w)
    rng = np.random.default_rng(0)
    tri = mesh.triangles[rng.integers(0, len(mesh), n)]
    r1, r2 = np.sqrt(rng.random(n, np.float32)), rng.random(n, np.float32)
    bary = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], axis=1)  # uniform on a triangle
    pts = np.einsum("nk,nkd->nd", bary, mesh.vertices[tri])
    corner = tri[np.arange(n), np.argmax(bary, axis=1)]
    T = np.linalg.inv(T_world_cam)
    R, t = T[:3, :3].astype(np.float32), T[:3, 3].astype(np.float32)
    pc = _rotate(pts, R) + t
    nc = _rotate(normals[corner], R)
    front = pc[:, 2] > 0.05
    pc, nc, corner = pc[front], nc[front], corner[front]
    u = np.round(f * pc[:, 0] / pc[:, 2] + (w - 1) / 2).astype(np.int64)
    v = np.round(f * pc[:, 1] / pc[:, 2] + (h - 1) / 2).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, z, nc, corner = u[inside], v[inside], pc[inside, 2], nc[inside], corner[inside]
    ray = pc[inside] / np.linalg.norm(pc[inside], axis=1, keepdims=True)
    shade = np.clip(np.abs(np.sum(nc * ray, axis=1)), 0.15, 1.0)
    albedo = (mesh.colours[corner, 0] if mesh.colours is not None else np.full(len(z), 0.8))
    value = np.clip(255 * shade * (0.35 + 0.65 * albedo), 0, 255).astype(np.uint8)
    # Each sample covers a 2x2 block: no pinholes between samples.
    u = np.concatenate([u, u + 1, u, u + 1])
    v = np.concatenate([v, v, v + 1, v + 1])
    z, value = np.tile(z, 4), np.tile(value, 4)
    keep = (u < w) & (v < h)
    u, v, z, value = u[keep], v[keep], z[keep], value[keep]
    flat = v * w + u
    # one sort of (pixel, depth in 0.1 mm) keys: per pixel, the nearest sample first
    key = flat * (1 << 24) + np.minimum(z * 1e4, (1 << 24) - 1).astype(np.int64)
    order = np.argsort(key)
    sorted_flat = flat[order]
    first = np.ones(len(order), bool)
    first[1:] = sorted_flat[1:] != sorted_flat[:-1]
    pick = order[first]
    grey = np.full(h * w, 255, np.uint8)
    grey[flat[pick]] = value[pick]
    # warm tint so the surface reads as a surface against the white background
    img = cv2.merge([(grey * 0.85).astype(np.uint8), (grey * 0.93).astype(np.uint8), grey])
    return img.reshape(h, w, 3)


def side_by_side(panels: Sequence[tuple[str, np.ndarray]]) -> np.ndarray:
    """The panels in a row, each labelled at its top-left (black text)."""
    tiles = []
    for label, img in panels:
        t = img.copy()
        for k, line in enumerate(label.split("\n")):
            cv2.putText(t, line, (10, 26 + 24 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0),
                        1, cv2.LINE_AA)
        tiles.append(cv2.copyMakeBorder(t, 2, 2, 2, 2, cv2.BORDER_CONSTANT, value=(90, 90, 90)))
    return np.concatenate(tiles, axis=1)
