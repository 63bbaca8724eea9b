"""Maps of one sequence from each method's depth, measured against the ground truth.

For every active frame of the sequence each method's depth (the raw sensor, a
completion) is fused with the sequence's poses (the tracker's by default: what a robot
has); the reference is the ground-truth depth fused with the ground-truth poses. The
tracker's world frame is its own, so its trajectory is first aligned to the ground
truth by the rigid transform that best maps its camera frames, positions and
orientations, onto the true ones (Umeyama 1991 on points along each camera's axes, no
scale: the stereo tracker is metric); the remaining position and rotation errors are
reported as the trajectory's ATE. Each map is then compared with the reference
(acdc_edge.mapping.surface) and drawn beside it from one viewpoint
(acdc_edge.mapping.render), as the paper's Fig. 1.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acdc_edge.data import Sequence as DataSequence
from acdc_edge.data.poses import rotation_angles_deg
from acdc_edge.eval.methods import EvalFrame, build_method, check_names
from acdc_edge.mapping.mesh import Mesh
from acdc_edge.mapping.render import overview_pose, render, side_by_side
from acdc_edge.mapping.surface import SurfaceMetrics, surface_metrics
from acdc_edge.mapping.tsdf import TsdfConfig, TsdfFusion

log = logging.getLogger(__name__)

# how far along each camera axis the alignment's points lie: the depth of the surfaces a
# D435i maps (0.3-3 m), so a rotation error weighs as the map error it makes there
AXIS_REACH_M = 1.0


@dataclass
class MapComparison:
    """Meshes per method and of the ground truth, their metrics, the frames fused."""

    sequence: str
    meshes: dict[str, Mesh]
    reference: Mesh
    metrics: dict[str, SurfaceMetrics]
    frames: int
    skipped: int
    view: np.ndarray  # (4, 4) T_world_cam of the render
    ate_rmse: float = 0.0  # metres, the fused poses against the ground truth after alignment
    ate_deg: float = 0.0  # degrees, RMS rotation error of the fused poses after alignment

    def picture(self, size: tuple[int, int] = (360, 480)) -> np.ndarray:
        """Each method's map and the reference side by side (BGR uint8)."""
        panels = []
        for name, mesh in self.meshes.items():
            m = self.metrics[name]
            panels.append((f"{name}\nwithin 5 cm {100 * m.completeness_5cm:.0f}% of GT, "
                           f"chamfer {100 * m.chamfer:.1f} cm", render(mesh, self.view, size)))
        panels.append(("ground truth", render(self.reference, self.view, size)))
        return side_by_side(panels)


def _poses(seq: DataSequence, which: str) -> np.ndarray:
    if which not in ("tracker", "gt"):
        raise ValueError(f"poses must be 'tracker' or 'gt', got {which!r}")
    poses = seq.poses if which == "tracker" else seq.gt_poses
    if poses is None:
        where = "position_ssw/ (run the tracker, or --poses gt)" if which == "tracker" \
            else "state_groundtruth_estimate0/"
        raise ValueError(f"{seq.path}: no {which} poses ({where})")
    return poses


def align_trajectory(T_est: np.ndarray, T_gt: np.ndarray, reach: float = AXIS_REACH_M
                     ) -> np.ndarray:
    """(4, 4) rigid A that best maps the estimated camera frames onto the true ones, over
    the frames where both poses are finite: Umeyama's closed form (scale 1) on each
    frame's centre and the three points ``reach`` metres along its camera axes, so the
    rotations are aligned as well as the positions. (The positions alone leave the
    rotation free about a short, nearly straight path, and the map fused with such an
    alignment is tilted.) The identity when no frame has both poses."""
    ok = np.isfinite(T_est).all(axis=(1, 2)) & np.isfinite(T_gt).all(axis=(1, 2))
    if not ok.any():
        return np.eye(4)
    p, q = _frame_points(T_est[ok], reach), _frame_points(T_gt[ok], reach)
    mp, mq = p.mean(0), q.mean(0)
    U, _, Vt = np.linalg.svd((q - mq).T @ (p - mp))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    A = np.eye(4)
    A[:3, :3] = U @ D @ Vt
    A[:3, 3] = mq - A[:3, :3] @ mp
    return A


def _frame_points(T: np.ndarray, reach: float) -> np.ndarray:
    """(4N, 3): each (4, 4) pose's centre and the points ``reach`` m along its x, y, z."""
    centres = T[:, :3, 3]
    tips = centres[:, None, :] + reach * np.swapaxes(T[:, :3, :3], 1, 2)  # rows: axes
    return np.concatenate([centres, tips.reshape(-1, 3)])


