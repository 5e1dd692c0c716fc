"""How much of the learned smoother's error is the whole body's position (the centroid of the 24 joints), how far a
filter of that centroid alone can take it, and what such a filter costs on real video.

Inputs are joint files written by the Rust program, so the numbers are those of the evaluated streams:
  --eval DIR...    folders of `esfp eval --outputs` (DIR/<nnn>_<clip>/{truth,noisy,<method>}.json);
  --video DIR...   folders holding a real video's raw estimate (noisy.json, `esfp estimate`) and its smoothed
                   copies (<method>.json, `esfp smooth`).

Per clip with ground truth, for `--method` (default hpstm) and `--baseline` (default savgol):
  - the centroid's error (interior frames, per principal axis of the input's centroid noise, m);
  - the bound: per axis the best linear time-invariant filter of `--taps` frames (taps summing to 1) fitted by least
    squares on this clip's own truth (an oracle);
  - a constant-velocity RTS smoother of the input's centroid, in the principal axes of R, the covariance of the
    input's centroid minus the method's (measurement noise), with process noise q = `--q-scale` times the variance
    of the second difference of the method's centroid along each axis (no truth used), and the MPJPE with the
    method's centroid replaced by it.
Per real video: that replacement's mean acceleration over the baseline's and its p95 deviation from the raw estimate
minus the baseline's (the `esfp eval --joints` measures), against the method's own.

The RTS here is offline (the whole clip, both directions) and fits R and q on the whole clip, so it is more than a
streaming step could do: an upper bound of what the centroid filter buys.
"""

import argparse
import json
from pathlib import Path

import numpy as np


def load(path: Path) -> np.ndarray:
    """Joints of every frame, frames x 24 x 3 (m); every frame must hold a pose."""
    frames = json.loads(path.read_text())["frames"]
    if any(f["joints"] is None for f in frames):
        raise SystemExit(f"{path}: a frame without a pose; give files whose every frame holds one")
    return np.array([f["joints"] for f in frames], dtype=float)


def second_difference(x: np.ndarray) -> np.ndarray:
    return x[2:] - 2 * x[1:-1] + x[:-2]


def rts_constant_velocity(z: np.ndarray, r: float, q: float) -> np.ndarray:
    """Fixed-interval smoother of a 1-D series z with measurement variance r, white acceleration of variance q."""
    f = np.array([[1.0, 1.0], [0.0, 1.0]])
    g = np.array([[0.5], [1.0]])
    big_q = g @ g.T * q
    x, p = np.array([z[0], 0.0]), np.eye(2)
    filtered, covariances, predicted, predicted_cov = [], [], [], []
    for t, zt in enumerate(z):
        if t > 0:
            x, p = f @ x, f @ p @ f.T + big_q
        predicted.append(x.copy())
        predicted_cov.append(p.copy())
        gain = p[:, 0] / (p[0, 0] + r)
        x = x + gain * (zt - x[0])
        p = p - np.outer(gain, p[0, :])
        filtered.append(x.copy())
        covariances.append(p.copy())
    smoothed = [None] * len(z)
    smoothed[-1] = filtered[-1]
    for t in range(len(z) - 2, -1, -1):
        c = covariances[t] @ f.T @ np.linalg.inv(predicted_cov[t + 1])
        smoothed[t] = filtered[t] + c @ (smoothed[t + 1] - predicted[t + 1])
    return np.array([s[0] for s in smoothed])


def centroid_replaced(noisy: np.ndarray, method: np.ndarray, q_scale: float):
    """The method's poses with their centroid replaced by the RTS smoother's; also R's axes and standard deviations."""
    c_in, c_method = noisy.mean(1), method.mean(1)
    variances, axes = np.linalg.eigh(np.cov((c_in - c_method).T))
    z_in, z_method = c_in @ axes, c_method @ axes
    smoothed = np.stack([
        rts_constant_velocity(z_in[:, a], variances[a], q_scale * second_difference(z_method[:, a]).var())
        for a in range(3)
    ], axis=1)
    return method - c_method[:, None, :] + (smoothed @ axes.T)[:, None, :], axes, np.sqrt(variances)


def lti_bound(noisy_c: np.ndarray, truth_c: np.ndarray, taps: int) -> float:
    """Error std of the best centred filter of `taps` frames (taps sum to 1), fitted on this truth, one axis."""
    k = taps // 2
    rows = np.stack([noisy_c[t - k:t + k + 1] for t in range(k, len(noisy_c) - k)])
    centre = rows[:, k:k + 1]
    others = np.delete(rows - centre, k, axis=1)
    target = truth_c[k:len(noisy_c) - k] - centre[:, 0]
    weights, *_ = np.linalg.lstsq(others, target, rcond=None)
    return float(np.std(others @ weights - target))


def mpjpe_mm(poses: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(poses - truth, axis=2).mean() * 1e3)


def mean_accel(poses: np.ndarray) -> float:
    return float(np.linalg.norm(second_difference(poses), axis=2).mean())


