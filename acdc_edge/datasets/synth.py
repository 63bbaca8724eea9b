"""Simulated datasets on disk: many sequences, train/val/test splits by scene, previews.

``make_dataset`` is what ``acdc-edge synth`` runs and what training code calls to make
its data. Landmarks (seen_features/) and tracker poses (position_ssw/) come from a hook:
``landmarks=None`` writes none, ``"oracle"`` writes ground-truth stand-ins (corners of
the active frame with their GT depth, and the GT poses as the tracker's), and a callable
``landmarks(seq_dir: Path)`` runs after each sequence is written (the native tracker's
entry point fills both folders there).
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from acdc_edge.data import layout as L
from acdc_edge.data.writer import SequenceWriter, ensure_writable_dir
from acdc_edge.sim.camera import SimConfig, SimFrame, SimulatedD435i
from acdc_edge.viz import preview_sheet, write_preview

log = logging.getLogger(__name__)

LandmarkHook = Callable[[Path], None]


@dataclass
class DatasetSummary:
    """What :func:`make_dataset` wrote."""

    root: Path
    sequences: list[str]
    splits: dict[str, list[str]]
    scenes: dict[str, int]
    frames: int
    previews: list[Path] = field(default_factory=list)


def _scene_seed(seed: int, scene: int) -> int:
    return int(np.random.SeedSequence([int(seed), 0x5CE, int(scene)]).generate_state(1)[0])


def _sequence_seed(seed: int, seq: int) -> int:
    return int(np.random.SeedSequence([int(seed), 0x5E0, int(seq)]).generate_state(1)[0])


def split_scenes(
    n_scenes: int, seed: int, fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)
) -> dict[str, list[int]]:
    """Assign scene indices 0..n-1 to train/val/test (no scene in two splits).

    One scene: train only; two: train and val; three or more: each split gets >= 1.
    """
    order = np.random.default_rng([int(seed), 0x5B1]).permutation(n_scenes).tolist()
    if n_scenes == 1:
        return {"train": order, "val": [], "test": []}
    if n_scenes == 2:
        return {"train": order[:1], "val": order[1:], "test": []}
    n_val = max(1, int(round(fractions[1] * n_scenes)))
    n_test = max(1, int(round(fractions[2] * n_scenes)))
    n_train = n_scenes - n_val - n_test
    if n_train < 1:
        n_train, n_val, n_test = 1, 1, n_scenes - 2
    return {
        "train": sorted(order[:n_train]),
        "val": sorted(order[n_train : n_train + n_val]),
        "test": sorted(order[n_train + n_val :]),
    }


def oracle_landmarks(frame: SimFrame, rng: np.random.Generator, count: int = 250) -> np.ndarray:
    """Stand-in landmarks for an active frame: up to ``count`` corners of the IR image
    (dots removed by a 9x9 median) with their GT depth plus 1% noise, (N, 3) u, v, z."""
    img = cv2.medianBlur(frame.ir_left, 9 if frame.ir_left.shape[1] >= 400 else 5)
    corners = cv2.goodFeaturesToTrack(img, count, 0.01, max(frame.ir_left.shape[1] / 100, 3))
    if corners is None:
        return np.zeros((0, 3))
    uv = corners.reshape(-1, 2)
    ui = np.round(uv).astype(int)
    z = frame.gt_depth[ui[:, 1], ui[:, 0]].astype(np.float64)
    keep = (z > 0.3) & (z < 20.0)
    z = z * (1.0 + 0.01 * rng.standard_normal(len(z)))
    return np.column_stack([uv, z])[keep]


def _check_args(sequences: int, frames: int, width: int, height: int) -> None:
    if int(sequences) < 1:
        raise ValueError(f"sequences must be >= 1, got {sequences}")
    if int(frames) < 3:
        raise ValueError(f"frames must be >= 3, got {frames} (an ON, OFF, ON triplet at least)")
    if width < 16 or height < 16:
        raise ValueError(f"width, height must be >= 16 px, got {width}x{height}")


def write_sequence(
    cam: SimulatedD435i,
    root: Path,
    name: str,
    frames: int,
    landmarks: str | LandmarkHook | None = None,
    on_frame: Callable[[str, int], None] | None = None,
    preview: bool = False,
) -> Path | None:
    """Simulate ``frames`` frames of ``cam`` into ``root/name``; returns the preview path."""
    meta = {
        "source": "acdc_edge.sim",
        "seed": cam.config.seed,
        "scene": cam.scene.name,
        "trajectory": cam.trajectory.kind,
        "ambient": cam.ambient,
        **({"edge_holes_px": cam.config.depth.edge_spread,
            "edge_holes_window": cam.config.depth.edge_window}
           if cam.config.depth.edge_spread else {}),
        "imu_rate_hz": cam.config.imu_rate_hz,
        "landmarks": landmarks if isinstance(landmarks, str) else ("hook" if landmarks else None),
    }
    writer = SequenceWriter(root, name, cam.calibration, metadata=meta)
    rng = np.random.default_rng([cam.config.seed, 0x1A4])
    kept: dict[str, SimFrame] = {}
    ts, poses = [], []
    for f in cam.frames(frames):
        writer.add_frame(f)
        ts.append(f.timestamp_ns)
        poses.append(f.T_world_cam)
        if landmarks == "oracle" and f.emitter_on:
            writer.write_landmarks(f.timestamp_ns, oracle_landmarks(f, rng))
        if preview and len(kept) < 2:
            kept.setdefault("on" if f.emitter_on else "off", f)
        if on_frame is not None:
            on_frame(name, f.index)
    period = int(round(1e9 / cam.config.fps))
    writer.add_imu(cam.imu_between(ts[0], ts[-1] + period))
    if landmarks == "oracle":
        writer.write_trajectory(np.array(ts), np.stack(poses))
    seq_dir = writer.close()
    if callable(landmarks):
        landmarks(seq_dir)
    if preview and "on" in kept and "off" in kept:
        on, off = kept["on"], kept["off"]
        sheet = preview_sheet(
            on.ir_left, off.ir_left, on.depth * cam.calibration.depth_scale, on.gt_depth, name
        )
        out = ensure_writable_dir(root / L.PREVIEWS, "preview folder") / f"{name}.png"
        write_preview(out, sheet)
        return out
    return None


def existing_dataset(root: Path) -> list[Path]:
    """What of a dataset ``root`` already holds: its sequence folders (those with an
    ``ir0/``), splits.json and previews/."""
    if not root.is_dir():
        return []
    found = sorted(p for p in root.iterdir() if p.is_dir() and (p / "ir0").is_dir())
    found += [p for p in (root / L.SPLITS, root / L.PREVIEWS) if p.exists()]
    return found


def clear_dataset(root: Path, overwrite: bool) -> None:
    """Refuse (FileExistsError) or, with ``overwrite``, remove a dataset in ``root``."""
    found = existing_dataset(root)
    if not found:
        return
    if not overwrite:
        seqs = sum(1 for p in found if (p / "ir0").is_dir())
        raise FileExistsError(
            f"{root} already holds a dataset ({seqs} sequences); its sequences would be "
            "mixed into the new splits: pass --overwrite to replace it, or choose a new --out"
        )
    for p in found:
        log.info("removing %s", p)
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()


def make_dataset(
    out_dir: str | Path,
    sequences: int,
    frames: int,
    seed: int = 0,
    *,
    width: int = 848,
    height: int = 480,
    preview: bool = False,
    trajectories: tuple[str, ...] = ("handheld", "robot"),
    sequences_per_scene: int = 2,
    landmarks: str | LandmarkHook | None = None,
    on_frame: Callable[[str, int], None] | None = None,
    split_fractions: tuple[float, float, float] = (0.7, 0.15, 0.15),
    overwrite: bool = False,
    **config: object,
) -> DatasetSummary:
    """Simulate ``sequences`` sequences of ``frames`` frames into ``out_dir``.

    Sequence j shows scene j // sequences_per_scene (a procedural room) with trajectory
    kind trajectories[j % len(trajectories)]; it is named ``scene<k>_<kind>[_<j>]``.
    Scenes, not sequences, are split into train/val/test (``out_dir/splits.json``).

    Args:
        out_dir: dataset root (created).
        sequences: number of sequences, >= 1.
        frames: frames per sequence, >= 3 (frame 0 emitter ON, then alternating).
        seed: the same seed gives a byte-identical dataset.
        width, height: render size (the D435i calibration scaled to it).
        preview: write ``previews/<seq>.png`` sheets.
        landmarks: None, "oracle" or a callable ``hook(seq_dir)`` (see the module doc).
        on_frame: called with (sequence name, frame index) after each frame (progress).
        overwrite: replace a dataset already in ``out_dir`` (its sequences, splits.json
            and previews; nothing else there is touched). Without it such a folder is an
            error: old sequences would be mixed into the new splits.
        **config: further SimConfig fields (e.g. ambient=0.2), applied to every sequence.

    Raises:
        ValueError: bad counts or sizes. FileExistsError: ``out_dir`` already holds a
        dataset and ``overwrite`` is False. OSError: ``out_dir`` is not writable.
    """
    _check_args(sequences, frames, width, height)
    _check_dataset_args(sequences_per_scene, landmarks)
    clear_dataset(Path(out_dir), overwrite)
    root = ensure_writable_dir(Path(out_dir), "output directory")
    n_scenes = (int(sequences) + sequences_per_scene - 1) // sequences_per_scene
    names, scenes, previews = [], {}, []
    for j, (name, scene, kind) in enumerate(
            sequence_plan(int(sequences), sequences_per_scene, trajectories)):
        cfg = SimConfig(
            seed=_sequence_seed(seed, j),
            scene_seed=_scene_seed(seed, scene),
            trajectory=kind,
            width=width,
            height=height,
            **config,
        )
        log.info("sequence %s: scene %d, %s", name, scene, kind)
        p = write_sequence(
            SimulatedD435i(cfg), root, name, int(frames), landmarks, on_frame, preview
        )
        if p is not None:
            previews.append(p)
        names.append(name)
        scenes[name] = scene
    splits = write_splits(root, names, scenes, n_scenes, seed, split_fractions,
                          {"frames": int(frames), "size": [int(width), int(height)]})
    return DatasetSummary(root, names, splits, scenes, int(frames), previews)


def _check_dataset_args(sequences_per_scene: int, landmarks) -> None:
    if sequences_per_scene < 1:
        raise ValueError(f"sequences_per_scene must be >= 1, got {sequences_per_scene}")
    if isinstance(landmarks, str) and landmarks != "oracle":
        raise ValueError(f"landmarks must be None, 'oracle' or a callable, got {landmarks!r}")


def sequence_plan(sequences: int, sequences_per_scene: int,
                  trajectories: tuple[str, ...]) -> list[tuple[str, int, str]]:
    """(name, scene, trajectory kind) of each sequence: sequence j shows scene
    j // sequences_per_scene with trajectory kind trajectories[j % len(trajectories)],
    named ``scene<k>_<kind>``, with ``_<j>`` when that name is taken already."""
    plan, taken = [], set()
    for j in range(sequences):
        scene = j // sequences_per_scene
        kind = trajectories[j % len(trajectories)]
        name = f"scene{scene:03d}_{kind}"
        if name in taken:
            name = f"{name}_{j:03d}"
        taken.add(name)
        plan.append((name, scene, kind))
    return plan


def write_splits(root: Path, names: list[str], scenes: dict[str, int], n_scenes: int,
                 seed: int, split_fractions: tuple[float, float, float],
                 metadata: dict) -> dict[str, list[str]]:
    """The scenes split into train/val/test (:func:`split_scenes`), written with the
    seed and ``metadata`` to ``root/splits.json``; returns {split: sequence names}."""
    by_scene = split_scenes(n_scenes, seed, split_fractions)
    splits = {k: [n for n in names if scenes[n] in v] for k, v in by_scene.items()}
    info = {**splits, "scenes": scenes, "seed": int(seed), **metadata}
    (root / L.SPLITS).write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    return splits
