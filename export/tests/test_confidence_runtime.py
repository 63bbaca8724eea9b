"""The confidence output end to end: exported by acdc_export, run by AcdcRuntime, written
by the sink; a model without it still loads and says so; its operators run only when the
confidence is asked for."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from acdc_edge import AcdcRuntime
from acdc_edge.contract import CONFIDENCE_NAME, CONFIDENCE_SWITCH, INPUT_NAMES, OUTPUT_NAME
from acdc_edge.frames import CompletedFrame, StreamFrame
from acdc_edge.stream.sinks import ConfidencePngSink
from acdc_export.model import AcdcNet
from acdc_export.onnx import export as E
from acdc_export.onnx.frames import synthetic_frames

SIZE = (96, 160)
LITE_NET = {"backbone": "lite", "prior": "pushpull", "net_scale": 0.5,
            "residual_gate": "holes", "prior_resolution": "net", "prior_relax": [6, 1, 3],
            "guide": {"iterations": [4, 2], "floor": 1e-3, "init": 0.25}}


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("confidence")
    model = AcdcNet(LITE_NET).eval()
    frames = synthetic_frames(1, SIZE)
    with_conf = E.export_onnx(model, folder / "with.onnx", size=SIZE, frames=frames)
    without = E.export_onnx(model, folder / "without.onnx", size=SIZE, frames=frames,
                            confidence=False)
    return with_conf, without


def test_the_card_and_the_graph_name_the_outputs(models):
    with_conf, without = models
    assert with_conf.card["outputs"] == [OUTPUT_NAME, CONFIDENCE_NAME]
    assert "confidence" in with_conf.card and "evidence" in with_conf.card["confidence"]
    assert without.card["outputs"] == [OUTPUT_NAME]


def test_the_runtime_returns_the_confidence_one_where_the_sensor_measures(models):
    rt = AcdcRuntime(models[0].path, threads=1)
    assert rt.has_confidence
    h, w = SIZE
    rng = np.random.default_rng(0)
    ir = rng.integers(0, 255, (h, w), dtype=np.uint8)
    depth = np.full((h, w), 1500, np.uint16)
    depth[:, 60:] = 0  # everything right of column 60 is a hole
    plain = rt.complete(ir, depth)
    dense, conf = rt.complete(ir, depth, return_confidence=True)
    np.testing.assert_array_equal(dense, plain)
    assert conf.shape == (h, w) and conf.dtype == np.float32
    assert (conf[:, :60] == 1.0).all()  # the sensor's own pixels, bit for bit
    assert conf.min() >= 0.0 and (conf[:, 62:] < 1.0).all()
    # falls with the distance to the measured depth
    row = conf[h // 2, 60:]
    assert row[2] > row[40] > row[-1]


def test_a_model_without_the_output_loads_and_says_it_has_none(models):
    rt = AcdcRuntime(models[1].path, threads=1)
    assert not rt.has_confidence
    ir = np.zeros(SIZE, np.uint8)
    depth = np.full(SIZE, 1000, np.uint16)
    assert rt.complete(ir, depth).shape == SIZE
    with pytest.raises(ValueError, match="has no confidence output"):
        rt.complete(ir, depth, return_confidence=True)
    with pytest.raises(TypeError, match="return_confidence"):
        rt.complete(ir, depth, return_confidence="yes")


def test_the_confidence_sink_writes_what_the_runtime_returned(models, tmp_path):
    rt = AcdcRuntime(models[0].path, threads=1)
    ir = np.full(SIZE, 90, np.uint8)
    depth = np.full(SIZE, 2000, np.uint16)
    depth[20:60, 40:120] = 0
    dense, conf = rt.complete(ir, depth, return_confidence=True)
    frame = StreamFrame(timestamp_ns=123, ir_left=ir, ir_right=ir, depth=depth,
                        emitter_on=True, frame_number=1)
    sink = ConfidencePngSink(tmp_path)
    sink(CompletedFrame(frame, dense, np.zeros((0, 3)), 1.0, "ok", confidence=conf))
    sink(CompletedFrame(frame, dense, np.zeros((0, 3)), 1.0, "ok"))  # no confidence
    sink.close()
    png = cv2.imread(str(tmp_path / "confidence" / "123.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(png, np.round(conf * 255).astype(np.uint8))
    assert sink.written == 1 and sink.missing == 1
    assert (tmp_path / "confidence" / "data.csv").read_text().splitlines()[1] == "123,123.png"


# -- the confidence only when asked for (raw_input.confidence_on_demand) ----------------

def test_the_confidence_operators_run_only_when_the_switch_is_on(models):
    """The graph with the confidence keeps, outside its If, exactly the operators of the
    graph exported without it; with the switch off the depth is the same bit for bit and
    the confidence a (1, 1, 1, 1) zero; not fed, the switch is on."""
    import onnx
    import onnxruntime as ort

    with_conf, without = models
    graph, plain = onnx.load(with_conf.path).graph, onnx.load(without.path).graph
    (switch,) = [n for n in graph.node if n.op_type == "If"]
    assert switch.input == [CONFIDENCE_SWITCH] and switch.output == [CONFIDENCE_NAME]
    default = {i.name: onnx.numpy_helper.to_array(i) for i in graph.initializer}
    np.testing.assert_array_equal(default[CONFIDENCE_SWITCH], [True])
    branches = {a.name: a.g for a in switch.attribute}
    assert len(branches["then_branch"].node) > 20  # reach, agreement, upsampling, window
    outer = sorted(n.op_type for n in graph.node if n.op_type != "If")
    assert outer == sorted(n.op_type for n in plain.node)

    sess = ort.InferenceSession(str(with_conf.path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == list(INPUT_NAMES)  # the contract's own
    frame = synthetic_frames(2, SIZE, seed=5)[1]
    full = sess.run([OUTPUT_NAME, CONFIDENCE_NAME], frame.feeds())
    on = sess.run([OUTPUT_NAME, CONFIDENCE_NAME],
                  {**frame.feeds(), CONFIDENCE_SWITCH: np.array([True])})
    off = sess.run([OUTPUT_NAME, CONFIDENCE_NAME],
                   {**frame.feeds(), CONFIDENCE_SWITCH: np.array([False])})
    for a, b in zip(full, on, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(off[0], full[0])
    np.testing.assert_array_equal(off[1], np.zeros((1, 1, 1, 1), np.float32))
    assert full[1].shape == full[0].shape and full[1].max() > 0


class _Recorder:
    """An onnxruntime session that records the feeds of each run."""

    def __init__(self, session):
        self.session, self.fed = session, []

    def run(self, outputs, feeds):
        self.fed.append((list(outputs), dict(feeds)))
        return self.session.run(outputs, feeds)

    def __getattr__(self, name):
        return getattr(self.session, name)


def test_the_runtime_switches_the_confidence_off_unless_asked_for(models):
    rt = AcdcRuntime(models[0].path, threads=1)
    assert rt.confidence_on_demand and not AcdcRuntime(models[1].path).confidence_on_demand
    rt._session = _Recorder(rt._session)
    ir = np.full(SIZE, 90, np.uint8)
    depth = np.full(SIZE, 2000, np.uint16)
    depth[20:60, 40:120] = 0
    dense = rt.complete(ir, depth)
    dense2, conf = rt.complete(ir, depth, return_confidence=True)
    (first, feeds1), (second, feeds2) = rt._session.fed
    assert first == [OUTPUT_NAME] and feeds1[CONFIDENCE_SWITCH].tolist() == [False]
    assert second == [OUTPUT_NAME, CONFIDENCE_NAME] and feeds2[CONFIDENCE_SWITCH].tolist() == [True]
    np.testing.assert_array_equal(dense, dense2)
    assert conf.shape == SIZE and conf[30, 80] < 1.0
    # model_inputs gives the feeds complete() runs with, the switch included
    assert rt.model_inputs(ir, depth)[CONFIDENCE_SWITCH].tolist() == [False]
    assert rt.model_inputs(ir, depth, return_confidence=True)[CONFIDENCE_SWITCH].tolist() \
        == [True]
    assert CONFIDENCE_SWITCH not in AcdcRuntime(models[1].path).model_inputs(ir, depth)


def _edited(src, dst, edit):
    import onnx

    proto = onnx.load(src)
    edit(proto.graph)
    onnx.save(proto, dst)
    return dst


def test_a_bad_confidence_switch_is_refused_at_load_naming_it(models, tmp_path):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    def two_wide(graph):
        (init,) = [i for i in graph.initializer if i.name == CONFIDENCE_SWITCH]
        init.CopyFrom(numpy_helper.from_array(np.array([True, True]), CONFIDENCE_SWITCH))
        (inp,) = [i for i in graph.input if i.name == CONFIDENCE_SWITCH]
        inp.CopyFrom(helper.make_tensor_value_info(CONFIDENCE_SWITCH, TensorProto.BOOL, [2]))

    def depth_reads_it(graph):  # depth_out + confidence_out: changes with the switch off
        (last,) = [n for n in graph.node if OUTPUT_NAME in n.output]
        last.output[:] = ["depth_before"]
        graph.node.append(helper.make_node("Add", ["depth_before", CONFIDENCE_NAME],
                                           [OUTPUT_NAME]))

    path = str(models[0].path)
    with pytest.raises(ValueError, match=r"'with_confidence' switch must be a bool \(1,\)"):
        AcdcRuntime(_edited(path, tmp_path / "wide.onnx", two_wide))
    with pytest.raises(ValueError, match="its depth_out changes when its 'with_confidence' "
                                         "switch is off"):
        AcdcRuntime(_edited(path, tmp_path / "reads.onnx", depth_reads_it))
    assert onnx.load(path).graph.node  # the model itself untouched


def test_a_graph_whose_confidence_output_was_cut_off_runs_with_the_switch_off(models,
                                                                            tmp_path):
    """The confidence output removed by hand, the If left in the graph: it loads as a
    model without a confidence, and the branch no output reads is switched off."""
    def cut(graph):
        keep = [o for o in graph.output if o.name == OUTPUT_NAME]
        del graph.output[:]
        graph.output.extend(keep)

    rt = AcdcRuntime(_edited(str(models[0].path), tmp_path / "cut.onnx", cut), threads=1)
    assert rt.confidence_on_demand and not rt.has_confidence
    rt._session = _Recorder(rt._session)
    ir = np.full(SIZE, 90, np.uint8)
    depth = np.full(SIZE, 2000, np.uint16)
    depth[20:60, 40:120] = 0
    dense = rt.complete(ir, depth)
    np.testing.assert_array_equal(dense, AcdcRuntime(models[0].path, threads=1)
                                  .complete(ir, depth))
    assert rt._session.fed[0][1][CONFIDENCE_SWITCH].tolist() == [False]


def test_the_toposort_puts_what_a_branch_reads_before_the_if():
    """A graph whose If's branch reads a value made after it (as onnxruntime's quantiser
    can leave it): sorted, the maker comes first and the checker accepts it."""
    import onnx
    from onnx import TensorProto, helper

    from acdc_export.onnx.export import outer_reads, toposort

    t = helper.make_tensor_value_info
    then_g = helper.make_graph([helper.make_node("Neg", ["late"], ["inner"]),
                                helper.make_node("Abs", ["inner"], ["then_out"])],
                               "then", [], [t("then_out", TensorProto.FLOAT, [1])])
    else_g = helper.make_graph([helper.make_node("Identity", ["x"], ["else_out"])],
                               "else", [], [t("else_out", TensorProto.FLOAT, [1])])
    branch = helper.make_node("If", ["c"], ["y"], then_branch=then_g, else_branch=else_g)
    assert outer_reads(branch) == {"late", "x"}  # not "inner", made inside
    graph = helper.make_graph(
        [branch, helper.make_node("Relu", ["x"], ["late"])], "g",
        [t("x", TensorProto.FLOAT, [1]), t("c", TensorProto.BOOL, [1])],
        [t("y", TensorProto.FLOAT, [1])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    with pytest.raises(onnx.checker.ValidationError):
        onnx.checker.check_model(model)
    toposort(model.graph)
    assert [n.op_type for n in model.graph.node] == ["Relu", "If"]
    onnx.checker.check_model(model)