def deviation_p95_mm(poses: np.ndarray, raw: np.ndarray) -> float:
    d = np.sort(np.linalg.norm(poses - raw, axis=2).ravel())
    return float(d[int(np.ceil(len(d) * 0.95)) - 1] * 1e3)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--eval", type=Path, nargs="*", default=[], help="esfp eval --outputs folders")
    parser.add_argument("--video", type=Path, nargs="*", default=[], help="folders of noisy.json + smoothed copies")
    parser.add_argument("--method", default="hpstm")
    parser.add_argument("--baseline", default="savgol")
    parser.add_argument("--taps", type=int, default=31)
    parser.add_argument("--q-scale", type=float, nargs="+", default=[0.5, 1.0, 2.0, 4.0])
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args()
    results = {"clips": [], "videos": []}
    interior = args.taps // 2
    for root in args.eval:
        for clip in sorted(p for p in root.iterdir() if p.is_dir()):
            truth, noisy = load(clip / "truth.json"), load(clip / "noisy.json")
            method, baseline = load(clip / f"{args.method}.json"), load(clip / f"{args.baseline}.json")
            _, axes, noise_sd = centroid_replaced(noisy, method, 1.0)
            in_axes = lambda poses: (poses.mean(1) @ axes)[interior:-interior]
            row = {
                "clip": str(clip),
                "centroid_noise_sd_m": noise_sd.tolist(),
                "method_centroid_error_sd_m": (in_axes(method) - in_axes(truth)).std(0).tolist(),
                "baseline_centroid_error_sd_m": (in_axes(baseline) - in_axes(truth)).std(0).tolist(),
                "bound_centroid_error_sd_m": [
                    lti_bound((noisy.mean(1) @ axes)[:, a], (truth.mean(1) @ axes)[:, a], args.taps) for a in range(3)
                ],
                "method_mpjpe_mm": mpjpe_mm(method, truth),
                "baseline_mpjpe_mm": mpjpe_mm(baseline, truth),
                "global_removed_mpjpe_mm": {
                    name: mpjpe_mm(p - p.mean(1, keepdims=True), truth - truth.mean(1, keepdims=True))
                    for name, p in ((args.method, method), (args.baseline, baseline))
                },
                "centroid_rts": {},
            }
            for q in args.q_scale:
                replaced, _, _ = centroid_replaced(noisy, method, q)
                row["centroid_rts"][str(q)] = {
                    "mpjpe_mm": mpjpe_mm(replaced, truth),
                    "ratio_to_baseline": mpjpe_mm(replaced, truth) / row["baseline_mpjpe_mm"],
                    "centroid_error_sd_m": (in_axes(replaced) - in_axes(truth)).std(0).tolist(),
                }
            results["clips"].append(row)
            print(f"{clip.name}: {args.method} {row['method_mpjpe_mm']:.2f} mm ({row['method_mpjpe_mm'] / row['baseline_mpjpe_mm']:.3f}x "
                  f"{args.baseline}); centroid error sd per axis (mm) {args.method} "
                  f"{np.round(np.array(row['method_centroid_error_sd_m']) * 1e3, 1)}, {args.baseline} "
                  f"{np.round(np.array(row['baseline_centroid_error_sd_m']) * 1e3, 1)}, bound "
                  f"{np.round(np.array(row['bound_centroid_error_sd_m']) * 1e3, 1)}; with the centroid RTS: "
                  + ", ".join(f"q x{q}: {v['mpjpe_mm']:.2f} mm ({v['ratio_to_baseline']:.3f}x)"
                              for q, v in row["centroid_rts"].items()))
    for folder in args.video:
        raw, method, baseline = load(folder / "noisy.json"), load(folder / f"{args.method}.json"), \
            load(folder / f"{args.baseline}.json")
        base_accel, base_p95 = mean_accel(baseline), deviation_p95_mm(baseline, raw)
        row = {
            "video": str(folder),
            "method_accel_over_baseline": mean_accel(method) / base_accel,
            "method_p95_minus_baseline_mm": deviation_p95_mm(method, raw) - base_p95,
            "centroid_rts": {},
        }
        for q in args.q_scale:
            replaced, _, _ = centroid_replaced(raw, method, q)
            row["centroid_rts"][str(q)] = {
                "accel_over_baseline": mean_accel(replaced) / base_accel,
                "p95_minus_baseline_mm": deviation_p95_mm(replaced, raw) - base_p95,
            }
        results["videos"].append(row)
        print(f"{folder.name}: {args.method} accel {row['method_accel_over_baseline']:.3f}x {args.baseline}, p95 "
              f"deviation {args.baseline} {row['method_p95_minus_baseline_mm']:+.1f} mm; with the centroid RTS: "
              + ", ".join(f"q x{q}: {v['accel_over_baseline']:.3f}x, {v['p95_minus_baseline_mm']:+.1f} mm"
                          for q, v in row["centroid_rts"].items()))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
