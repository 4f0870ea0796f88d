"""Builds a tiny ONNX model with the `netvlad` interface, for testing that backend's plumbing.

Usage: python tiny_netvlad.py OUT.onnx D [H W]

- input `image` [1,3,H,W], RGB in [0, 1] (H, W free unless given);
- output `global_descriptor` [1,D]: m @ A + c, where m is the image's per-channel mean
  (GlobalAveragePool), A[ch, k] = 1 if k % 3 == ch else 0.1, and c[k] = 0.01 (k + 1). So the
  descriptor is known exactly from the image's mean colour, and images of similar colour are
  similar (the backend L2-normalises it).
"""
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def main():
    out, d = sys.argv[1], int(sys.argv[2])
    h, w = (int(sys.argv[3]), int(sys.argv[4])) if len(sys.argv) > 4 else ("H", "W")
    k = np.arange(d)
    a = np.where(k[None, :] % 3 == np.arange(3)[:, None], 1.0, 0.1).astype(np.float32)
    c = (0.01 * (k + 1)).astype(np.float32)
    inits = [
        numpy_helper.from_array(a, "A"),
        numpy_helper.from_array(c, "c"),
    ]
    nodes = [
        helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
        helper.make_node("Flatten", ["pooled"], ["mean"], axis=1),
        helper.make_node("MatMul", ["mean", "A"], ["projected"]),
        helper.make_node("Add", ["projected", "c"], ["global_descriptor"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_netvlad",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, h, w])],
        [helper.make_tensor_value_info("global_descriptor", TensorProto.FLOAT, [1, d])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, out)


if __name__ == "__main__":
    main()
