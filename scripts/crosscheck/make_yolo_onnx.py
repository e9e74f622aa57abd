#!/usr/bin/env python3
"""Builds a tiny detector in the YOLOv8 output layout, whose correct detections are known.

    make_yolo_onnx.py OUT.onnx

Input `images` [1, 3, 64, 64] (RGB in [0, 1], letterboxed). The network averages each channel over 8x8 cells
(AveragePool), maps the mean m to a class score relu(m - 0.5) * 2, and pairs every cell with a fixed box
(cx, cy) = cell centre, w = 24, h = 24 pixels. Output `output0` [1, 4 + 3, 64]: rows cx, cy, w, h, then one score
per class (0 = person from the red channel, 1 = foot from green, 2 = bed from blue), one column per cell in
row-major order — the layout of a YOLOv8 detection head. A bright block that fills a cell is detected there.
"""

import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

SIZE, CELL, NC = 64, 8, 3


def build():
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
        helper.make_node("Concat", ["boxes", "scores"], ["output0"], axis=1),
    ]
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
    onnx.save(build(), sys.argv[1])
