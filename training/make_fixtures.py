"""Writes the committed test fixtures of the Rust side (no shared data is copied: inputs are synthetic).

- tests/fixtures/hpstm_noise_stats.json: statistics of this package's torch noise (noise.py) on a fixed pose,
  per corruption and for the full profiles; tests/hpstm_noise_parity.rs computes the same statistics with the Rust
  `esfp::noise` and compares.
- tests/fixtures/hpstm_parity.json: a short synthetic noisy clip, the PyTorch model's raw output for two of its
  windows, and the fused output of the full smoother (precision and uniform fusion, look-ahead 30 and 2) computed by
  an independent NumPy implementation of the window/fusion rules; tests/hpstm_parity.rs checks Rust equals them
  within 1e-4.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from export import load_checkpoint
from model import PARENTS, WINDOW, Exported, bone_vectors
from noise import PROFILES, Profile, corrupt, corrupt_estimator, load_estimator_profile
from synthetic import clip

FIXTURE_POSE_SEED = 3


def noise_statistics(pose: np.ndarray, frames: int, seed: int) -> dict:
    clean = torch.from_numpy(np.repeat(pose[None], frames, axis=0)).double().unsqueeze(0)
    generator = torch.Generator().manual_seed(seed)
    none = PROFILES["none"]
    stats = {}

    def run(profile: Profile) -> torch.Tensor:
        return corrupt(clean, profile, generator)[0] - clean[0]

    complex_ = PROFILES["complex"]
    stats["gaussian_std_m"] = run(replace(none, gaussian_sigma_m=complex_.gaussian_sigma_m)).std().item()
    noisy = corrupt(clean, replace(none, bone_scale=complex_.bone_scale), generator)[0]
    ratio = bone_vectors(noisy).norm(dim=-1) / bone_vectors(clean[0]).norm(dim=-1)
    stats["bone_ratio_std"] = ratio.std().item()
    stats["bone_ratio_mean"] = ratio.mean().item()
    temporal = run(replace(none, temporal_sigma_m=complex_.temporal_sigma_m, temporal_width=7))
    stats["temporal_std_m"] = temporal.std().item()
    centred = temporal - temporal.mean(0)
    stats["temporal_lag1_autocorrelation"] = ((centred[1:] * centred[:-1]).mean() / centred.pow(2).mean()).item()
    stats["temporal_lag7_autocorrelation"] = ((centred[7:] * centred[:-7]).mean() / centred.pow(2).mean()).item()
    outliers = run(replace(none, outlier_probability=0.02, outlier_amplitude_m=complex_.outlier_amplitude_m))
    hit = outliers.abs().amax(-1) > 0
    stats["outlier_rate_at_p0.02"] = hit.double().mean().item()
    stats["outlier_mean_abs_m"] = outliers[hit].abs().mean().item()
    for name in ("train", "complex"):
        error = run(PROFILES[name]).norm(dim=-1)
        stats[f"{name}_mean_error_m"] = error.mean().item()
        stats[f"{name}_median_error_m"] = error.median().item()
    stats.update(estimator_statistics(pose, seed))
    return stats


BLAZEPOSE_SEQUENCES, BLAZEPOSE_FRAMES = 64, 400


def estimator_statistics(pose: np.ndarray, seed: int) -> dict:
    """The `blazepose` profile (assets/models/noise_blazepose.json) on the fixed pose: many short sequences, since
    each draws its own camera azimuth."""
    model = load_estimator_profile(Path(__file__).resolve().parent.parent / "assets/models/noise_blazepose.json")
    clean = torch.from_numpy(np.repeat(pose[None, None], BLAZEPOSE_FRAMES, axis=1)).float()
    clean = clean.expand(BLAZEPOSE_SEQUENCES, -1, -1, -1).contiguous()
    noisy = corrupt_estimator(clean, model, torch.Generator().manual_seed(seed)).double()
    error = noisy - clean.double()
    lengths = bone_vectors(noisy).norm(dim=-1)  # [S, F, 23]
    return {
        "blazepose_mean_error_m": error.norm(dim=-1).mean().item(),
        "blazepose_median_error_m": error.norm(dim=-1).median().item(),
        "blazepose_vertical_std_m": error[..., 2].std().item(),
        "blazepose_bone_std_m": lengths.std(dim=1).mean().item(),
    }


def fuse_reference(window_joints, window_cov, frames: int, lookahead: int, precision: bool) -> np.ndarray:
    """Independent statement of the rules in src/smooth/hpstm.rs: window ending at e (0..frames-1+lookahead)
    predicts frame e-30+p at position p; a frame uses positions >= 30-lookahead; fusion per joint."""
    info = np.zeros((frames, 24, 3, 3))
    vec = np.zeros((frames, 24, 3))
    count = np.zeros(frames)
    for e in range(frames + lookahead):
        for p in range(WINDOW - 1 - lookahead, WINDOW):
            f = e - (WINDOW - 1) + p
            if f < 0 or f >= frames:
                continue
            mean, cov = window_joints[e][p], window_cov[e][p]
            if precision:
                inv = np.linalg.inv(0.5 * (cov + np.swapaxes(cov, -1, -2)) + 1e-10 * np.eye(3))
                info[f] += inv
                vec[f] += (inv @ mean[..., None])[..., 0]
            else:
                vec[f] += mean
            count[f] += 1
    if precision:
        return (np.linalg.inv(info) @ vec[..., None])[..., 0]
    return vec / count[:, None, None]


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--fixtures", type=Path, required=True)
    parser.add_argument("--model", default="assets/models/hpstm.onnx",
                        help="the committed file the checkpoint was exported to (recorded in the fixture)")
    args = parser.parse_args()
    args.fixtures.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(FIXTURE_POSE_SEED)
    pose = clip(rng, 1)[0].astype(np.float64)
    stats = noise_statistics(pose, 20000, seed=11)
    (args.fixtures / "hpstm_noise_stats.json").write_text(json.dumps(
        {"pose_m": pose.round(6).tolist(), "parents": PARENTS, "frames": 20000, "statistics": stats,
         "generated_by": "training/make_fixtures.py (torch noise.py)"}, indent=1) + "\n")

    model = Exported(load_checkpoint(args.checkpoint))
    frames = 40
    clean = torch.from_numpy(clip(np.random.default_rng(5), frames)).float().unsqueeze(0)
    noisy = corrupt(clean.double(), PROFILES["complex"], torch.Generator().manual_seed(9))[0].float()
    noisy_np = noisy.numpy().astype(np.float64).round(7)  # exactly what the Rust test reads
    ends = range(frames + WINDOW)
    windows = np.stack([noisy_np[np.clip(np.arange(e - WINDOW + 1, e + 1), 0, frames - 1)] for e in ends])
    with torch.no_grad():
        joints, cov = model(torch.from_numpy(windows).float())
    joints, cov = joints.double().numpy(), cov.double().numpy()
    fused = {}
    for lookahead in (WINDOW - 1, 2):
        for precision in (True, False):
            name = ("hpstm" if lookahead == WINDOW - 1 else f"hpstm-k{lookahead}") + ("" if precision else "-uniform")
            fused[name] = fuse_reference(joints, cov, frames, lookahead, precision).round(7).tolist()
    fixture = {
        "generated_by": "training/make_fixtures.py",
        "model": args.model,
        "tolerance_m": 1e-4,
        "noisy_m": noisy_np.tolist(),
        "raw_windows": {"ends": [5, 20], "joints_m": joints[[5, 20]].round(7).tolist(),
                        "covariance_m2": cov[[5, 20]].round(10).tolist()},
        "fused": fused,
    }
    (args.fixtures / "hpstm_parity.json").write_text(json.dumps(fixture) + "\n")


if __name__ == "__main__":
    main()
