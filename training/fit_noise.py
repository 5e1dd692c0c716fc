"""Fits the `blazepose` noise profile to the estimator's real output and writes the profile and a report.

Usage: fit_noise.py --joints A.json B.json ... --out assets/models/noise_blazepose.json --report DIR

Input: joint files of `esfp estimate` (camera frame: x right, y down, z forward, metres). There is no ground truth,
so the noise is what the raw estimate does around a heavy smoothing of itself (`reference`: a 5-frame median, then a
cubic Savitzky-Golay fit over `--window-s` seconds). Measured per joint, in the camera's axes:

- the residual along the camera ray (depth) and across it (image plane), split into a part shared by all joints of a
  frame (the whole body jumping in depth or sideways) and each joint's own part: robust sd (1.4826 MAD) and lag-1
  autocorrelation, with the temporal spectrum for the report;
- outliers: joints whose residual exceeds 4 robust sd (rate and their sd);
- left/right swaps: frames where the raw left and right wrists (ankles) sit closer to the other side's reference;
- dropped frames: `joints: null` entries.

The profile is an AR(1) model per joint and axis class (model in `noise.py` / `esfp::noise`). Its parameters are not
the raw measurements: a heavy smoothing also absorbs part of slow noise, so the fit simulates the model on the
reference motion, measures the simulated residual against the same smoothing and corrects sd and correlation until
the simulated statistics match the measured ones. The report lists measured vs simulated statistics (sd per axis
class, lag-1 correlation, bone-length sd, swap and drop rates) and plots the spectra. What it cannot see: noise
slower than the smoothing window (a depth bias that drifts over seconds) is indistinguishable from motion.
"""

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from model import PARENTS
from noise import SWAP_CHAINS, corrupt_estimator

FPS_OUT = 30.0  # the profile is defined per frame at the rate every clip is resampled to


def load_joints(path: Path):
    data = json.loads(path.read_text())
    frames = data["frames"]
    joints = np.full((len(frames), 24, 3), np.nan)
    for i, frame in enumerate(frames):
        if frame.get("joints") is not None:
            joints[i] = np.array(frame["joints"])
    fps = data.get("fps") or 30.0
    return joints, float(fps)


def savgol_coefficients(window: int, order: int = 3) -> np.ndarray:
    half = window // 2
    t = np.arange(-half, half + 1, dtype=np.float64)
    design = np.vander(t, order + 1, increasing=True)
    return np.linalg.pinv(design)[0]  # value at the centre


def fill_gaps(x: np.ndarray) -> np.ndarray:
    """Linear interpolation over NaN frames (axis 0), per coordinate."""
    out = x.copy()
    flat = out.reshape(len(x), -1)
    t = np.arange(len(x))
    good = ~np.isnan(flat[:, 0])
    for c in range(flat.shape[1]):
        flat[:, c] = np.interp(t, t[good], flat[good, c])
    return out


def reference(raw: np.ndarray, window: int) -> np.ndarray:
    """Heavy smoothing: 5-frame running median (removes outliers and swaps), then cubic Savitzky-Golay."""
    x = fill_gaps(raw)
    padded = np.concatenate([x[:2][::-1], x, x[-2:][::-1]])
    med = np.median(np.stack([padded[k : k + len(x)] for k in range(5)]), axis=0)
    coefficients = savgol_coefficients(window)
    half = window // 2
    padded = np.concatenate([med[:half][::-1], med, med[-half:][::-1]])
    return np.tensordot(coefficients, np.stack([padded[k : k + len(x)] for k in range(window)]), axes=1)


def camera_axes(ref: np.ndarray):
    """Per frame and joint: ray (unit position), across (horizontal in the image) and vertical unit vectors."""
    ray = ref / np.linalg.norm(ref, axis=-1, keepdims=True)
    down = np.array([0.0, 1.0, 0.0])
    across = np.cross(down, ray)
    across /= np.linalg.norm(across, axis=-1, keepdims=True)
    vertical = np.cross(ray, across)
    return across, vertical, ray


