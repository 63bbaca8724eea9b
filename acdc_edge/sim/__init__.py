"""The simulated interleaved D435i (scenes, dot pattern, SGM depth, IMU) and datasets.

Public names: :class:`SimulatedD435i`, :class:`SimConfig`, :class:`SimFrame`,
:func:`make_dataset`; the scene, trajectory and model pieces live in their modules.
"""

from __future__ import annotations

from acdc_edge.sim.camera import SimConfig, SimFrame, SimulatedD435i

__all__ = ["SimConfig", "SimFrame", "SimulatedD435i", "make_dataset"]


def __getattr__(name: str):
    if name == "make_dataset":
        from acdc_edge.sim.dataset import make_dataset

        return make_dataset
    raise AttributeError(f"module 'acdc_edge.sim' has no attribute {name!r}")
