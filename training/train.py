"""Trains the HPSTM-style smoother from scratch on `esfp dataset export` output and exports ONNX.

Curriculum (../shared/design/SMOOTHING.md), scheduled by wall-clock time because the CPU is shared:
  stage 1: clean input, position loss only;
  stage 2: fresh noise every batch (mostly the complex profile, some of the milder train profile), position +
           velocity + acceleration + bone-length losses; early stopping on validation MPJPE;
  stage 3: the covariance heads with the Gaussian NLL (on detached errors, so it calibrates without moving the
           means); AdamW re-initialised, 1e-5 for the trunk. The heads read the decoder's features and the noise
           evidence of the window (model.noise_evidence).

`--init FILE.onnx` continues from a committed model instead (architecture from the card beside it, weights read
back from the graph): stage 1 and the initial regression are skipped, stage 2 starts at once. With `--select`
naming several profiles, stage 2 keeps the checkpoint with the best mean validation MPJPE over them.
"""

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from bodies import Bodies
from data import WindowSampler, fixed_windows, load_split
from export import export_onnx
from noise import ESTIMATOR_MODELS, load_estimator_profile
from reexport import weights_from_onnx
from model import MULTI_CHILD_FRAMES, PARENTS, WINDOW, Hpstm, bone_vectors, default_rest_directions, \
    frame_from_children

CENTRE = WINDOW // 2


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


def derive_rest_directions(joints: np.ndarray, frames: int, seed: int) -> torch.Tensor:
    """Rest directions for the children of the pelvis and spine3 as the data's average in the frame those children
    span, so that the rigid pelvis / shoulder-girdle geometry of the rigs is reproduced exactly by one rotation."""
    rest = default_rest_directions()
    rng = np.random.default_rng(seed)
    sample = torch.from_numpy(joints[rng.integers(0, len(joints), size=min(frames, len(joints)))]).double()
    dirs = sample - sample[:, [max(p, 0) for p in PARENTS]]
    dirs = dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    for joint, (up_c, left_c, right_c) in MULTI_CHILD_FRAMES.items():
        observed = frame_from_children(dirs[:, up_c], dirs[:, left_c], dirs[:, right_c])  # columns fwd, left, up
        for child in (up_c, left_c, right_c):
            local = (observed.transpose(-1, -2) @ dirs[:, child].unsqueeze(-1)).squeeze(-1).mean(0)
            rest[child] = (local / local.norm()).float()
    return rest


def parse_mix(text: str) -> dict:
    """`name:share,name:share` -> {name: share}."""
    return {name: float(share) for name, share in (item.split(":") for item in text.split(","))}


def draw_from_mix(mix: dict, rng: np.random.Generator, batch: int) -> list[str]:
    """One profile name per window, drawn with the mix's shares."""
    names = list(mix)
    shares = np.array([mix[n] for n in names])
    return [names[i] for i in rng.choice(len(names), size=batch, p=shares / shares.sum())]


def require_estimator_profile(mix: dict, path: Path) -> None:
    """Loads the `blazepose` profile from `path` when `mix` names it; stops with a message when the file has none."""
    if "blazepose" in mix and "blazepose" not in ESTIMATOR_MODELS:
        estimator = load_estimator_profile(path)
        if estimator is None:
            raise SystemExit(f"{path}: no blazepose noise profile")
        ESTIMATOR_MODELS["blazepose"] = estimator