def robust_sd(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if len(x) else 0.0


def lag1(x: np.ndarray) -> float:
    """Lag-1 autocorrelation along axis 0 of [frames, ...] (NaN frames skipped), pooled over the other axes."""
    a, b = x[:-1], x[1:]
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    return float((a * b).sum() / max(np.sqrt((a * a).sum() * (b * b).sum()), 1e-12))


def decompose(raw: np.ndarray, ref: np.ndarray):
    """Residual components: shared (frame mean over joints) and own, each along the ray and in the plane."""
    residual = raw - ref
    across, vertical, ray = camera_axes(ref)
    shared = np.nanmean(residual, axis=1, keepdims=True)  # [F, 1, 3]
    own = residual - shared
    body_ray = camera_axes(ref.mean(axis=1, keepdims=True))
    project = lambda v, axes: np.stack([(v * a).sum(-1) for a in axes], -1)  # [F, J, 3]: across, vertical, ray
    return project(shared, body_ray), project(own, (across, vertical, ray))


def statistics(raw: np.ndarray, ref: np.ndarray, fps: float) -> dict:
    shared, own = decompose(raw, ref)
    inlier_scale = np.array([robust_sd(own[:, j, :2]) for j in range(24)])
    norm = np.linalg.norm(own, axis=-1)
    outlier = norm > 4.0 * np.maximum(np.array([robust_sd(own[:, j]) for j in range(24)]), 1e-4)[None] * math.sqrt(3)
    clean_own = np.where(outlier[..., None], np.nan, own)
    to30 = lambda rho: float(max(rho, 1e-3) ** (fps / FPS_OUT)) if rho > 0 else 0.0
    per_joint = [{"plane_sigma_m": robust_sd(clean_own[:, j, :2]), "ray_sigma_m": robust_sd(clean_own[:, j, 2]),
                  "plane_rho": to30(lag1(clean_own[:, j, :2])), "ray_rho": to30(lag1(clean_own[:, j, 2]))}
                 for j in range(24)]
    common = {"plane_sigma_m": robust_sd(shared[:, 0, :2]), "ray_sigma_m": robust_sd(shared[:, 0, 2]),
              "plane_rho": to30(lag1(shared[:, 0, :2])), "ray_rho": to30(lag1(shared[:, 0, 2]))}
    # How joints move together: the correlation between joints of the own residual (image-plane axes pooled),
    # whose Cholesky factor mixes independent per-joint processes into correlated ones. Limbs and interpolated
    # joints err together, which is why raw bone lengths vary far less than independent joint noise would make them.
    correlation = {}
    for kind, axes in (("plane", [0, 1]), ("ray", [2])):
        rows = np.concatenate([clean_own[:, :, a] for a in axes])  # [frames * axes, 24]
        rows = rows[np.isfinite(rows).all(axis=1)]
        correlation[kind] = np.corrcoef(rows.T) if len(rows) > 2 else np.eye(24)
    valid = np.isfinite(raw[:, 0, 0])
    swaps = []
    for left, right in SWAP_CHAINS:
        l, r = left[2], right[2]  # wrists, ankles
        straight = np.linalg.norm(raw[:, l] - ref[:, l], axis=-1) + np.linalg.norm(raw[:, r] - ref[:, r], axis=-1)
        crossed = np.linalg.norm(raw[:, l] - ref[:, r], axis=-1) + np.linalg.norm(raw[:, r] - ref[:, l], axis=-1)
        swaps.append(valid & (crossed + 0.05 < straight))
    swapped = np.stack(swaps)
    bones = np.linalg.norm(raw[:, 1:] - raw[:, PARENTS[1:]], axis=-1)
    return {"per_joint": per_joint, "common": common, "correlation": correlation,
            "outlier_rate": float(outlier[valid].mean()),
            "outlier_sigma_m": robust_sd(own[outlier]) if outlier.any() else 0.0,
            "swap_rate": float(swapped[:, valid].mean()), "swap_mean_frames": mean_run(swapped),
            "drop_rate": float((~valid).mean()), "drop_mean_frames": mean_run(~valid[None]),
            "bone_std_mm": float(np.nanmean(np.nanstd(bones, axis=0)) * 1000),
            "plane_sd_mm": 1000 * robust_sd(clean_own[..., :2]), "ray_sd_mm": 1000 * robust_sd(clean_own[..., 2]),
            "plane_lag1": lag1(clean_own[..., :2]), "ray_lag1": lag1(clean_own[..., 2]),
            "spectrum": spectrum(clean_own, fps)}


def mean_run(flags: np.ndarray) -> float:
    runs = []
    for row in np.atleast_2d(flags):
        count = 0
        for f in row:
            if f:
                count += 1
            elif count:
                runs.append(count)
                count = 0
        if count:
            runs.append(count)
    return float(np.mean(runs)) if runs else 0.0


def spectrum(own: np.ndarray, fps: float, segment: int = 32):
    """Mean power spectrum (Welch, Hann window) of the own residual, image plane and ray: (Hz, plane, ray)."""
    x = np.nan_to_num(own)
    hann = np.hanning(segment)
    powers = []
    for start in range(0, len(x) - segment + 1, segment // 2):
        piece = x[start : start + segment] * hann[:, None, None]
        powers.append(np.abs(np.fft.rfft(piece, axis=0)) ** 2)
    if not powers:
        return {"hz": [], "plane": [], "ray": []}
    power = np.mean(powers, axis=0)  # [freq, J, 3]
    return {"hz": np.fft.rfftfreq(segment, 1 / fps).tolist(), "plane": power[..., :2].mean((1, 2)).tolist(),
            "ray": power[..., 2].mean(1).tolist()}


def mixing(correlation: np.ndarray) -> list:
    """Symmetric square root of a correlation matrix (nearest positive definite: eigenvalues floored at 1e-3, unit
    diagonal restored): symmetric, so a heavy-tail innovation of one joint spreads to the joints it correlates with
    and not along the joint numbering as a Cholesky factor would."""
    values, vectors = np.linalg.eigh((correlation + correlation.T) / 2)
    c = (vectors * np.maximum(values, 1e-3)) @ vectors.T
    d = np.sqrt(np.diag(c))
    c = c / d[:, None] / d[None, :]
    values, vectors = np.linalg.eigh(c)
    return ((vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T).tolist()


def model_from(stats: dict) -> dict:
    return {"joints": [dict(j) for j in stats["per_joint"]], "common": dict(stats["common"]),
            "plane_mixing": mixing(stats["correlation"]["plane"]),
            "ray_mixing": mixing(stats["correlation"]["ray"]),
            "outlier_probability": stats["outlier_rate"],
            "outlier_scale": stats["outlier_sigma_m"] / max(0.001 * stats["ray_sd_mm"], 1e-6),
            "swap_probability": stats["swap_rate"], "swap_mean_frames": max(stats["swap_mean_frames"], 1.0),
            "drop_probability": stats["drop_rate"], "drop_mean_frames": max(stats["drop_mean_frames"], 1.0)}


def pooled(per_clip: list[dict], weights: list[float]) -> dict:
    """Frame-weighted average of per-clip statistics (sd pooled as rms)."""
    w = np.array(weights) / sum(weights)
    rms = lambda values: float(np.sqrt((w * np.array(values) ** 2).sum()))
    mean = lambda values: float((w * np.array(values)).sum())
    out = {"per_joint": [], "common": {}}
    for j in range(24):
        entry = {}
        for key in ("plane_sigma_m", "ray_sigma_m"):
            entry[key] = rms([s["per_joint"][j][key] for s in per_clip])
        for key in ("plane_rho", "ray_rho"):
            entry[key] = mean([s["per_joint"][j][key] for s in per_clip])
        out["per_joint"].append(entry)
    for key in ("plane_sigma_m", "ray_sigma_m"):
        out["common"][key] = rms([s["common"][key] for s in per_clip])
    for key in ("plane_rho", "ray_rho"):
        out["common"][key] = mean([s["common"][key] for s in per_clip])
    for key in ("outlier_rate", "swap_rate", "drop_rate", "swap_mean_frames", "drop_mean_frames", "bone_std_mm",
                "plane_sd_mm", "ray_sd_mm", "plane_lag1", "ray_lag1"):
        out[key] = mean([s[key] for s in per_clip])
    out["outlier_sigma_m"] = rms([s["outlier_sigma_m"] for s in per_clip])
    out["correlation"] = {kind: sum(wk * s["correlation"][kind] for wk, s in zip(w, per_clip))
                          for kind in ("plane", "ray")}
    return out


def simulate(model: dict, references: list[np.ndarray], fps_list: list[float], window_frames: list[int], seed: int):
    """The model's noise on each reference motion (in the camera frame, ray = each joint's line of sight
    approximated by the body's), measured like the real estimate. The model is per 30 fps frame: it runs at
    30 fps on the reference resampled to 30 fps and the result is sampled back to the clip's rate."""
    stats, weights = [], []
    generator = torch.Generator().manual_seed(seed)
    for ref, fps, window in zip(references, fps_list, window_frames):
        body_ray = ref.mean(axis=(0, 1))
        body_ray /= np.linalg.norm(body_ray)
        across = np.cross([0.0, 1.0, 0.0], body_ray)
        across /= np.linalg.norm(across)
        vertical = np.cross(body_ray, across)
        t_in = np.arange(len(ref)) / fps
        t30 = np.arange(0, t_in[-1], 1 / FPS_OUT)
        ref30 = np.stack([np.stack([np.interp(t30, t_in, ref[:, j, c]) for c in range(3)], -1) for j in range(24)], 1)
        axes = tuple(torch.tensor(a, dtype=torch.float32)[None] for a in (across, vertical, body_ray))
        noisy30 = corrupt_estimator(torch.from_numpy(ref30).float()[None], model, generator, axes)[0].double().numpy()
        noisy = np.stack([np.stack([np.interp(t_in, t30, noisy30[:, j, c]) for c in range(3)], -1)
                          for j in range(24)], 1)
        stats.append(statistics(noisy, reference(noisy, window), fps))
        weights.append(len(ref))
    result = pooled(stats, weights)
    result["per_clip"] = stats
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--joints", type=Path, nargs="+", required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--report", type=Path, required=True)
    parser.add_argument("--window-s", type=float, default=0.55, help="Savitzky-Golay window of the reference")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--max-rho", type=float, default=0.99,
                        help="cap on every lag-1 correlation (per 30 fps frame) the fit may choose: noise slower "
                             "than the reference smoothing's window is invisible to the fit, and an uncapped "
                             "correction turns unexplained residual into slow drift")
    args = parser.parse_args()
    per_clip, weights, references, fps_list, windows = [], [], [], [], []
    for path in args.joints:
        raw, fps = load_joints(path)
        window = int(round(args.window_s * fps)) | 1
        ref = reference(raw, window)
        per_clip.append(statistics(raw, ref, fps))
        weights.append(int(np.isfinite(raw[:, 0, 0]).sum()))
        references.append(ref)
        fps_list.append(fps)
        windows.append(window)
    measured = pooled(per_clip, weights)
    model = model_from(measured)
    history = []
    for iteration in range(args.iterations + 1):
        simulated = simulate(model, references, fps_list, windows, seed=iteration)
        history.append({"iteration": iteration, **{k: simulated[k] for k in (
            "plane_sd_mm", "ray_sd_mm", "plane_lag1", "ray_lag1", "bone_std_mm", "outlier_rate", "swap_rate")}})
        if iteration == args.iterations:
            break
        # Correct each parameter by the ratio of measured to simulated statistic (sd), or the difference (rho).
        for j in range(24):
            for kind in ("plane", "ray"):
                m, s = measured["per_joint"][j], simulated["per_joint"][j]
                entry = model["joints"][j]
                entry[f"{kind}_sigma_m"] *= m[f"{kind}_sigma_m"] / max(s[f"{kind}_sigma_m"], 1e-6)
                entry[f"{kind}_rho"] = float(np.clip(entry[f"{kind}_rho"] + m[f"{kind}_rho"] - s[f"{kind}_rho"],
                                                     0.0, args.max_rho))
        for kind in ("plane", "ray"):
            m, s, entry = measured["common"], simulated["common"], model["common"]
            entry[f"{kind}_sigma_m"] *= m[f"{kind}_sigma_m"] / max(s[f"{kind}_sigma_m"], 1e-6)
            entry[f"{kind}_rho"] = float(np.clip(entry[f"{kind}_rho"] + m[f"{kind}_rho"] - s[f"{kind}_rho"], 0.0,
                                                 args.max_rho))
        # The heavy tail is taken as measured (rate and size relative to the inliers): corrected by the loop it
        # trades rate against size without converging, since outliers also widen the robust sd they are judged by.
        for key, stat in (("swap_probability", "swap_rate"),):
            model[key] = float(np.clip(model[key] * measured[stat] / max(simulated[stat], 1e-6), 0.0,
                                       30.0 if key == "outlier_scale" else 0.2)) \
                if simulated[stat] > 0 else model[key]
    for stats in (measured, simulated):
        for kind in ("plane", "ray"):
            stats[f"{kind}_neighbour_correlation"] = float(np.mean(
                [stats["correlation"][kind][j, PARENTS[j]] for j in range(1, 24)]))
    keys = ("plane_sd_mm", "ray_sd_mm", "plane_lag1", "ray_lag1", "plane_neighbour_correlation",
            "ray_neighbour_correlation", "bone_std_mm", "outlier_rate", "swap_rate", "drop_rate")
    comparison = {k: {"measured": measured[k], "simulated": simulated[k]} for k in keys}
    profile = {
        "name": "blazepose",
        "fitted_by": "training/fit_noise.py",
        "command": "training/fit_noise.py --joints " + " ".join(p.name for p in args.joints)
                   + f" --window-s {args.window_s} --max-rho {args.max_rho}",
        "sources": [{"file": p.name, "frames_with_pose": w, "fps": f} for p, w, f in zip(args.joints, weights,
                                                                                          fps_list)],
        "fps": FPS_OUT,
        "reference_smoothing": f"5-frame median, then cubic Savitzky-Golay over {args.window_s} s",
        "model": model,
        "reproduction": comparison,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(profile, indent=1) + "\n")
    write_report(args.report, measured, simulated, comparison, history, per_clip, args)


def write_report(folder: Path, measured, simulated, comparison, history, per_clip, args):
    folder.mkdir(parents=True, exist_ok=True)
    lines = ["# The `blazepose` noise profile: measured vs reproduced", "",
             f"Joint files: {', '.join(p.name for p in args.joints)}. Reference: 5-frame median then cubic "
             f"Savitzky-Golay over {args.window_s} s. Residual = raw - reference, in the camera's axes "
             "(ray = line of sight).", "",
             "| statistic | measured | simulated by the fitted profile |", "| --- | --- | --- |"]
    for key, pair in comparison.items():
        lines.append(f"| {key} | {pair['measured']:.4g} | {pair['simulated']:.4g} |")
    lines += ["", "Per clip (measured):", "", "| clip | plane sd mm | ray sd mm | plane lag-1 | ray lag-1 | bone std mm "
              "| outliers | swaps | drops |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for path, s in zip(args.joints, per_clip):
        lines.append(f"| {path.name} | {s['plane_sd_mm']:.1f} | {s['ray_sd_mm']:.1f} | {s['plane_lag1']:.2f} | "
                     f"{s['ray_lag1']:.2f} | {s['bone_std_mm']:.1f} | {s['outlier_rate']:.4f} | "
                     f"{s['swap_rate']:.4f} | {s['drop_rate']:.4f} |")
    lines += ["", "Fit iterations (simulated statistics):", "", "```", json.dumps(history, indent=1), "```"]
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figure, axes = plt.subplots(1, 2, figsize=(10, 4))
        for axis, kind in zip(axes, ("plane", "ray")):
            for k, (path, s) in enumerate(zip(args.joints, per_clip)):
                colour = f"C{k}"
                axis.semilogy(s["spectrum"]["hz"], s["spectrum"][kind], color=colour, label=f"{path.stem} measured")
                sim = simulated["per_clip"][k]["spectrum"]
                axis.semilogy(sim["hz"], sim[kind], color=colour, linestyle="--", label=f"{path.stem} simulated")
            axis.set_title(f"residual power, {kind}")
            axis.set_xlabel("Hz")
            axis.legend(fontsize=6)
        figure.tight_layout()
        figure.savefig(folder / "spectra.png", dpi=100)
        lines += ["", "![spectra](spectra.png)"]
    except ImportError:
        lines += ["", "(matplotlib not installed: no plots)"]
    (folder / "report.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
