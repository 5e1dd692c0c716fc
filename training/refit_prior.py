"""Fits the linear prior of a committed smoother again on another noise mix, keeping everything else, and exports it.

The prior (`Hpstm.set_initial_regression`: the reduced-rank linear map from a noisy window to a clean one that the
Transformer corrects) is fitted in closed form when training starts and frozen. Being the minimum-error linear map
for the noise it was fitted on, it is only as good as that noise is like the input: the committed trunk's was fitted
on `complex` and `train` alone, before the `blazepose` estimator profile existed. This script draws windows as the
training does (drawn bodies, occlusions, the card's input filter), fits the prior on `--mix`, puts it under the
committed Transformer and heads unchanged, and writes OUT/hpstm-bodies.onnx with a copy of the card beside it (new
checksum, an `initial_regression` entry saying how it was fitted), so `esfp eval` with ESFP_HPSTM_MODEL=OUT/... runs
it as it runs the committed file. The Transformer was trained on the old prior's output, so this measures what the
prior alone changes; a model that adopts it would be fine-tuned on it (`train.py --init`) and given new heads and a
new covariance calibration.

Usage: refit_prior.py --model assets/models/hpstm-bodies.onnx --data training/out/data --out DIR [--mix ...]
"""

import argparse
import hashlib
import json
from pathlib import Path

import torch

from bodies import Bodies
from data import WindowSampler, fixed_windows, load_split
from export import check_against_onnxruntime, export_onnx
from reexport import weights_from_onnx
from train import fit_initial_regression, log, parse_mix, require_estimator_profile


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, required=True, help="the committed ONNX file (its card beside it)")
    parser.add_argument("--data", type=Path, required=True, help="folder with train/validation .npy/.json")
    parser.add_argument("--out", type=Path, required=True, help="folder for hpstm-bodies.onnx and its card")
    parser.add_argument("--mix", default="complex:0.55,train:0.2,blazepose:0.25",
                        help="noise profiles of the fit with their shares (default: the training's mix)")
    parser.add_argument("--windows", type=int, default=16384)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--occlusion", type=float, default=0.08)
    parser.add_argument("--blazepose-layout", type=float, default=0.3)
    parser.add_argument("--blazepose-profile", type=Path,
                        default=Path(__file__).resolve().parent.parent / "assets/models/noise_blazepose.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)

    card = json.loads(args.model.with_suffix(".json").read_text())
    model = weights_from_onnx(args.model, dict(card["architecture"])).eval()
    mix = parse_mix(args.mix)
    require_estimator_profile(mix, args.blazepose_profile)
    input_median = card.get("input_filter", {}).get("median_frames") == 3
    train = load_split(args.data, "train")
    bodies = Bodies(train.meta, blazepose_probability=args.blazepose_layout)
    sampler = WindowSampler(train, args.seed, bodies=bodies, occlusion_probability=args.occlusion,
                            input_median=input_median)
    fit_initial_regression(model, sampler, args.windows, mix)
    log(f"prior fitted on {args.windows} windows of {args.mix} (input median: {input_median})")

    args.out.mkdir(parents=True, exist_ok=True)
    onnx_path = args.out / "hpstm-bodies.onnx"
    export_onnx(model, onnx_path)
    validation = load_split(args.data, "validation")
    check, _ = fixed_windows(validation, stride=13, limit=8, profile="complex", seed=3, input_median=input_median)
    difference = check_against_onnxruntime(model, onnx_path, check.numpy())
    log(f"ONNX against PyTorch: largest difference {difference:.2e}")
    if difference > 1e-4:
        raise SystemExit("the exported file does not reproduce the model")
    data = onnx_path.read_bytes()
    card["sha256"] = hashlib.sha256(data).hexdigest()
    card["bytes"] = len(data)
    card["initial_regression"] = {
        "refitted_by": "training/refit_prior.py",
        "from": str(args.model),
        "mix": mix,
        "windows": args.windows,
        "seed": args.seed,
        "occlusion": args.occlusion,
        "blazepose_layout": args.blazepose_layout,
        "input_median": input_median,
    }
    (args.out / "hpstm-bodies.json").write_text(json.dumps(card, indent=1))
    log(f"wrote {onnx_path} and its card")


if __name__ == "__main__":
    main()
