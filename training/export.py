"""ONNX export of the smoother: input `noisy` [batch, 31, 24, 3] float32 metres; outputs `joints` [batch, 31, 24, 3]
and `covariance` [batch, 31, 24, 3, 3] (m^2), both in the input's frame. Batch is a dynamic axis."""

import argparse
import copy
from pathlib import Path

import numpy as np
import torch

from model import WINDOW, Exported, Hpstm

OPSET = 17


def export_onnx(model: Hpstm, path: Path) -> None:
    exported = Exported(copy.deepcopy(model).eval())
    example = torch.zeros(2, WINDOW, 24, 3)
    example[..., 0] = torch.linspace(0, 1, 24)  # a non-degenerate pose so tracing sees finite values
    example[..., 1] = torch.linspace(0, 0.3, 24).flip(0)
    tmp = path.with_suffix(".tmp.onnx")
    torch.onnx.export(exported, (example,), str(tmp), input_names=["noisy"], output_names=["joints", "covariance"],
                      dynamic_axes={"noisy": {0: "batch"}, "joints": {0: "batch"}, "covariance": {0: "batch"}},
                      opset_version=OPSET, dynamo=False)
    keep_folded_parameters(tmp, model)
    tmp.replace(path)


# Parameters that the exported graph only holds folded into other constants (the decoder's first queries go
# through a whole attention block at export time; the rest directions are split per tree level). The file keeps
# them as metadata, so that reexport.py can rebuild the PyTorch model from any exported file.
FOLDED_PARAMETERS = ("queries", "rest")


def keep_folded_parameters(path: Path, model: Hpstm) -> None:
    import json

    import onnx

    graph_file = onnx.load(str(path))
    state = model.state_dict()
    for name in FOLDED_PARAMETERS:
        entry = graph_file.metadata_props.add()
        entry.key = f"esfp.{name}"
        entry.value = json.dumps(state[name].tolist())
    onnx.save(graph_file, str(path))


def load_checkpoint(path: Path) -> Hpstm:
    checkpoint = torch.load(path)
    c = checkpoint["config"]
    model = Hpstm.from_config(c)
    model.load_state_dict(checkpoint["state"])
    return model.eval()


def check_against_onnxruntime(model: Hpstm, path: Path, noisy: np.ndarray) -> float:
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    joints, covariance = session.run(None, {"noisy": noisy.astype(np.float32)})
    with torch.no_grad():
        ref_joints, ref_cov = Exported(model)(torch.from_numpy(noisy.astype(np.float32)))
    return max(np.abs(joints - ref_joints.numpy()).max(), np.abs(covariance - ref_cov.numpy()).max())


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("out", type=Path)
    args = parser.parse_args()
    model = load_checkpoint(args.checkpoint)
    export_onnx(model, args.out)
    print(f"exported {args.out} ({args.out.stat().st_size} bytes)")
