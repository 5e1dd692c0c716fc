"""Convert the BlazePose GHUM .tflite models shipped in the mediapipe wheel to ONNX.

Usage: convert_blazepose.py DETECTOR.tflite LANDMARK.tflite OUT_DIR

The detector stores fp16 weights as sparse tensors expanded at run time by DENSIFY ops, which tf2onnx cannot
convert. We let TensorFlow Lite run the model once, read the dense tensor each DENSIFY op produced, make that the
constant behind the op's input tensor, and remove the op, so the graph only holds ordinary dense constants.
"""
import os
import subprocess
import sys
import tempfile

import numpy as np
import tensorflow as tf
from tensorflow.lite.python import schema_py_generated as schema
from tensorflow.lite.tools import flatbuffer_utils

DENSIFY = schema.BuiltinOperator.DENSIFY


def opcode_of(model, op):
    code = model.operatorCodes[op.opcodeIndex]
    return max(code.builtinCode, code.deprecatedBuiltinCode)


def densify(src, dst):
    # Without the default (XNNPACK) delegate, so that the DENSIFY outputs are materialised and kept.
    interpreter = tf.lite.Interpreter(
        model_path=src,
        experimental_preserve_all_tensors=True,
        experimental_op_resolver_type=tf.lite.experimental.OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES,
    )
    interpreter.allocate_tensors()
    for detail in interpreter.get_input_details():
        interpreter.set_tensor(detail["index"], np.zeros(detail["shape"], dtype=detail["dtype"]))
    interpreter.invoke()

    model = flatbuffer_utils.read_model(src)
    if len(model.subgraphs) != 1:
        raise SystemExit(f"{src}: expected one subgraph, found {len(model.subgraphs)}")
    graph = model.subgraphs[0]
    replaced = {}
    kept = []
    for op in graph.operators:
        if opcode_of(model, op) != DENSIFY:
            kept.append(op)
            continue
        sparse_index, dense_index = op.inputs[0], op.outputs[0]
        dense = interpreter.get_tensor(dense_index)
        tensor = graph.tensors[sparse_index]
        tensor.sparsity = None
        tensor.shape = np.array(dense.shape, dtype=np.int32)
        model.buffers[tensor.buffer].data = np.frombuffer(dense.tobytes(), dtype=np.uint8)
        replaced[dense_index] = sparse_index
    for op in kept:
        op.inputs = np.array([replaced.get(int(i), int(i)) for i in op.inputs], dtype=np.int32)
    graph.operators = kept
    flatbuffer_utils.write_model(model, dst)
    print(f"densified {len(replaced)} DENSIFY ops in {os.path.basename(src)}")

    # The rewritten model must compute what the original computes.
    check = tf.lite.Interpreter(model_path=dst)
    check.allocate_tensors()
    rng = np.random.default_rng(0)
    probe = rng.uniform(-1, 1, size=interpreter.get_input_details()[0]["shape"]).astype(np.float32)
    for run in (interpreter, check):
        run.set_tensor(run.get_input_details()[0]["index"], probe)
        run.invoke()
    for a, b in zip(interpreter.get_output_details(), check.get_output_details()):
        reference = interpreter.get_tensor(a["index"])
        diff = np.max(np.abs(reference - check.get_tensor(b["index"])))
        # The two interpreters use different kernels (reference vs XNNPACK): allow float round-off.
        if diff > 1e-5 * max(1.0, float(np.max(np.abs(reference)))):
            raise SystemExit(f"densified detector differs from the original by {diff} on {a['name']}")


def to_onnx(src, dst):
    subprocess.run(
        [sys.executable, "-m", "tf2onnx.convert", "--tflite", src, "--output", dst, "--opset", "13"],
        check=True,
    )


# The landmark model's outputs we use: landmarks, pose flag, heatmap, world landmarks. Its fifth output, Identity_2,
# is the 256x256 segmentation mask: its decoder runs at full resolution and is ~45% of the model's time on a CPU,
# for a mask nothing here reads, so the converted model ends at the four outputs.
LANDMARK_OUTPUTS = ["Identity", "Identity_1", "Identity_3", "Identity_4"]


def drop_segmentation(path):
    import onnx
    import onnx.utils

    model = onnx.load(path)
    names = [o.name for o in model.graph.output]
    if not set(LANDMARK_OUTPUTS) <= set(names):
        raise SystemExit(f"{path}: expected outputs {LANDMARK_OUTPUTS}, found {names}")
    inputs = [i.name for i in model.graph.input]
    pruned = onnx.utils.Extractor(model).extract_model(inputs, LANDMARK_OUTPUTS)
    onnx.save(pruned, path)
    print(f"kept outputs {LANDMARK_OUTPUTS} of {names}: {len(model.graph.node)} -> {len(pruned.graph.node)} nodes")


def main():
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    detector, landmark, out_dir = sys.argv[1:]
    os.makedirs(out_dir, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        dense = os.path.join(tmp, "pose_detection_dense.tflite")
        densify(detector, dense)
        to_onnx(dense, os.path.join(out_dir, "pose_detection.onnx"))
    to_onnx(landmark, os.path.join(out_dir, "pose_landmark_full.onnx"))
    drop_segmentation(os.path.join(out_dir, "pose_landmark_full.onnx"))


if __name__ == "__main__":
    main()
