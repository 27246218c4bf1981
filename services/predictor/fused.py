"""One pass for every model of a feature: their ONNX graphs side by side in one session.

The models served on one feature card (typically its five horizons and the detector) read the
same feature row. `fuse_onnx` puts their graphs into one ONNX model that reads that row once
and has every member's `label` and `probabilities` as outputs (member i's tensors renamed
`m<i>/...`), so one onnxruntime call answers them all. Each member's nodes, weights and
operators are exactly those of its validated graph, so the probabilities equal the separate
sessions' bit for bit (tests/predictor/test_fused.py); what one call saves is onnxruntime's
per-run overhead, measured by `slipguard bench predict`.

A `FusedRun` writes into the members' own bound output buffers, so whoever reads a member's
p(slip) does not care whether it came from the fused or from the member's own session.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import onnx
import onnxruntime as ort

from slipguard.predictor.models import LABEL_OUTPUT, PROBA_OUTPUT

if TYPE_CHECKING:
    from slipguard.predictor.runtime import BoundSession


def member_output(i: int, name: str) -> str:
    """The fused graph's name of member i's output `name`."""
    return f"m{i}/{name}"


def fuse_onnx(members: Sequence[bytes]) -> bytes:
    """One ONNX model holding every member graph, all reading the first member's input.

    The members must share their input (name, float32 (N, size)), as the models of one feature
    card do; their opsets must agree (training/export.py writes one opset)."""
    models = [onnx.load_model_from_string(b) for b in members]
    first = models[0]
    (inp,) = first.graph.input
    opsets = {(o.domain, o.version) for o in first.opset_import}
    graph = onnx.GraphProto(name="slipguard_fused", input=[inp])
    for i, model in enumerate(models):
        if {(o.domain, o.version) for o in model.opset_import} != opsets:
            raise ValueError(f"member {i} has opsets {model.opset_import}, member 0 {opsets}")
        if [x.SerializeToString() for x in model.graph.input] != [inp.SerializeToString()]:
            raise ValueError(f"member {i} reads another input than member 0")

        def rename(tensor: str, i: int = i) -> str:
            return tensor if tensor in ("", inp.name) else member_output(i, tensor)

        for k, node in enumerate(model.graph.node):
            copy = onnx.NodeProto()
            copy.CopyFrom(node)
            copy.name = member_output(i, node.name or f"node{k}")
            copy.input[:] = [rename(t) for t in node.input]
            copy.output[:] = [rename(t) for t in node.output]
            graph.node.append(copy)
        for init in model.graph.initializer:
            graph.initializer.append(init)
            graph.initializer[-1].name = rename(init.name)
        for out in model.graph.output:
            graph.output.append(out)
            graph.output[-1].name = rename(out.name)
    fused = onnx.helper.make_model(graph, opset_imports=first.opset_import)
    fused.ir_version = first.ir_version
    return fused.SerializeToString()


def fused_session(members: Sequence[bytes]) -> ort.InferenceSession:
    """The onnxruntime session of the members' fused graph (one per served set: every finger's
    run binds its own buffers to it)."""
    from slipguard.predictor.runtime import open_session

    return open_session(fuse_onnx(members), "fused models")


class FusedRun:
    """The fused session of `members` bound to one stream's buffers: reads the group's row
    buffer `x` in place and writes each member's probabilities and label into its own."""

    def __init__(self, members: Sequence[BoundSession], session: ort.InferenceSession,
                 x: np.ndarray) -> None:  # fmt: skip
        self.members = tuple(members)
        self.session = session
        self.input_name = session.get_inputs()[0].name
        self.binding = session.io_binding()
        buffers = [x]
        self.binding.bind_ortvalue_input(self.input_name, _value(x, buffers))
        for i, bound in enumerate(self.members):
            self.binding.bind_ortvalue_output(member_output(i, PROBA_OUTPUT),
                                              _value(bound.prob, buffers))  # fmt: skip
            self.binding.bind_ortvalue_output(member_output(i, LABEL_OUTPUT),
                                              _value(bound.label, buffers))  # fmt: skip
        self._values = buffers  # the OrtValues must live as long as the binding

    def run(self) -> None:
        """Every member's answer for the current content of `x`, in one call."""
        self.session.run_with_iobinding(self.binding)


def _value(array: np.ndarray, keep: list) -> ort.OrtValue:
    """An OrtValue over `array` without a copy (kept alive in `keep`)."""
    value = ort.OrtValue.ortvalue_from_numpy(array)
    keep.append(value)
    return value
