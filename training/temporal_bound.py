"""How far smoothing in time alone can go on a clip, under a noise profile.

Per joint and axis (body frame), the best linear time-invariant filter of W frames centred on the frame it
estimates (taps summing to one, so it never pulls towards the origin), fitted by least squares in two ways:

- on the clip's own ground truth, over `--draws` noise draws: a bound no causal or real smoother reaches, since it
  knows how this very clip moves; a smoother that only filters each coordinate in time does no better on this clip,
  so what a learned smoother gains beyond it comes from its pose prior;
- on the training split (clips as they are, no drawn bodies), over the same number of noise draws per window:
  what a per-joint temporal filter learns without seeing the clip.

Savitzky-Golay (15, 3), the baseline of `esfp eval`, is computed on the same fresh draws. Beside each row's MPJPE
stands its 95th-percentile distance from the raw noisy input (over frames, joints and draws), the measure `esfp eval
--joints` reports as `raw_deviation_p95_mm` to show over-smoothing on real video, and the same for the ground truth
itself (a perfect smoother): how far from its input a smoother must stray to remove this profile's noise. Every row is measured on
the same frames (those with W frames around them inside the clip), so its MPJPE differs a little from `esfp eval`'s,
which also counts a clip's first and last frames. The noise is training/noise.py's (the Rust profiles' statistics,
checked by tests/it/hpstm_noise_parity.rs); the filters see the input through the smoother's median of three when
`--input-median` (Savitzky-Golay does not: `esfp eval` gives it the raw input).

Usage:
  esfp dataset export --clips ../shared/data/mocap/cmu/cmu_01_01_raw31.bvh --demo --name bound --out DIR
  temporal_bound.py --clips DIR/bound --train training/out/data/train --profile blazepose --taps 31 61 \
      --input-median --json OUT.json
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from data import load_split, median_of_three
from noise import ESTIMATOR_MODELS, PROFILES, corrupt_named, load_estimator_profile

ESTIMATOR_FILES = {"blazepose": Path(__file__).resolve().parent.parent / "assets/models/noise_blazepose.json"}


def savgol_taps(half: int, order: int) -> np.ndarray:
    """The smoothing taps of a Savitzky-Golay filter: the value at 0 of the least-squares polynomial."""
    t = np.arange(-half, half + 1)
    return np.linalg.pinv(np.vander(t, order + 1, increasing=True))[0]


class Noiser:
    def __init__(self, profile: str, input_median: bool, seed: int):
        self.profile = profile
        self.input_median = input_median
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, clean: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """clean [B, F, 24, 3] -> (raw noisy, filter input), each [B, F, 24, 3]."""
        noisy = corrupt_named(clean, self.profile, self.generator)
        if not self.input_median:
            return noisy, noisy
        interior = torch.zeros(noisy.shape[:2], dtype=torch.bool)
        interior[:, 1:-1] = True
        return noisy, median_of_three(noisy, interior)


class NormalEquations:
    """Accumulates, per joint and axis, the least-squares system of the W-1 free taps (the centre tap is one minus
    their sum): y - x_c = sum_k h_k (x_k - x_c)."""

    def __init__(self, taps: int):
        self.taps = taps
        self.half = taps // 2
        self.keep = [k for k in range(taps) if k != self.half]
        self.gram = torch.zeros(24, 3, taps - 1, taps - 1, dtype=torch.float64)
        self.moment = torch.zeros(24, 3, taps - 1, dtype=torch.float64)

    def add(self, noisy: torch.Tensor, clean: torch.Tensor) -> None:
        windows = noisy.unfold(1, self.taps, 1).double()  # [B, F-W+1, 24, 3, W]
        centre = windows[..., self.half : self.half + 1]
        x = windows[..., self.keep] - centre
        y = clean[:, self.half : clean.shape[1] - self.half].double() - centre[..., 0]
        self.gram += torch.einsum("bfjak,bfjal->jakl", x, x)
        self.moment += torch.einsum("bfjak,bfja->jak", x, y)

    def solve(self) -> torch.Tensor:
        """Taps [24, 3, W]."""
        ridge = 1e-9 * torch.eye(self.taps - 1, dtype=torch.float64)
        free = torch.linalg.solve(self.gram + ridge, self.moment.unsqueeze(-1))[..., 0]
        taps = torch.zeros(24, 3, self.taps, dtype=torch.float64)
        taps[..., self.keep] = free
        taps[..., self.half] = 1.0 - free.sum(-1)
        return taps


def filtered(taps: torch.Tensor, noisy: torch.Tensor) -> torch.Tensor:
    """Each coordinate through its own taps: [B, F, 24, 3] -> [B, F-W+1, 24, 3] (frames W//2 .. F-1-W//2)."""
    return (noisy.unfold(1, taps.shape[-1], 1).double() * taps).sum(-1)


def mpjpe_mm(estimate: torch.Tensor, clean: torch.Tensor, half: int, margin: int) -> float:
    """MPJPE over frames margin .. F-1-margin of an estimate that starts at frame `half`."""
    frames = clean.shape[1]
    part = estimate[:, margin - half : frames - margin - half]
    return float((part - clean[:, margin : frames - margin].double()).norm(dim=-1).mean() * 1000.0)


def p95_deviation_mm(estimate: torch.Tensor, raw: torch.Tensor, half: int, margin: int) -> float:
    """95th percentile of the per-joint distance from the raw input over frames margin .. F-1-margin (the rank rule
    of `esfp eval`'s `raw_deviation_p95_mm`)."""
    frames = raw.shape[1]
    part = estimate[:, margin - half : frames - margin - half]
    distances = (part - raw[:, margin : frames - margin].double()).norm(dim=-1).flatten().sort().values
    rank = min(max(int(np.ceil(len(distances) * 0.95)), 1), len(distances))
    return float(distances[rank - 1] * 1000.0)


def training_segments(split, frames: int, count: int, seed: int) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    long_enough = np.nonzero(split.clip_frames >= frames)[0]
    if len(long_enough) == 0:
        raise SystemExit(f"no training clip has {frames} frames")
    joints = torch.from_numpy(np.ascontiguousarray(split.joints))
    picks = rng.choice(long_enough, size=count)
    starts = [split.clip_starts[c] + rng.integers(0, split.clip_frames[c] - frames + 1) for c in picks]
    return torch.stack([joints[s : s + frames] for s in starts])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clips", type=Path, required=True, help="DIR/NAME of an `esfp dataset export`")
    parser.add_argument("--train", type=Path, help="DIR/train of `esfp dataset export --split train` (optional)")
    parser.add_argument("--profile", default="blazepose", help="noise profile (blazepose, complex, train)")
    parser.add_argument("--taps", type=int, nargs="+", default=[31, 61], help="filter lengths, odd")
    parser.add_argument("--draws", type=int, default=30, help="noise draws of each clip to fit the bound on")
    parser.add_argument("--test-draws", type=int, default=20, help="fresh draws every row is measured on")
    parser.add_argument("--train-windows", type=int, default=1500, help="training segments of 200 frames")
    parser.add_argument("--input-median", action="store_true", help="filters see the median of three (as hpstm)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(2)
    if any(w % 2 == 0 or w < 3 for w in args.taps):
        raise SystemExit("--taps: odd lengths of at least 3")
    if args.profile in ESTIMATOR_FILES:
        model = load_estimator_profile(ESTIMATOR_FILES[args.profile])
        if model is None:
            raise SystemExit(f"{ESTIMATOR_FILES[args.profile]} is missing")
        ESTIMATOR_MODELS[args.profile] = model
    elif args.profile not in PROFILES:
        raise SystemExit(f"unknown profile {args.profile}")
    started = time.time()
    clips = load_split(args.clips.parent, args.clips.name)
    widest = max(args.taps)
    margin = max(widest // 2, 7)
    fit_noise = Noiser(args.profile, args.input_median, args.seed)
    test_noise = Noiser(args.profile, args.input_median, args.seed + 1)
    learned = {}
    if args.train:
        train = load_split(args.train.parent, args.train.name)
        segments = training_segments(train, 200, args.train_windows, args.seed)
        for taps in args.taps:
            equations = NormalEquations(taps)
            for chunk in torch.split(segments, 250):
                equations.add(fit_noise(chunk)[1], chunk)
            learned[taps] = equations.solve()
    savgol = torch.zeros(15, dtype=torch.float64)
    savgol[:] = torch.from_numpy(savgol_taps(7, 3))
    report = {"profile": args.profile, "input_median": args.input_median, "draws": args.draws,
              "test_draws": args.test_draws, "seed": args.seed, "train_segments": args.train_windows if args.train
              else 0, "clips": []}
    for entry in clips.meta["clips"]:
        clean = torch.from_numpy(clips.joints[entry["start"] : entry["start"] + entry["frames"]].copy())
        if len(clean) <= 2 * margin:
            print(f"{entry['name']}: {len(clean)} frames, too short for {widest} taps; left out")
            continue
        truth = clean[None].expand(args.test_draws, -1, -1, -1).contiguous()
        raw, seen = test_noise(truth)
        rows, deviations = {}, {}

        def row(name: str, estimate: torch.Tensor, half: int) -> None:
            rows[name] = mpjpe_mm(estimate, truth, half, margin)
            deviations[name] = p95_deviation_mm(estimate, raw, half, margin)

        row("savgol(15, 3)", filtered(savgol.expand(24, 3, 15), raw), 7)
        row("noisy", raw.double(), 0)
        row("ground truth (a perfect smoother)", truth.double(), 0)
        for taps in args.taps:
            equations = NormalEquations(taps)
            fit_truth = clean[None].expand(args.draws, -1, -1, -1).contiguous()
            for chunk in torch.split(fit_truth, 10):
                equations.add(fit_noise(chunk)[1], chunk)
            row(f"bound: {taps} taps fitted on this clip", filtered(equations.solve(), seen), taps // 2)
            if taps in learned:
                row(f"{taps} taps fitted on the training split", filtered(learned[taps], seen), taps // 2)
        base = rows["savgol(15, 3)"]
        base_deviation = deviations["savgol(15, 3)"]
        result = {"clip": entry["name"], "frames": entry["frames"], "measured_frames": entry["frames"] - 2 * margin,
                  "mpjpe_mm": rows, "ratio_to_savgol": {k: v / base for k, v in rows.items()},
                  "raw_deviation_p95_mm": deviations,
                  "raw_deviation_p95_over_savgol_mm": {k: v - base_deviation for k, v in deviations.items()}}
        report["clips"].append(result)
        print(f"{entry['name']} ({result['measured_frames']} frames measured):")
        for name, value in rows.items():
            print(f"  {name:42s} {value:6.2f} mm  {value / base:.3f}x savgol   p95 from raw {deviations[name]:6.2f} mm"
                  f" (savgol {deviations[name] - base_deviation:+6.2f})")
    report["seconds"] = time.time() - started
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
