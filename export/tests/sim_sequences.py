"""In-memory simulator sequences with the ``acdc_edge.data.Sequence`` interface.

Tests render a few frames of the simulated D435i at a tiny size straight into memory;
the 'tracker' poses and landmarks are ground truth here (the tracker is tested apart).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from acdc_edge.sim import SimConfig, SimulatedD435i


class SimSequence:
    def __init__(self, seed: int, frames: int, width: int = 128, height: int = 96,
                 landmarks: int = 60):
        cam = SimulatedD435i(SimConfig(seed=seed, width=width, height=height))
        self.root = f"sim:{seed}"
        self.frames = list(cam.frames(frames))
        self.calibration = cam.calibration
        self.gt_poses = np.stack([f.T_world_cam for f in self.frames])
        self.poses = self.gt_poses
        self.emitter_on = np.array([f.emitter_on for f in self.frames])
        self.active_indices = np.flatnonzero(self.emitter_on)
        self.passive_indices = np.flatnonzero(~self.emitter_on)
        self.timestamps = np.array([f.timestamp_ns for f in self.frames], dtype=np.int64)
        self._landmarks = landmarks
        self._seed = seed

    def __len__(self) -> int:
        return len(self.frames)

    def ir0(self, i):
        return self.frames[i].ir_left

    def ir1(self, i):
        return self.frames[i].ir_right

    def depth0(self, i):
        return self.frames[i].depth

    def gt_depth(self, i):
        return self.frames[i].gt_depth

    def landmarks(self, i):
        gt = self.frames[i].gt_depth
        v, u = np.nonzero(gt > 0)
        pick = np.random.default_rng([self._seed, i]).choice(len(u), self._landmarks, False)
        return np.column_stack([u[pick], v[pick], gt[v[pick], u[pick]]]).astype(np.float64)


@lru_cache(maxsize=8)
def sim_sequence(seed: int, frames: int = 24, width: int = 128, height: int = 96) -> SimSequence:
    return SimSequence(seed, frames, width, height)
