"""What a source frame rate other than 30 fps does to the smoothers, which count frames (Savitzky–Golay's 15-frame
window, the Transformer's 31-frame windows, trained at 30 fps).

For each ground-truth clip (a `truth.json` of `esfp eval --outputs`, 30 fps) and each rate: the motion is resampled
band-limited to that rate, corrupted with the `blazepose` estimator model (`noise.corrupt_estimator`, its frame-to-frame
correlations converted so that they hold per second, ρ^(30/fps)), written as a joint file and smoothed by `esfp smooth`
(a) at its own rate and (b) after resampling the noisy input linearly onto a 30 fps grid, the smoothed result
resampled back. Prints the MPJPE (interior frames, mean over `--seeds` draws) of each.
"""

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from noise import corrupt_estimator  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
# The human frame (x forward, y left, z up) from the camera frame (x right, y down, z forward): pipeline::motion.
HUMAN_FROM_CAMERA = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def load_in_human(path: Path) -> np.ndarray:
    frames = json.loads(path.read_text())["frames"]
    return np.array([f["joints"] for f in frames]) @ HUMAN_FROM_CAMERA.T


def write_from_human(path: Path, poses: np.ndarray, fps: float, names: list):
    in_camera = poses @ HUMAN_FROM_CAMERA
    frames = [{"index": i, "time_s": i / fps, "joints": in_camera[i].round(6).tolist()} for i in range(len(poses))]
    path.write_text(json.dumps({"format": "esfp-joints", "version": 1, "frame": "camera", "units": "m", "fps": fps,
                                "source": "frame_rate_check", "joint_names": names, "frames": frames}))


def linear(x: np.ndarray, src: float, dst: float, count: int | None = None) -> np.ndarray:
    """Frames x (T, 24, 3) at `src` fps, linearly interpolated onto a `dst` fps grid from the same start."""
    t_src = np.arange(len(x)) / src
    n = count or int(math.floor(t_src[-1] * dst)) + 1
    flat = x.reshape(len(x), -1)
    out = np.stack([np.interp(np.arange(n) / dst, t_src, flat[:, k]) for k in range(flat.shape[1])], 1)
    return out.reshape(n, 24, 3)


def band_limited(x: np.ndarray, src: float, dst: float) -> np.ndarray:
    """Frames resampled through the spectrum of the clip mirrored onto itself (no jump at the ends)."""
    mirrored = np.concatenate([x, x[::-1]], 0)
    n_new = int(round(len(mirrored) * dst / src))
    out = np.fft.irfft(np.fft.rfft(mirrored, axis=0), n=n_new, axis=0) * (n_new / len(mirrored))
    return out[: int(round(len(x) * dst / src))]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--truth", type=Path, nargs="+", required=True, help="truth.json files of esfp eval --outputs")
    parser.add_argument("--fps", type=float, nargs="+", default=[24.0, 30.0, 60.0])
    parser.add_argument("--methods", nargs="+", default=["savgol", "hpstm"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--esfp", default=str(ROOT / "target/debug/esfp"))
    parser.add_argument("--work", type=Path, required=True, help="scratch folder for the joint files")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    profile = json.loads((ROOT / "assets/models/noise_blazepose.json").read_text())["model"]
    env = dict(os.environ, ESFP_HPSTM_BATCH="32")

    def smooth(poses, fps, method, tag, names):
        given, out = args.work / f"{tag}.json", args.work / f"{tag}_{method}.json"
        write_from_human(given, poses, fps, names)
        subprocess.run([args.esfp, "smooth", "--joints", str(given), "--out", str(out), "--smoother", method],
                       check=True, capture_output=True, env=env, cwd=ROOT)
        return load_in_human(out)

    results = []
    for truth_path in args.truth:
        names = json.loads(truth_path.read_text())["joint_names"]
        truth30 = load_in_human(truth_path)
        for fps in args.fps:
            truth = truth30 if fps == 30.0 else band_limited(truth30, 30.0, fps)
            model = json.loads(json.dumps(profile))
            for process in model["joints"] + [model["common"]]:
                for key in ("plane_rho", "ray_rho"):
                    process[key] = process[key] ** (30.0 / fps)
            margin = int(round(fps / 3))
            error = lambda poses: float(np.linalg.norm(poses - truth, axis=2)[margin:-margin].mean() * 1e3)
            row = {"clip": truth_path.parent.name, "fps": fps, "noisy_mm": [], "methods": {}}
            for seed in range(args.seeds):
                noisy = corrupt_estimator(torch.tensor(truth[None], dtype=torch.float32), model,
                                          torch.Generator().manual_seed(seed))[0].double().numpy()
                row["noisy_mm"].append(error(noisy))
                for method in args.methods:
                    own = smooth(noisy, fps, method, f"own_{int(fps)}", names)
                    if fps == 30.0:
                        via_30 = own
                    else:
                        on_30 = smooth(linear(noisy, fps, 30.0), 30.0, method, f"via30_{int(fps)}", names)
                        via_30 = linear(on_30, 30.0, fps, count=len(noisy))
                    entry = row["methods"].setdefault(method, {"own_rate_mm": [], "via_30_fps_mm": []})
                    entry["own_rate_mm"].append(error(own))
                    entry["via_30_fps_mm"].append(error(via_30))
            results.append(row)
            print(f"{row['clip']} at {fps:g} fps: noisy {np.mean(row['noisy_mm']):.2f} mm; " + "; ".join(
                f"{m} {np.mean(v['own_rate_mm']):.2f} at its own rate, {np.mean(v['via_30_fps_mm']):.2f} via 30 fps"
                for m, v in row["methods"].items()), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
