"""Trains the covariance of a committed smoother again, with the noise evidence (model.noise_evidence), and exports it.

The trunk (everything that gives the joints) is read back from the ONNX file and frozen: each window's joints and
bone lengths stay what they were; fused poses change only through the precision weights of the fusion. The old linear head
on the decoder's features is kept and trained on, and a small network on those features plus the evidence adds to
it (starting at zero, so training starts from the committed model's covariance). Loss: the Gaussian NLL of single
windows on detached errors, as in stage 3 of train.py, with the same noise mix, drawn bodies and occlusions.

Usage: train_covariance.py --model assets/models/hpstm-bodies.onnx --data training/out/data --out DIR --minutes M
Writes DIR/final.pt (config, state, history) and DIR/hpstm.onnx, and checks the ONNX file against PyTorch.
"""

import argparse
import json
import time
from pathlib import Path

import torch

from bodies import Bodies
from data import WindowSampler, fixed_windows, load_split
from export import check_against_onnxruntime, export_onnx
from model import Hpstm
from reexport import weights_from_onnx
from train import coverage, draw_from_mix, gaussian_nll, log, parse_mix, require_estimator_profile

PROFILES = ("train", "complex", "blazepose")
# The parameters this script trains; everything else is the frozen trunk.
HEADS = ("covariance_head.", "evidence_head.")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, required=True, help="the committed ONNX file (its card beside it)")
    parser.add_argument("--data", type=Path, required=True, help="folder with train/validation .npy/.json")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--minutes", type=float, default=25.0)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--lr", type=float, default=2e-3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--eval-seconds", type=float, default=240.0)
    parser.add_argument("--mix", default="complex:0.55,train:0.2,blazepose:0.25")
    parser.add_argument("--occlusion", type=float, default=0.08)
    parser.add_argument("--blazepose-layout", type=float, default=0.3)
    parser.add_argument("--input-median", action="store_true",
                        help="train on input through a per-coordinate median of three frames (data.median_of_three), "
                             "the input filter the card's `input_filter` then names for the Rust smoother")
    parser.add_argument("--blazepose-profile", type=Path,
                        default=Path(__file__).resolve().parent.parent / "assets/models/noise_blazepose.json")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    budget = args.minutes * 60.0
    card = json.loads(args.model.with_suffix(".json").read_text())
    architecture = dict(card["architecture"])
    base = weights_from_onnx(args.model, architecture)
    architecture["evidence_head"] = True
    model = Hpstm.from_config(architecture)
    missing, unexpected = model.load_state_dict(base.state_dict(), strict=False)
    if unexpected or any(not name.startswith("evidence_head.") for name in missing):
        raise SystemExit(f"weights do not fit: missing {missing}, unexpected {unexpected}")
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(name.startswith(HEADS))
    trained = [p for p in model.parameters() if p.requires_grad]

    mix = parse_mix(args.mix)
    require_estimator_profile(mix, args.blazepose_profile)
    train = load_split(args.data, "train")
    validation = load_split(args.data, "validation")
    bodies = Bodies(train.meta, blazepose_probability=args.blazepose_layout)
    sampler = WindowSampler(train, args.seed, bodies=bodies, occlusion_probability=args.occlusion,
                            input_median=args.input_median)
    checks = {p: fixed_windows(validation, stride=13, limit=400, profile=p, seed=777, bodies=bodies,
                               input_median=args.input_median)
              for p in PROFILES}
    before = {p: coverage(model, *checks[p]) for p in PROFILES}
    log(f"single-window coverage before (1/2/3 sigma): {json.dumps(before)}")

    optimizer = torch.optim.AdamW(trained, lr=args.lr, weight_decay=1e-4)
    history = [{"step": 0, "minutes": 0.0, "coverage_single_window": before}]
    step, last_eval = 0, time.time()
    model.train()
    while time.time() - started < budget:
        profiles = draw_from_mix(mix, sampler.rng, args.batch)
        noisy, clean, valid = sampler.draw(args.batch, profiles)
        joints, _, cholesky, _ = model(noisy)
        _, rotation = model.canonical_frame(noisy)
        residual = ((clean - joints).detach().unsqueeze(-2) @ rotation.transpose(-1, -2)).squeeze(-2)
        loss = gaussian_nll(cholesky, residual, valid)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(trained, 1.0)
        optimizer.step()
        step += 1
        if step % 50 == 0:
            log(f"step {step} nll {loss.item():.3f}")
        if time.time() - last_eval > args.eval_seconds:
            last_eval = time.time()
            entry = {"step": step, "minutes": (time.time() - started) / 60,
                     "coverage_single_window": {p: coverage(model, *checks[p]) for p in PROFILES}}
            history.append(entry)
            log("validation " + json.dumps(entry))
            torch.save({"config": architecture, "state": model.state_dict(), "history": history,
                        "input_median": args.input_median},
                       args.out / "final.pt")
    entry = {"step": step, "minutes": (time.time() - started) / 60,
             "coverage_single_window": {p: coverage(model, *checks[p]) for p in PROFILES}}
    history.append(entry)
    log("final " + json.dumps(entry))
    model.eval()
    torch.save({"config": architecture, "state": model.state_dict(), "history": history,
                "input_median": args.input_median}, args.out / "final.pt")
    export_onnx(model, args.out / "hpstm.onnx")
    noisy = checks["blazepose"][0][:8].numpy()
    difference = check_against_onnxruntime(model, args.out / "hpstm.onnx", noisy)
    log(f"ONNX against PyTorch: largest difference {difference:.2e}")
    if difference > 1e-4:
        raise SystemExit("the exported file does not reproduce the model")
    log(f"done: {step} steps; ONNX at {args.out / 'hpstm.onnx'}")


if __name__ == "__main__":
    main()