def trajectory_errors(T_est: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    """RMS position error (m) and RMS rotation error (degrees) of aligned poses over the
    frames where both are finite (NaN when none is)."""
    pos = np.linalg.norm(T_est[:, :3, 3] - T_gt[:, :3, 3], axis=1)
    rot = rotation_angles_deg(T_est[:, :3, :3], T_gt[:, :3, :3])
    ok = np.isfinite(pos) & np.isfinite(rot)
    if not ok.any():
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(pos[ok] ** 2))), float(np.sqrt(np.mean(rot[ok] ** 2)))


def compare_maps(
    seq_dir: str | Path,
    methods: Sequence[str] = ("sensor", "acdc"),
    model: str | None = None,
    config: TsdfConfig | None = None,
    poses: str = "tracker",
    max_frames: int | None = None,
    on_frame: Callable[[], None] | None = None,
) -> MapComparison:
    """Fuse each method's depth and the ground truth of one sequence; measure; frame."""
    names = check_names(methods)
    seq = DataSequence.open(seq_dir)
    calib = seq.calibration
    T_used, T_gt = _poses(seq, poses), _poses(seq, "gt")
    active = [int(i) for i in seq.active_indices[:max_frames]]
    T_used = align_trajectory(T_used[active], T_gt[active])[None] @ T_used
    ate, ate_deg = trajectory_errors(T_used[active], T_gt[active])
    runners = {n: build_method(n, calib, model) for n in names}
    needs_right = any(m.needs_right for m in runners.values())
    fusions = {n: TsdfFusion(calib, config) for n in names}
    reference = TsdfFusion(calib, config)
    scale = np.float32(calib.depth_scale)
    no_gt = 0
    for i in active:
        gt = seq.gt_depth(i)
        ir = seq.ir0(i)
        if gt is None:
            no_gt += 1
        else:
            reference.integrate(gt, ir, T_gt[i])
        frame = EvalFrame(ir, seq.ir1(i) if needs_right else None,
                          seq.depth0(i).astype(np.float32) * scale, seq.landmarks(i), calib)
        for name, run in runners.items():
            fusions[name].integrate(run(frame), ir, T_used[i])
        if on_frame is not None:
            on_frame()
    ref = reference.mesh()
    if len(ref) == 0:
        raise ValueError(f"{seq.path}: no ground-truth surface to compare with "
                         f"({no_gt} of {len(active)} active frames have no GT depth)")
    meshes = {n: f.mesh() for n, f in fusions.items()}
    metrics = {n: surface_metrics(m, ref) for n, m in meshes.items()}
    skipped = max(f.skipped for f in fusions.values())
    if skipped:
        log.warning("%s: %d active frames without a %s pose were not fused", seq.name,
                    skipped, poses)
    first = next((T_gt[i] for i in active if np.isfinite(T_gt[i]).all()), np.eye(4))
    return MapComparison(seq.name, meshes, ref, metrics, len(active) - skipped, skipped,
                         overview_pose(ref, first), ate, ate_deg)


def markdown_map_table(cmp: MapComparison) -> str:
    """The map metrics per method as a Markdown table."""
    lines = [f"Map of {cmp.sequence}: {cmp.frames} active frames fused ({cmp.skipped} "
             f"without a pose), pose ATE {100 * cmp.ate_rmse:.1f} cm, "
             f"{cmp.ate_deg:.2f} deg after alignment; "
             "reference = ground-truth depth fused with ground-truth poses.", "",
             "| Method | Chamfer [cm] | Accuracy [cm] | Completion [cm] | GT within 2 cm | "
             "GT within 5 cm | Map within 2 cm | Map within 5 cm | Triangles |",
             "|:--|--:|--:|--:|--:|--:|--:|--:|--:|"]
    def cm(x: float) -> str:
        return f"{100 * x:.2f}" if np.isfinite(x) else "–"

    def pct(x: float) -> str:
        return f"{100 * x:.1f}%" if np.isfinite(x) else "–"

    for name, m in cmp.metrics.items():
        lines.append(
            f"| {name} | {cm(m.chamfer)} | {cm(m.accuracy)} | {cm(m.completion)} | "
            f"{pct(m.completeness_2cm)} | {pct(m.completeness_5cm)} | "
            f"{pct(m.precision_2cm)} | {pct(m.precision_5cm)} | {m.triangles} |")
    return "\n".join(lines) + "\n"
