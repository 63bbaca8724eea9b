"""The graph contract between the exported ONNX model and the runtime: one place for its
names, versions and card keys, imported by the runtime (``acdc_edge.runtime.session``) and by
the export side (``acdc_export``), so the two cannot drift.

Version 2 (what the export writes): inputs ``ir`` uint8 (1, 1, H, W), ``depth`` uint16
(1, 1, H, W) in depth units, ``depth_scale`` float32 (metres per unit, broadcast),
``sparse`` float32 (1, 1, H, W) metres, ``window`` int64 (4,) ``[top, left, height,
width]``; outputs ``depth_out`` float32 (1, 1, height, width) metres and, optionally,
``confidence_out`` float32 (1, 1, height, width) in [0, 1]. A graph with the confidence
output may also hold ``with_confidence``, a bool (1,) initializer that is an input too
(an overridable default, True; onnxruntime lists it under
``get_overridable_initializers``, not ``get_inputs``): fed False, the graph skips the
confidence's own operators (an ``If``) and ``confidence_out`` is a (1, 1, 1, 1) zero,
while ``depth_out`` is the same bit for bit. A caller that never feeds it gets both
outputs in full, as from a graph without it. Version 1 (still run):
float32 ``ir``, ``depth``, ``sparse`` (1, 1, H, W) -> ``depth_out`` (1, 1, H, W).

The model card lives in the graph's metadata_props as ``acdc.<field>`` = JSON text.
"""

from __future__ import annotations

CONTRACT_VERSION = 2  # the contract the export writes; the runtime also runs version 1
# per contract version: the graph's inputs (name, onnxruntime type), in feed order
CONTRACT_INPUTS = {
    1: (("ir", "tensor(float)"), ("depth", "tensor(float)"), ("sparse", "tensor(float)")),
    2: (("ir", "tensor(uint8)"), ("depth", "tensor(uint16)"), ("depth_scale", "tensor(float)"),
        ("sparse", "tensor(float)"), ("window", "tensor(int64)")),
}
INPUT_NAMES = tuple(name for name, _ in CONTRACT_INPUTS[CONTRACT_VERSION])
NETWORK_INPUTS = tuple(name for name, _ in CONTRACT_INPUTS[1])  # the network's own graph
OUTPUT_NAME = "depth_out"
CONFIDENCE_NAME = "confidence_out"  # optional second output
CONFIDENCE_SWITCH = "with_confidence"  # optional: False skips the confidence
CARD_PREFIX = "acdc."
SIZE_MULTIPLE = 32  # the network's stride: a fixed input size is a multiple of it
