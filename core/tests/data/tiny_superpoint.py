"""Builds a tiny ONNX model with SuperPoint's interface, for testing the `superpoint` backend.

Usage: python tiny_superpoint.py OUT.onnx H W D

- input `image` [1,1,H,W] (H, W free in the graph);
- output `semi` [1,65,H/8,W/8]: a stride-8 convolution that copies pixel (r, s) of each 8x8
  cell, times 20, into channel 8r+s; channel 64 (dustbin) is the constant 10. So the logits are
  known exactly from the input image;
- output `desc` [1,D,H/8,W/8]: the constant map desc[k,i,j] = a_k + b_k i + c_k j with
  a_k = 1 + k%3, b_k = 0.1 (k%5), c_k = 0.05 (k%7), plus 0 x mean(image) so the output
  depends on the graph input (its grid is fixed at H/8 x W/8 of the H, W given here).
"""
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def main():
    out, h, w, d = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    hc, wc = h // 8, w // 8
    weight = np.zeros((65, 1, 8, 8), np.float32)
    for r in range(8):
        for s in range(8):
            weight[r * 8 + s, 0, r, s] = 20.0
    bias = np.zeros(65, np.float32)
    bias[64] = 10.0
    k = np.arange(d, dtype=np.float32)
    a, b, c = 1.0 + k % 3, 0.1 * (k % 5), 0.05 * (k % 7)
    i = np.arange(hc, dtype=np.float32)[None, :, None]
    j = np.arange(wc, dtype=np.float32)[None, None, :]
    desc = (a[:, None, None] + b[:, None, None] * i + c[:, None, None] * j)[None].astype(np.float32)
    inits = [
        numpy_helper.from_array(weight, "w"),
        numpy_helper.from_array(bias, "b"),
        numpy_helper.from_array(desc, "desc_const"),
        numpy_helper.from_array(np.zeros((1,), np.float32), "zero"),
    ]
    nodes = [
        helper.make_node("Conv", ["image", "w", "b"], ["semi"], kernel_shape=[8, 8], strides=[8, 8]),
        helper.make_node("ReduceMean", ["image"], ["mean"], keepdims=1),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
        helper.make_node("Add", ["desc_const", "nothing"], ["desc"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_superpoint",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 1, "H", "W"])],
        [
            helper.make_tensor_value_info("semi", TensorProto.FLOAT, [1, 65, "Hc", "Wc"]),
            helper.make_tensor_value_info("desc", TensorProto.FLOAT, [1, d, hc, wc]),
        ],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, out)


if __name__ == "__main__":
    main()
