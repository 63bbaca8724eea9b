"""A shared check for the tests of model heads: torch, the fast graph and onnxruntime agree."""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import torch

from acdc_export.onnx import export as E


def assert_moves_only_the_holes(answer: torch.Tensor, base: torch.Tensor, frame,
                                 at_least: float) -> None:
    """``answer`` and ``base`` (B, 1, H, W depth) agree where ``frame``'s sensor depth is in
    the model's range (0.3-20 m, kept), and differ by more than ``at_least`` metres
    somewhere in its holes."""
    ok = torch.from_numpy((frame.depth >= 0.3) & (frame.depth <= 20))
    assert float((answer[0, 0] - base[0, 0]).abs()[~ok].max()) > at_least
    torch.testing.assert_close(answer[0, 0][ok], base[0, 0][ok])


def assert_torch_fast_onnx_parity(model, frame) -> tuple[torch.Tensor, ...]:
    """``model`` (eval, ``with_confidence``) on ``frame`` (onnx.frames.Frame) through torch,
    ``FastAcdcNet`` and onnxruntime (the fast graph at the frame's size): the fast graph
    within 1e-4 m of torch, onnxruntime within the export's parity tolerance. Returns
    torch's (depth, confidence)."""
    from acdc_export.onnx.fast_graph import FastAcdcNet

    with torch.no_grad():
        ref = model(*frame.tensors())
        fast = FastAcdcNet(model)(*frame.tensors())
    for a, b in zip(ref, fast, strict=True):
        torch.testing.assert_close(b, a, atol=1e-4, rtol=1e-5)
    proto = E.to_onnx(model, frame.ir.shape, graph="fast")
    assert [o.name for o in proto.graph.output] == ["depth_out", "confidence_out"]
    sess = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    for g, r in zip(sess.run(None, frame.feeds()), ref, strict=True):
        assert float(np.max(np.abs(g - frame.in_window(r.numpy())))) <= E.PARITY_TOL_M
    return ref