def fit_initial_regression(model: Hpstm, sampler: WindowSampler, windows: int, mix: dict) -> None:
    """The closed-form linear prior (`Hpstm.set_initial_regression`) on `windows` full windows of `sampler`, noised
    with the profiles of `mix`: the prior is the minimum-error linear map for that noise, so it must see the noise the
    model will meet (an estimator profile's temporally correlated error needs another filter than `complex`'s)."""
    noisy, clean = [], []
    for _ in range(max(windows // 1024, 1)):
        n, c, valid = sampler.draw(1024, draw_from_mix(mix, sampler.rng, 1024))
        keep = valid.all(dim=1)  # padded windows would teach the regression to copy repeated frames
        noisy.append(n[keep])
        clean.append(c[keep])
    model.set_initial_regression(torch.cat(noisy), torch.cat(clean))


def calibrate_lengths(model: Hpstm, sampler: WindowSampler, windows: int) -> None:
    """Starts the per-bone length factor at the average ratio of true to initial-estimate length: noise makes the
    filtered bones look longer, and the residual model should not have to learn that offset first."""
    noisy, clean, _ = sampler.draw(windows, ["complex"] * (windows * 3 // 4) + ["train"] * (windows - windows * 3 // 4))
    with torch.no_grad():
        initial = model.initial_estimate(model.canonicalise(noisy))
        ratio = bone_vectors(clean).norm(dim=-1).mean(1) / bone_vectors(initial).norm(dim=-1).mean(1)
        model.length_head.bias.copy_(torch.log(ratio).mean(0))


def mpjpe_per_position(model, noisy, clean, batch=256) -> torch.Tensor:
    """Mean joint error in mm per window position, no fusion: [T]."""
    model.eval()
    total = torch.zeros(WINDOW, dtype=torch.float64)
    with torch.no_grad():
        for i in range(0, len(noisy), batch):
            joints, _, _, _ = model(noisy[i : i + batch])
            total += (joints - clean[i : i + batch]).norm(dim=-1).mean(dim=2).sum(dim=0).double()
    model.train()
    return total / len(noisy) * 1000.0


def pose_losses(joints, clean, valid, lengths, weights):
    mask = valid.float()[..., None]
    err = (joints - clean).norm(dim=-1)  # [B,T,24]
    position = (err * mask).sum() / (mask.sum() * 24)
    vel_p, vel_c = joints[:, 1:] - joints[:, :-1], clean[:, 1:] - clean[:, :-1]
    vmask = (valid[:, 1:] & valid[:, :-1]).float()[..., None]
    velocity = ((vel_p - vel_c).norm(dim=-1) * vmask).sum() / (vmask.sum() * 24).clamp_min(1)
    acc_p = vel_p[:, 1:] - vel_p[:, :-1]
    acc_c = vel_c[:, 1:] - vel_c[:, :-1]
    amask = (valid[:, 2:] & valid[:, 1:-1] & valid[:, :-2]).float()[..., None]
    acceleration = ((acc_p - acc_c).norm(dim=-1) * amask).sum() / (amask.sum() * 24).clamp_min(1)
    # Canonical lengths: the clean window's (constant within a clip).
    canonical = bone_vectors(clean).norm(dim=-1).mean(dim=1)
    bone = ((lengths - canonical) * 100.0).pow(2).mean() * 0.01  # MSE in cm^2, scaled to metres' weight
    total = position + weights["velocity"] * velocity + weights["acceleration"] * acceleration \
        + weights["bone"] * bone
    return total, {"pos_mm": position.item() * 1000, "vel_mm": velocity.item() * 1000,
                   "acc_mm": acceleration.item() * 1000, "bone": bone.item()}


def gaussian_nll(cholesky, residual, valid):
    """0.5 |L^-1 r|^2 + sum log L_kk + 1.5 log 2 pi per joint, L in metres, canonical frame."""
    solved = torch.linalg.solve_triangular(cholesky, residual.unsqueeze(-1), upper=False).squeeze(-1)
    diag = torch.diagonal(cholesky, dim1=-2, dim2=-1)
    nll = 0.5 * solved.pow(2).sum(-1) + torch.log(diag).sum(-1) + 1.5 * math.log(2 * math.pi)
    mask = valid.float()[..., None]
    return (nll * mask).sum() / (mask.sum() * 24)


def coverage(model, noisy, clean, batch=256):
    """Fraction of ground-truth joints within 1, 2, 3 sigma of single-window predictions."""
    model.eval()
    hits = torch.zeros(3, dtype=torch.float64)
    count = 0
    with torch.no_grad():
        for i in range(0, len(noisy), batch):
            joints, covariance, _, _ = model(noisy[i : i + batch])
            r = (clean[i : i + batch] - joints).double().unsqueeze(-1)
            m2 = (r.transpose(-1, -2) @ torch.linalg.solve(covariance.double(), r)).squeeze(-1).squeeze(-1)
            for k in range(3):
                hits[k] += (m2 <= (k + 1) ** 2).sum()
            count += m2.numel()
    model.train()
    return (hits / count).tolist()


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="folder with train/validation .npy/.json")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--minutes", type=float, default=55.0, help="wall-clock budget for all three stages")
    parser.add_argument("--dim", type=int, default=128)
    parser.add_argument("--heads", type=int, default=4)
    parser.add_argument("--layers", type=int, default=3, help="encoder layers = decoder layers")
    parser.add_argument("--ff", type=int, default=256)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--rank", type=int, default=192, help="rank of the initial linear regression")
    parser.add_argument("--regression-windows", type=int, default=16384)
    parser.add_argument("--regression-mix", default="complex:0.75,train:0.25",
                        help="noise profiles the linear prior is fitted on, with their shares (the committed trunk's "
                             "was fitted on these two; see refit_prior.py for what the estimator profile adds)")
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1,
                        help="1: with other jobs on the cores, 2 threads ran 20x slower (spin contention)")
    parser.add_argument("--eval-seconds", type=float, default=150.0)
    parser.add_argument("--val-windows", type=int, default=1500)
    parser.add_argument("--patience", type=int, default=6, help="evaluations without improvement before stage 3")
    parser.add_argument("--mix", default="complex:0.55,train:0.2,blazepose:0.25",
                        help="noise profiles of stages 2-3 with their shares; an estimator profile (blazepose) "
                             "joins once its file exists (re-checked at every validation) and its share goes to "
                             "the others until then")
    parser.add_argument("--blazepose-profile", type=Path,
                        default=Path(__file__).resolve().parent.parent / "assets/models/noise_blazepose.json")
    parser.add_argument("--occlusion", type=float, default=0.08,
                        help="fraction of noisy windows in which one limb is hidden for a while (data.occlude)")
    parser.add_argument("--own-bodies", action="store_true",
                        help="train on the clips' own skeletons only (no retargeting onto drawn bodies)")
    parser.add_argument("--blazepose-layout", type=float, default=0.3,
                        help="fraction of windows given the estimator's joint layout (estimate::smpl)")
    parser.add_argument("--no-evidence-head", action="store_true",
                        help="the covariance from the decoder's features only (model.noise_evidence not used)")
    parser.add_argument("--fixed-rest", action="store_true",
                        help="one rest layout for every window instead of the window's own (Hpstm.window_rest)")
    parser.add_argument("--input-median", action="store_true",
                        help="the noisy input through a median of three frames (data.median_of_three), as the Rust "
                             "smoother applies it when the card's input_filter says so")
    parser.add_argument("--init", type=Path,
                        help="continue from this ONNX file (its card beside it) instead of starting from scratch")
    parser.add_argument("--select", default="complex",
                        help="validation profiles whose mean centre MPJPE picks the stage-2 checkpoint")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    mix = parse_mix(args.mix)
    regression_mix = parse_mix(args.regression_mix)

    def refresh_estimator_profiles():
        if "blazepose" in mix and "blazepose" not in ESTIMATOR_MODELS:
            model = load_estimator_profile(args.blazepose_profile)
            if model is not None:
                ESTIMATOR_MODELS["blazepose"] = model
                log(f"noise: blazepose profile {args.blazepose_profile} joins the mix")

    def draw_profiles(batch: int) -> list[str]:
        available = {n: share for n, share in mix.items() if n != "blazepose" or n in ESTIMATOR_MODELS}
        return draw_from_mix(available, sampler.rng, batch)

    refresh_estimator_profiles()
    torch.manual_seed(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    budget = args.minutes * 60.0
    started = time.time()
    stage1_end, stage2_end = (0.0 if args.init else 0.03 * budget), 0.85 * budget

    train = load_split(args.data, "train")
    validation = load_split(args.data, "validation")
    log(f"train {len(train.joints)} frames / {len(train.clip_starts)} clips; "
        f"validation {len(validation.joints)} frames / {len(validation.clip_starts)} clips")
    bodies = None if args.own_bodies else Bodies(train.meta, blazepose_probability=args.blazepose_layout)
    if bodies is not None:
        log(f"bodies: {json.dumps(bodies.describe())}")
    sampler = WindowSampler(train, args.seed, bodies=bodies, occlusion_probability=args.occlusion,
                            input_median=args.input_median)
    val_noisy, val_clean = fixed_windows(validation, stride=7, limit=args.val_windows, profile="complex", seed=12345,
                                         input_median=args.input_median)
    # The complex set is the performers' own bodies (the history's figure since the first model); any other
    # profile is measured on drawn bodies, where the cross-skeleton results live.
    selection = args.select.split(",")
    other_sets = {p: fixed_windows(validation, stride=7, limit=args.val_windows, profile=p, seed=12345,
                                   bodies=bodies, input_median=args.input_median)
                  for p in selection if p != "complex"}

    def other_centres() -> dict:
        """Centre MPJPE (mm) on the selection's sets other than `complex`, keyed as the history records them."""
        return {f"val_{p}_centre_mm": mpjpe_per_position(model, *windows)[CENTRE].item()
                for p, windows in other_sets.items()}

    if bodies is not None:
        varied_noisy, varied_clean = fixed_windows(validation, stride=11, limit=300, profile="complex", seed=54321,
                                                   bodies=bodies, input_median=args.input_median)
    if args.init:
        config = dict(json.loads(args.init.with_suffix(".json").read_text())["architecture"])
        model = weights_from_onnx(args.init, config).train()
        log(f"continuing from {args.init}: {json.dumps(config)}")
    else:
        rest = derive_rest_directions(train.joints, 50000, args.seed)
        model = Hpstm(args.dim, args.heads, args.layers, args.layers, args.ff, rest_directions=rest,
                      initial_rank=args.rank, adaptive_rest=not args.fixed_rest,
                      evidence_head=not args.no_evidence_head)
        require_estimator_profile(regression_mix, args.blazepose_profile)
        fit_initial_regression(model, sampler, args.regression_windows, regression_mix)
        calibrate_lengths(model, sampler, 2048)
        config = {"dim": args.dim, "heads": args.heads, "encoder_layers": args.layers,
                  "decoder_layers": args.layers, "ff": args.ff, "window": WINDOW, "initial_rank": args.rank,
                  "adaptive_rest": not args.fixed_rest, "evidence_head": not args.no_evidence_head}
    log(f"parameters: {sum(p.numel() for p in model.parameters())}")
    per_position = mpjpe_per_position(model, val_noisy, val_clean)
    noisy_mm = (val_noisy - val_clean).norm(dim=-1).mean().item() * 1000
    log(f"validation (complex): noisy {noisy_mm:.2f} mm; initial estimate centre {per_position[CENTRE]:.2f} "
        f"k2 {per_position[WINDOW - 3]:.2f} k0 {per_position[WINDOW - 1]:.2f} mm")
    for key, centre in other_centres().items():
        log(f"{key}: {centre:.2f}")

    history = []

    def save(path: Path, extra: dict):
        torch.save({"config": config, "state": model.state_dict(), **extra}, path)

    heads = ("covariance_head", "evidence_head")
    cov_params = [p for n, p in model.named_parameters() if n.startswith(heads)]
    trunk_params = [p for n, p in model.named_parameters()
                    if p.requires_grad and not n.startswith(heads)]
    optimizer = torch.optim.AdamW(trunk_params, lr=args.lr, weight_decay=1e-4)
    stage = 1
    best = float("inf")
    since_best = 0
    step = 0
    last_eval = time.time()
    last_export = time.time()
    weights = {"velocity": 0.0, "acceleration": 0.0, "bone": 0.0}
    lr_scale = 1.0
    while True:
        elapsed = time.time() - started
        if elapsed > budget:
            break
        if stage == 1 and elapsed > stage1_end:
            stage = 2
            weights = {"velocity": 0.5, "acceleration": 0.5, "bone": 0.3}
            log("stage 2: noise, velocity/acceleration/bone losses")
        if stage == 2 and (elapsed > stage2_end or since_best >= args.patience):
            stage = 3
            best_state = torch.load(args.out / "best.pt")["state"]
            model.load_state_dict(best_state)
            optimizer = torch.optim.AdamW([{"params": trunk_params, "lr": 1e-5},
                                           {"params": cov_params, "lr": 3e-3}], weight_decay=1e-4)
            log(f"stage 3: covariance head, NLL; best stage-2 checkpoint restored (val {best:.2f} mm)")
            stage3_started = time.time()

        if stage == 1:
            noisy, clean, valid = sampler.draw(args.batch, None)
        else:
            noisy, clean, valid = sampler.draw(args.batch, draw_profiles(args.batch))

        # Linear warm-up, then a cosine decay to 10% over stages 1-2.
        if stage < 3:
            progress = min(elapsed / stage2_end, 1.0)
            lr = args.lr * min(1.0, (step + 1) / 200) * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress)))
            for group in optimizer.param_groups:
                group["lr"] = lr * lr_scale
        joints, _, cholesky, lengths = model(noisy)
        loss, parts = pose_losses(joints, clean, valid, lengths, weights)
        if stage == 3:
            # Residual in the canonical frame the Cholesky factor lives in.
            _, rotation = model.canonical_frame(noisy)
            residual = ((clean - joints).detach().unsqueeze(-2) @ rotation.transpose(-1, -2)).squeeze(-2)
            nll = gaussian_nll(cholesky, residual, valid)
            loss = loss + 1e-2 * nll
            parts["nll"] = nll.item()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        step += 1
        if step % 50 == 0:
            log(f"stage {stage} step {step} " + " ".join(f"{k} {v:.3f}" for k, v in parts.items()))

        if time.time() - last_eval > args.eval_seconds or time.time() - started > budget:
            last_eval = time.time()
            refresh_estimator_profiles()
            per_position = mpjpe_per_position(model, val_noisy, val_clean)
            centre = per_position[CENTRE].item()
            entry_extra = other_centres()
            score = float(np.mean(list(entry_extra.values()) + ([centre] if "complex" in selection else [])))
            entry = {"step": step, "stage": stage, "minutes": (time.time() - started) / 60,
                     "val_centre_mm": centre, "val_k2_mm": per_position[WINDOW - 3].item(),
                     "val_k0_mm": per_position[WINDOW - 1].item(), "val_mean_mm": per_position.mean().item()}
            if bodies is not None:
                entry["val_drawn_bodies_centre_mm"] = mpjpe_per_position(model, varied_noisy, varied_clean)[
                    CENTRE].item()
            if stage == 3:
                entry["coverage_single_window"] = coverage(model, val_noisy[:500], val_clean[:500])
            entry.update(entry_extra)
            entry["selection_mm"] = score
            history.append(entry)
            log("validation " + json.dumps(entry))
            if stage == 2:
                if score < best - 0.05:
                    best, since_best = score, 0
                    save(args.out / "best.pt", {"history": history})
                else:
                    since_best += 1
            if stage == 3:
                save(args.out / "final.pt", {"history": history})
            if stage >= 2 and time.time() - last_export > 600:
                last_export = time.time()
                export_onnx(model, args.out / "hpstm.onnx")
                log("interim ONNX exported")

    if stage < 3:
        model.load_state_dict(torch.load(args.out / "best.pt")["state"])
    save(args.out / "final.pt", {"history": history})
    export_onnx(model, args.out / "hpstm.onnx")
    (args.out / "history.json").write_text(json.dumps(history, indent=1))
    log(f"done: {step} steps, best stage-2 validation centre MPJPE {best:.2f} mm; ONNX at {args.out / 'hpstm.onnx'}")


if __name__ == "__main__":
    main()
