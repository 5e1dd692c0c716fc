"""Re-export a committed smoother ONNX file with the current graph code of model.py, keeping its trained weights.

Usage: reexport.py OLD.onnx NEW.onnx [--card OLD.json] [--fixture tests/fixtures/hpstm_parity.json]

Writes NEW.onnx and its model card NEW.json (the old card with the new checksum and a `reexports` entry).

Why: the export graph changes more often than the weights (the level-wise kinematics made the streaming graph ~4x
smaller), and a retraining costs 40 minutes of both cores. The weights are read back from the ONNX initializers:
named ones are the state dict's own entries; each nn.Linear weight is the transposed constant of the MatMul that
feeds its named bias; `queries` and `rest` (the bone directions) come from the file's `esfp.*` metadata, which
export.py writes, or in files older than that from the folded (queries + encoding) constant minus the encoding and
the 23 [3, 1] constants of the per-joint FK layer. The rebuilt PyTorch model must
reproduce the old file's outputs and the committed PyTorch fixture, and the new file must reproduce the rebuilt model,
each within 1e-5 m / 1e-8 m^2, or nothing is written.
"""

import argparse
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime
import torch
from onnx import numpy_helper

from export import export_onnx
from model import JOINTS, WINDOW, Exported, Hpstm

TOLERANCE_M = 1e-5
TOLERANCE_M2 = 1e-8


def weights_from_onnx(path: Path, architecture: dict) -> Hpstm:
    onnx_file = onnx.load(str(path))
    graph = onnx_file.graph
    kept = {p.key[len("esfp."):]: np.asarray(json.loads(p.value), dtype=np.float32)
            for p in onnx_file.metadata_props if p.key.startswith("esfp.")}
    constants = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    producer = {output: node for node in graph.node for output in node.output}
    state = {name[len("model."):]: value for name, value in constants.items() if name.startswith("model.")}
    for node in graph.node:
        if node.op_type != "Add":
            continue
        biases = [i for i in node.input if i.startswith("model.") and i.endswith(".bias")]
        others = [i for i in node.input if i not in biases]
        if len(biases) != 1 or len(others) != 1 or others[0] not in producer:
            continue
        matmul = producer[others[0]]
        if matmul.op_type == "MatMul" and matmul.input[1] in constants:
            state[biases[0][len("model."):-len(".bias")] + ".weight"] = constants[matmul.input[1]].T
    if {"queries", "rest"} <= set(kept):
        # Files written by export.py since the level-wise graph keep the folded parameters as metadata.
        state["queries"], state["rest"] = kept["queries"], kept["rest"]
    else:
        # Older files: the (queries + encoding) constant and one [3, 1] FK constant per bone, in joint order.
        queries = [v for v in constants.values() if v.shape == (1, WINDOW, architecture["dim"])]
        if len(queries) != 1:
            raise SystemExit(f"{path}: expected one folded decoder-query constant, found {len(queries)}")
        state["queries"] = queries[0][0] - constants["model.encoding"]
        bones = [v.ravel() for v in constants.values() if v.shape == (3, 1)]
        if len(bones) != JOINTS - 1:
            raise SystemExit(f"{path}: expected {JOINTS - 1} bone-direction constants, found {len(bones)}")
        state["rest"] = np.concatenate([[[0.0, 0.0, 1.0]], bones]).astype(np.float32)

    model = Hpstm.from_config(architecture)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    if missing:
        raise SystemExit(f"{path}: no weights found for {missing}")
    model.load_state_dict({name: torch.from_numpy(np.ascontiguousarray(state[name])) for name in expected})
    return model.eval()


def run_onnx(path: Path, windows: np.ndarray):
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(None, {"noisy": windows.astype(np.float32)})


def run_torch(model: Hpstm, windows: np.ndarray):
    with torch.no_grad():
        joints, covariance = Exported(model)(torch.from_numpy(windows.astype(np.float32)))
    return joints.numpy(), covariance.numpy()


def compare(what: str, a, b) -> None:
    dj = float(np.abs(a[0] - b[0]).max())
    dc = float(np.abs(a[1] - b[1]).max())
    print(f"{what}: max |joints| difference {dj:.2e} m, max |covariance| difference {dc:.2e} m^2")
    if not (dj <= TOLERANCE_M and dc <= TOLERANCE_M2):
        raise SystemExit(f"{what} differ beyond {TOLERANCE_M} m / {TOLERANCE_M2} m^2: nothing written")
    return dj, dc


def fixture_windows(fixture: dict) -> np.ndarray:
    noisy = np.asarray(fixture["noisy_m"])
    frames = len(noisy)
    ends = range(frames + WINDOW)
    return np.stack([noisy[np.clip(np.arange(e - WINDOW + 1, e + 1), 0, frames - 1)] for e in ends])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--card", type=Path, help="model card with the architecture (default: OLD with .json)")
    parser.add_argument("--fixture", type=Path, default=Path(__file__).parent.parent / "tests/fixtures/hpstm_parity.json")
    args = parser.parse_args()
    card = json.loads((args.card or args.old.with_suffix(".json")).read_text())
    model = weights_from_onnx(args.old, card["architecture"])

    fixture = json.loads(args.fixture.read_text())
    windows = fixture_windows(fixture)
    rebuilt = run_torch(model, windows)
    compare("rebuilt PyTorch model vs the old ONNX file", rebuilt, run_onnx(args.old, windows))
    ends = fixture["raw_windows"]["ends"]
    reference = (np.asarray(fixture["raw_windows"]["joints_m"]), np.asarray(fixture["raw_windows"]["covariance_m2"]))
    compare("rebuilt PyTorch model vs the committed fixture", (rebuilt[0][ends], rebuilt[1][ends]), reference)

    tmp = args.new.with_suffix(".reexport.onnx")
    export_onnx(model, tmp)
    difference = compare("new ONNX file vs the rebuilt PyTorch model", run_onnx(tmp, windows), rebuilt)
    old_bytes = args.old.read_bytes()
    tmp.replace(args.new)
    nodes = len(onnx.load(str(args.new)).graph.node)
    print(f"wrote {args.new} ({args.new.stat().st_size} bytes, {nodes} graph nodes)")

    # The card keeps the training record and says which graph now carries those weights.
    new_bytes = args.new.read_bytes()
    card["reexports"] = card.get("reexports", []) + [{
        "command": "training/reexport.py " + " ".join(sys.argv[1:]),
        "from_commit": subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                      cwd=Path(__file__).parent).stdout.strip(),
        "from_sha256": hashlib.sha256(old_bytes).hexdigest(),
        "graph_nodes": nodes,
        "max_difference_to_rebuilt_model": {"joints_m": difference[0], "covariance_m2": difference[1]},
    }]
    card["sha256"] = hashlib.sha256(new_bytes).hexdigest()
    card["bytes"] = len(new_bytes)
    card_out = args.new.with_suffix(".json")
    card_out.write_text(json.dumps(card, indent=1) + "\n")
    print(f"wrote {card_out}")


if __name__ == "__main__":
    main()
