#!/usr/bin/env python3
"""Builds a tiny detector in the YOLOv8 output layout, whose correct detections are known.

    make_yolo_onnx.py OUT.onnx [--size 64] [--backbone]

Input `images` [1, 3, SIZE, SIZE] (RGB in [0, 1], letterboxed; SIZE a multiple of 32, default 64). The network averages each channel over 8x8 cells
(AveragePool), maps the mean m to a class score relu(m - 0.5) * 2, and pairs every cell with a fixed box
(cx, cy) = cell centre, w = 24, h = 24 pixels. Output `output0` [1, 4 + 3, 64]: rows cx, cy, w, h, then one score
per class (0 = person from the red channel, 1 = foot from green, 2 = bed from blue), one column per cell in
row-major order — the layout of a YOLOv8 detection head. A bright block that fills a cell is detected there.

`--backbone` adds a stack of 3x3 convolutions with random weights whose mean is added, times zero, to the scores:
the same detections, at about half the arithmetic of YOLOv8n (4.8 GFLOPs at 640, YOLOv8n 8.7), for timing.
"""

import argparse

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

CELL, NC = 8, 3


def backbone(inits, nodes):
    """YOLOv8n-like arithmetic: a stride-2 stem then four stages (stride 2 + two 3x3 convs each)."""
    rng = np.random.default_rng(0)
    x, cin = "images", 3
    for stage, cout in enumerate([16, 32, 64, 128, 256]):
        for k in range(1 if stage == 0 else 3):
            name = f"conv{stage}_{k}"
            w = (rng.standard_normal((cout, cin, 3, 3)) * (2.0 / (9 * cin)) ** 0.5).astype(np.float32)
            inits.append(numpy_helper.from_array(w, name + "_w"))
            stride = 2 if k == 0 else 1
            nodes.append(
                helper.make_node("Conv", [x, name + "_w"], [name], kernel_shape=[3, 3], pads=[1, 1, 1, 1],
                                 strides=[stride, stride])
            )
            nodes.append(helper.make_node("Relu", [name], [name + "_r"]))
            x, cin = name + "_r", cout
    inits.append(numpy_helper.from_array(np.array(0.0, dtype=np.float32), "zero"))
    nodes.append(helper.make_node("ReduceMean", [x], ["features_mean"], keepdims=0))
    nodes.append(helper.make_node("Mul", ["features_mean", "zero"], ["nothing"]))
    return "nothing"


def build(size=64, with_backbone=False):
    assert size % 32 == 0, "size must be a multiple of 32"
    SIZE = size
    cells = (SIZE // CELL) ** 2
    boxes = np.zeros((1, 4, cells), dtype=np.float32)
    for i in range(SIZE // CELL):
        for j in range(SIZE // CELL):
            k = i * (SIZE // CELL) + j
            boxes[0, :, k] = [CELL * j + CELL / 2, CELL * i + CELL / 2, 24.0, 24.0]
    inits = [
        numpy_helper.from_array(boxes, "boxes"),
        numpy_helper.from_array(np.array([1, NC, cells], dtype=np.int64), "score_shape"),
        numpy_helper.from_array(np.array(0.5, dtype=np.float32), "half"),
        numpy_helper.from_array(np.array(2.0, dtype=np.float32), "two"),
    ]
    nodes = [
        helper.make_node("AveragePool", ["images"], ["pooled"], kernel_shape=[CELL, CELL], strides=[CELL, CELL]),
        helper.make_node("Reshape", ["pooled", "score_shape"], ["means"]),
        helper.make_node("Sub", ["means", "half"], ["centred"]),
        helper.make_node("Relu", ["centred"], ["positive"]),
        helper.make_node("Mul", ["positive", "two"], ["scores"]),
    ]
    scores = "scores"
    if with_backbone:
        nodes.append(helper.make_node("Add", ["scores", backbone(inits, nodes)], ["scores_b"]))
        scores = "scores_b"
    nodes.append(helper.make_node("Concat", ["boxes", scores], ["output0"], axis=1))
    graph = helper.make_graph(
        nodes,
        "corridor-test-yolo",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, SIZE, SIZE])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 4 + NC, cells])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="corridor")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--backbone", action="store_true")
    a = ap.parse_args()
    onnx.save(build(a.size, a.backbone), a.out)
