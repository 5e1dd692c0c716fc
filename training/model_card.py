"""Writes the JSON model card for a finished training run (assets/models/hpstm.json).

With --settings-from PREVIOUS.json the smoother's stream settings that do not depend on the network (the sections
in STREAM_SETTINGS: the bone prior, the layout correction, the classical fallback, the speed bank) are carried over from the card
of the model being replaced, so a retrained file runs through the same steps. The covariance calibration and the
input filter are not: the first must be fitted again for the new network, the second depends on how it was trained.
"""

import argparse
import hashlib
import json
from pathlib import Path

import torch

from model import JOINTS, PARENTS, WINDOW

STREAM_SETTINGS = ("bone_prior", "layout_correction", "classical_fallback", "speed_bank")


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--commit", required=True)
    parser.add_argument("--command", required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--eval", type=Path, nargs="*", default=[],
                        help="esfp eval JSON reports to embed (with the command that produced them)")
    parser.add_argument("--eval-command", action="append", default=[])
    parser.add_argument("--name", default="hpstm", help="the model's file stem under assets/models")
    parser.add_argument("--extra", type=Path, help="JSON object merged into the card (results, calibration)")
    parser.add_argument("--settings-from", type=Path,
                        help="the replaced model's card: its " + ", ".join(STREAM_SETTINGS) + " are carried over")
    args = parser.parse_args()
    checkpoint = torch.load(args.run / "final.pt")
    history = checkpoint.get("history", [])
    onnx_path = args.run / "hpstm.onnx"
    data_meta = json.loads((args.run.parent / "data" / "train.json").read_text())
    card = {
        "name": args.name,
        "file": args.name + ".onnx",
        "sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest(),
        "bytes": onnx_path.stat().st_size,
        "window_frames": WINDOW,
        "fps": 30,
        "joint_names": data_meta["joint_names"],
        "parents": PARENTS,
        "frame": "body frame: x forward, y left, z up; metres; absolute (the model centres and turns each window "
                 "itself and returns joints in the input frame)",
        "inputs": [{"name": "noisy", "shape": ["batch", WINDOW, JOINTS, 3], "dtype": "float32", "unit": "m"}],
        "outputs": [
            {"name": "joints", "shape": ["batch", WINDOW, JOINTS, 3], "dtype": "float32", "unit": "m"},
            {"name": "covariance", "shape": ["batch", WINDOW, JOINTS, 3, 3], "dtype": "float32", "unit": "m^2"},
        ],
        "latency": "window position p (0..30) of the window ending at frame t predicts frame t-30+p; latency k uses "
                   "positions 30-k..30 of the windows that contain the frame",
        "architecture": checkpoint["config"],
        "opset": 17,
        "training_data": {
            "source": "esfp dataset export --split train --mirror (and --split validation for early stopping)",
            "clips": len(data_meta["clips"]),
            "frames": sum(c["frames"] for c in data_meta["clips"]),
            "datasets": [
                {"name": "Bandai Namco Research Motion Dataset 1 and 2 (train performers)",
                 "licence": "CC BY-NC 4.0 (attribution: Bandai Namco Research Inc.); the model is a derivative "
                            "work for non-commercial use"},
                {"name": "CMU Graphics Lab Motion Capture Database (iClone CC_Base retarget, subjects 1-7)",
                 "licence": "CMU terms: free for research and commercial use"},
            ],
            "noise": "fresh draw every batch (training/noise.py): 55% profile complex, 20% train, 25% blazepose "
                     "(assets/models/noise_blazepose.json, fitted to the estimator's output on the shared videos); "
                     "in 8% of noisy windows one limb is occluded for 5-40 frames (training/data.py, occlude)",
            "bodies": "every window retargeted onto a drawn body (training/bodies.py): base layout the clip's own "
                      "(20%) or a rig template (SMPL rest skeleton, Bandai Namco, iClone CC_Base, raw CMU 31-joint; "
                      "geometry only), human proportions on top (size sd 5.5%, segment factors sd 4-7%, 1.5% "
                      "asymmetry; sources in bodies.py), 30% in BlazePose's joint layout (estimate::smpl); mirrored "
                      "clips from the export",
            "rig_templates": [{"name": t["name"], "source": t["source"]} for t in data_meta.get("rig_templates", [])],
        },
        "validation": history[-1] if history else None,
        "validation_note": "val_*_mm: MPJPE of single-window predictions (no fusion) at the window centre, at the "
                           "k=2 position and at the last position, on 1000 fixed validation windows with the "
                           "complex profile; coverage_single_window: 1/2/3-sigma coverage of single windows",
        "validation_history": history,
        "evaluation": [
            {"command": command, "report": json.loads(path.read_text())}
            for path, command in zip(args.eval, args.eval_command)
        ],
        "command": args.command,
        "trained_from_commit": args.commit,
        "training_minutes": round(history[-1]["minutes"], 1) if history else None,
    }
    if args.settings_from and args.settings_from.is_file():
        previous = json.loads(args.settings_from.read_text())
        carried = [key for key in STREAM_SETTINGS if key in previous]
        for key in carried:
            card[key] = previous[key]
        card["carried_settings"] = {"from": str(args.settings_from), "sections": carried,
                                    "note": "stream settings of the replaced card; covariance_calibration and "
                                            "input_filter are not carried (fit and set them for this network)"}
    if args.extra:
        card.update(json.loads(args.extra.read_text()))
    args.out.write_text(json.dumps(card, indent=1) + "\n")


if __name__ == "__main__":
    main()
