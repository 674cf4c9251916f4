"""Rewrites a converted ONNX model in a canonical form, so its SHA-256 can be pinned.

tf2onnx numbers the constants it folds and some of the nodes it inserts in an order that varies
from run to run; the graph itself and the weights do not. This names every node, intermediate
tensor and initializer by its position in node order (n_0000, t_0000, const_0000) and sorts the
initializers, which changes nothing a runtime computes. Graph inputs and outputs keep their names.

Usage: python canonical_onnx.py IN.onnx OUT.onnx
"""
import sys

import onnx

model = onnx.load(sys.argv[1])
graph = model.graph
initializers = {i.name for i in graph.initializer}
keep = {v.name for v in graph.input} | {v.name for v in graph.output}
renamed = {}
for node in graph.node:
    for name in node.input:
        if name in initializers and name not in renamed:
            renamed[name] = "const_%04d" % sum(1 for v in renamed.values() if v.startswith("const_"))
    for name in node.output:
        if name and name not in keep and name not in renamed:
            renamed[name] = "t_%04d" % sum(1 for v in renamed.values() if v.startswith("t_"))
for k, node in enumerate(graph.node):
    node.name = "n_%04d" % k
    node.input[:] = [renamed.get(n, n) for n in node.input]
    node.output[:] = [renamed.get(n, n) for n in node.output]
for init in graph.initializer:
    init.name = renamed.get(init.name, init.name)
for info in graph.value_info:
    info.name = renamed.get(info.name, info.name)
ordered = sorted(graph.initializer, key=lambda i: i.name)
del graph.initializer[:]
graph.initializer.extend(ordered)
onnx.save(model, sys.argv[2])
