"""The raw-input stage of the graph contract (version 2): the network graph wrapped so it
takes the camera's own arrays and returns the caller's window.

The network (:mod:`acdc_export.onnx.fast_graph`, exported at a fixed H x W or with symbolic
H, W) takes float32 IR 0..255 and depth in metres. Converting a camera frame into such
buffers in numpy costs the runtime two full-frame passes with a dtype change a call (the
slow kind of numpy loop, on caches the network has just emptied), and cropping the
answer back to an 848-wide frame a third, into fresh memory (measured: ~1 ms of the
runtime's overhead). :func:`raw_input_graph` puts the conversions and the crop in the
graph, where onnxruntime runs them beside the first and last layers:

- ``ir`` (1, 1, H, W) uint8: the raw IR, the frame centred and edge-replicated to the
  model's size by the runtime (a same-dtype copy; none when the frame has that size);
- ``depth`` uint16 x ``depth_scale`` float32 (broadcast) = the depth in metres: z16
  units (0 in the border) with a (1, 1, 1, 1) scale, or, for depth already in metres, a
  (1, 1, 1, 1) depth of 1 with the (1, 1, H, W) metres as ``depth_scale``;
- ``sparse`` (1, 1, H, W) float32 metres (the landmarks, rasterised at model pixels);
- ``window`` (4,) int64 ``[top, left, height, width]``: the caller's frame inside the
  model's; the answer ``depth_out`` is that window, (1, 1, height, width) float32 metres
  (one Slice, into onnxruntime's arena: no page faults on a fresh array per call).

With the confidence output, the operators that only it needs (its reach, agreement,
upsampling and window: about a tenth of the graph's nodes and of its time) run inside an
``If`` on ``with_confidence``, a bool initializer the caller may override
(:func:`confidence_on_demand`): onnxruntime runs every node of a graph whichever outputs
are asked for, so the runtime feeds False when the caller does not want the confidence,
and the depth costs what a graph without it costs.

The centring and padding stay in the runtime, on the raw dtypes: a frame of the model's
size needs none (the session reads the caller's own arrays), and onnxruntime has no
uint16 Pad, so padding in the graph would pad float32 after the conversion (more memory
traffic than a same-dtype copy, measured slower). A fixed network keeps its static
shapes: the product depth x scale is reshaped to the constant (1, 1, H, W) it was
exported at.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from acdc_edge.contract import CONFIDENCE_NAME, CONFIDENCE_SWITCH, OUTPUT_NAME

_PREFIX = "net/"  # the wrapped network's own input / output names


def raw_input_graph(net: onnx.ModelProto) -> onnx.ModelProto:
    """``net`` (contract 1: inputs ``ir``, ``depth``, ``sparse`` float32 (1, 1, H, W),
    output ``depth_out``, H and W fixed or symbolic) wrapped into the raw-input graph of
    this module's docstring. Returns a new model; ``net`` is untouched."""
    model = onnx.ModelProto()
    model.CopyFrom(net)
    graph = model.graph
    inputs = {i.name: i for i in graph.input}
    outputs = [o.name for o in graph.output]
    if set(inputs) != {"ir", "depth", "sparse"} or outputs not in ([OUTPUT_NAME],
                                                                  [OUTPUT_NAME, CONFIDENCE_NAME]):
        raise ValueError(f"not a contract-1 network graph: inputs {sorted(inputs)}, "
                         f"outputs {outputs}")
    dims = [d.dim_value if d.HasField("dim_value") else d.dim_param
            for d in inputs["ir"].type.tensor_type.shape.dim]
    fixed = all(isinstance(d, int) and d > 0 for d in dims)
    _rename(graph, {n: _PREFIX + n for n in ("ir", "depth", *outputs)})
    del graph.input[:]
    del graph.output[:]
    graph.input.extend([
        helper.make_tensor_value_info("ir", TensorProto.UINT8, dims),
        helper.make_tensor_value_info("depth", TensorProto.UINT16, [1, 1, "depth_h", "depth_w"]),
        helper.make_tensor_value_info("depth_scale", TensorProto.FLOAT,
                                      [1, 1, "scale_h", "scale_w"]),
        helper.make_tensor_value_info("sparse", TensorProto.FLOAT, dims),
        helper.make_tensor_value_info("window", TensorProto.INT64, [4]),
    ])
    graph.output.extend(
        helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, 1, "h", "w"])
        for name in outputs
    )
    consts = {
        "raw/0": np.array([0], np.int64),
        "raw/2": np.array([2], np.int64),
        "raw/4": np.array([4], np.int64),
        "raw/axes": np.array([2, 3], np.int64),
    }
    n = helper.make_node
    depth_m = _PREFIX + "depth" if not fixed else "raw/depth_m"
    pre = [
        n("Cast", ["ir"], [_PREFIX + "ir"], to=TensorProto.FLOAT),
        n("Cast", ["depth"], ["raw/depth_float"], to=TensorProto.FLOAT),
        n("Mul", ["raw/depth_float", "depth_scale"], [depth_m]),
    ]
    if fixed:  # the network's static shapes (a Reshape is an alias in onnxruntime)
        consts["raw/shape"] = np.array(dims, np.int64)
        pre.append(n("Reshape", [depth_m, "raw/shape"], [_PREFIX + "depth"]))
    post = [
        n("Slice", ["window", "raw/0", "raw/2"], ["raw/start"]),
        n("Slice", ["window", "raw/2", "raw/4"], ["raw/size"]),
        n("Add", ["raw/start", "raw/size"], ["raw/end"]),
    ] + [n("Slice", [_PREFIX + name, "raw/start", "raw/end", "raw/axes"], [name])
         for name in outputs]
    graph.initializer.extend(numpy_helper.from_array(v, k) for k, v in consts.items())
    body = list(graph.node)
    del graph.node[:]
    graph.node.extend(pre + body + post)
    if CONFIDENCE_NAME in outputs:
        confidence_on_demand(graph)
    onnx.checker.check_model(model)
    return model


