"""Coloured point clouds of depth maps as binary PLY files (numpy only).

Points are the back-projection X = z K^-1 (u, v, 1) of every pixel with depth, in the
left IR camera's frame (x right, y down, z forward, metres), coloured by the IR image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acdc_edge.calibration import StereoCalibration


def backproject(depth_m: np.ndarray, calib: StereoCalibration) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float32 points of the pixels with depth > 0 and their (N, 2) (row, col)."""
    d = np.asarray(depth_m, np.float32)
    if d.shape != (calib.height, calib.width):
        raise ValueError(f"depth must be ({calib.height}, {calib.width}), got {d.shape}")
    v, u = np.nonzero(np.isfinite(d) & (d > 0))
    z = d[v, u]
    pts = np.stack([(u - calib.cx) / calib.fx * z, (v - calib.cy) / calib.fy * z, z], axis=1)
    return pts.astype(np.float32), np.stack([v, u], axis=1)


def write_ply(path: str | Path, points: np.ndarray, colours: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY of (N, 3) float points with optional (N, 3) uint8 RGB."""
    path = Path(path)
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colours is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(len(pts), dtype=fields)
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if colours is not None:
        c = np.asarray(colours, np.uint8).reshape(-1, 3)
        rec["red"], rec["green"], rec["blue"] = c[:, 0], c[:, 1], c[:, 2]
    props = "".join(f"property {'float' if t == '<f4' else 'uchar'} {n}\n" for n, t in fields)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pts)}\n{props}"
              "end_header\n")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())
    return path


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read back a PLY written by :func:`write_ply`: (N, 3) points, (N, 3) colours."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    n = int(next(h for h in header if h.startswith("element vertex")).split()[-1])
    names = [h.split()[-1] for h in header if h.startswith("property")]
    fields = [(nm, "<f4" if nm in "xyz" else "u1") for nm in names]
    rec = np.frombuffer(data[end:], dtype=fields, count=n)
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1)
    cols = np.stack([rec["red"], rec["green"], rec["blue"]], axis=1) if "red" in names else None
    return pts, cols


def depth_cloud(path: str | Path, depth_m: np.ndarray, ir: np.ndarray,
                calib: StereoCalibration) -> Path:
    """Write the depth map's points coloured by the (H, W) uint8 IR image."""
    pts, rc = backproject(depth_m, calib)
    grey = np.asarray(ir, np.uint8)[rc[:, 0], rc[:, 1]]
    return write_ply(path, pts, np.repeat(grey[:, None], 3, axis=1))
