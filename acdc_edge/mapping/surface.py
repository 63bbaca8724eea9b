"""Accuracy and completeness of a reconstructed surface against a reference surface.

Both surfaces are sampled uniformly (area-weighted) with the same density; then, with
d(p, S) the distance from p to the nearest sample of S:

- accuracy = mean over reconstruction samples of d(p, reference), metres
- completion = mean over reference samples of d(q, reconstruction), metres
- chamfer = (accuracy + completion) / 2 (the Chamfer-L1 of NICE-SLAM and others)
- completeness@t = share of the reference within t of the reconstruction (t = 2, 5 cm):
  how much of the true surface the map holds
- precision@t = share of the reconstruction within t of the reference
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from acdc_edge.mapping.mesh import Mesh

THRESHOLDS = (0.02, 0.05)


@dataclass(frozen=True)
class SurfaceMetrics:
    """See the module docstring; shares in 0..1, distances in metres."""

    accuracy: float
    completion: float
    chamfer: float
    completeness_2cm: float
    completeness_5cm: float
    precision_2cm: float
    precision_5cm: float
    area_m2: float
    triangles: int

    def as_dict(self) -> dict:
        return asdict(self)


def nearest_distances(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(N,) distance from each point to its nearest reference point (Open3D's KD-tree)."""
    from acdc_edge.mapping.tsdf import import_open3d

    o3d = import_open3d()
    if len(reference) == 0:
        return np.full(len(points), np.inf)
    if len(points) == 0:
        return np.zeros(0)
    a = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    b = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(reference, np.float64)))
    return np.asarray(a.compute_point_cloud_distance(b))


def surface_metrics(
    mesh: Mesh, reference: Mesh, density: float = 4000.0, max_samples: int = 400_000,
    seed: int = 0,
) -> SurfaceMetrics:
    """Compare ``mesh`` with ``reference`` at ``density`` samples per m^2 of each surface
    (at most ``max_samples`` each); an empty mesh has accuracy NaN and completeness 0."""
    rng = np.random.default_rng(seed)
    n_ref = int(min(max_samples, max(1000, density * reference.area)))
    ref = reference.sample(n_ref, rng)
    n_rec = int(min(max_samples, max(1000, density * mesh.area))) if len(mesh) else 0
    rec = mesh.sample(n_rec, rng)
    to_ref = nearest_distances(rec, ref)
    to_rec = nearest_distances(ref, rec)
    acc = float(np.mean(to_ref)) if len(to_ref) else float("nan")
    comp = float(np.mean(to_rec)) if len(rec) else float("inf")
    share = {t: float(np.mean(to_rec <= t)) if len(rec) else 0.0 for t in THRESHOLDS}
    prec = {t: float(np.mean(to_ref <= t)) if len(rec) else float("nan") for t in THRESHOLDS}
    return SurfaceMetrics(acc, comp, (acc + comp) / 2, share[0.02], share[0.05], prec[0.02],
                          prec[0.05], mesh.area if len(mesh) else 0.0, len(mesh))