def confidence_on_demand(graph: onnx.GraphProto) -> int:
    """Moves the nodes that only ``confidence_out`` needs into the then-branch of an
    ``If`` on a new bool (1,) input ``with_confidence`` whose initializer (True) is its
    default; the else-branch answers a (1, 1, 1, 1) zero. The nodes keep their order and
    read the values of the graph around them (an ``If``'s branches see the outer scope),
    so with the switch on the outputs are the same bit for bit, and ``depth_out`` is
    with it off. Returns the number of nodes moved. ValueError for a graph without both
    outputs or that holds the switch already."""
    names = [o.name for o in graph.output]
    if OUTPUT_NAME not in names or CONFIDENCE_NAME not in names:
        raise ValueError(f"confidence_on_demand needs the outputs {OUTPUT_NAME!r} and "
                         f"{CONFIDENCE_NAME!r}, got {names}")
    if any(i.name == CONFIDENCE_SWITCH for i in graph.input):
        raise ValueError(f"the graph has an input {CONFIDENCE_SWITCH!r} already")
    nodes = list(graph.node)
    own_ids = _needed(nodes, CONFIDENCE_NAME) - _needed(nodes, OUTPUT_NAME)
    own = [x for i, x in enumerate(nodes) if i in own_ids]
    inner = CONFIDENCE_NAME + "/then"
    for node in own:
        node.output[:] = [inner if x == CONFIDENCE_NAME else x for x in node.output]
    n = helper.make_node
    then_branch = helper.make_graph(
        own, "confidence", [], [helper.make_tensor_value_info(inner, TensorProto.FLOAT, None)])
    skipped = CONFIDENCE_NAME + "/skipped"
    zero = helper.make_tensor("zero", TensorProto.FLOAT, [1, 1, 1, 1], [0.0])
    else_branch = helper.make_graph(
        [n("Constant", [], [skipped], value=zero)], "no_confidence", [],
        [helper.make_tensor_value_info(skipped, TensorProto.FLOAT, None)])
    kept = [x for i, x in enumerate(nodes) if i not in own_ids]
    del graph.node[:]
    graph.node.extend(kept + [n("If", [CONFIDENCE_SWITCH], [CONFIDENCE_NAME],
                                name="confidence_on_demand", then_branch=then_branch,
                                else_branch=else_branch)])
    graph.input.append(helper.make_tensor_value_info(CONFIDENCE_SWITCH, TensorProto.BOOL, [1]))
    graph.initializer.append(numpy_helper.from_array(np.array([True]), CONFIDENCE_SWITCH))
    return len(own)


def _needed(nodes: list, output: str) -> set[int]:
    """The indices in ``nodes`` of those ``output`` depends on (its producer and
    theirs)."""
    producer = {o: i for i, node in enumerate(nodes) for o in node.output}
    seen: set[int] = set()
    stack = [output]
    while stack:
        i = producer.get(stack.pop())
        if i is not None and i not in seen:
            seen.add(i)
            stack.extend(nodes[i].input)
    return seen


def _rename(graph: onnx.GraphProto, names: dict[str, str]) -> None:
    """Rename values: every node's uses of them and their value_info."""
    for node in graph.node:
        node.input[:] = [names.get(x, x) for x in node.input]
        node.output[:] = [names.get(x, x) for x in node.output]
    for vi in graph.value_info:
        vi.name = names.get(vi.name, vi.name)
