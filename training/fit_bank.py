"""Fits the speed-conditioned filter bank that `hpstm` blends into its pose (card `speed_bank`).

Per joint and axis (the performer's frame), K linear filters of 31 frames centred on the frame they estimate (taps
summing to one), each fitted by least squares on the training split, on the frames whose speed along that axis falls
in its band. The speed of a joint along an axis at a frame is that of a heavy smoothing of the input (quadratic
Savitzky-Golay over 31 frames, central difference, absolute value), averaged over 15 frames: a coordinate that moves
slowly is smoothed harder than one that moves fast, and since the speed is read from a smoothing, noise rougher than
the profile's hardly moves the choice. The bands are the speed's quantiles over the training frames, per joint and
axis; the smoother blends the two bands nearest a speed linearly (`src/smooth/speed_bank.rs`), since switching
filters from one frame to the next made steps that the acceleration error showed. The filters see the input after
the smoother's median of three, as the model does, under the noise profiles given, in turn per chunk of 50 segments
(the card's bank: `complex` and `blazepose`, so that it serves the estimator's correlated noise and jittery input
alike). Measured choices (with the model's own outputs and the bank in Python, on the raw-CMU clip with `blazepose`
noise over four noise draws, the first 20000 frames of the test performers and the real videos): one speed per
joint (the norm of its velocity) instead of one per axis gave 0.85-0.88x savgol on the raw-CMU draws against
0.81-0.86x (both fitted on `blazepose` alone, bands switched, weight 0.45); at weight 0.6 a bank fitted on `blazepose`
alone raised the test performers' acceleration error with `complex` noise by 42 % over the model's own, the mixed
one by 8 % (with bands switched instead of blended: 58 % and 24 %).

Why: a filter fitted on one clip's own truth reaches 0.83x Savitzky-Golay's MPJPE on the raw-CMU clip with
`blazepose` noise where one filter per joint fitted on the training split reaches 0.93x
(`training/results/temporal-bound/`); most of that gap is how fast the clip moves, which the input shows.

Usage:
  esfp dataset export --split train --mirror --out training/out/data
  fit_bank.py --train training/out/data/train --bands 8 --out assets/models/hpstm-bodies.bank.json
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from data import load_split
from noise import ESTIMATOR_MODELS, load_estimator_profile
import temporal_bound as tb

TAPS = 31
HALF = TAPS // 2
SPEED_TAPS = 31
SPEED_AVERAGE = 15


def speed_taps() -> torch.Tensor:
    return torch.from_numpy(tb.savgol_taps(SPEED_TAPS // 2, 2))


def speed(seen: torch.Tensor) -> torch.Tensor:
    """[B, F, 24, 3] -> [B, F-30, 24, 3]: each coordinate's speed (m/frame) at frames 15 .. F-16, ends repeated."""
    smooth = (seen.unfold(1, SPEED_TAPS, 1).double() * speed_taps()).sum(-1)
    v = torch.zeros_like(smooth)
    v[:, 1:-1] = (smooth[:, 2:] - smooth[:, :-2]).abs() / 2
    v[:, 0], v[:, -1] = v[:, 1], v[:, -2]
    half = SPEED_AVERAGE // 2
    b, f = v.shape[:2]
    padded = torch.nn.functional.pad(v.reshape(b, f, 72).permute(0, 2, 1), (half, half), mode="replicate")
    return padded.unfold(2, SPEED_AVERAGE, 1).mean(-1).permute(0, 2, 1).reshape(b, f, 24, 3)


def band_of(s: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """Band index per coordinate: how many of its edges lie below its speed."""
    bands = torch.zeros(s.shape, dtype=torch.long)
    for j in range(24):
        for a in range(3):
            bands[..., j, a] = torch.bucketize(s[..., j, a].contiguous(), edges[j, a])
    return bands


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--train", type=Path, required=True, help="DIR/train of `esfp dataset export --split train`")
    parser.add_argument("--profiles", default="complex,blazepose", help="noise profiles, comma-separated, in turn")
    parser.add_argument("--bands", type=int, default=8)
    parser.add_argument("--segments", type=int, default=3000, help="training segments of 200 frames")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(2)
    started = time.time()
    profiles = args.profiles.split(",")
    if args.bands < 3:
        raise SystemExit("--bands: at least 3")
    for name in profiles:
        if name in tb.ESTIMATOR_FILES:
            ESTIMATOR_MODELS[name] = load_estimator_profile(tb.ESTIMATOR_FILES[name])
    train = load_split(args.train.parent, args.train.name)
    segments = tb.training_segments(train, 200, args.segments, args.seed)
    noisers = [tb.Noiser(name, True, args.seed + i) for i, name in enumerate(profiles)]
    # The speed needs 15 + 7 frames beyond the filter's window: a segment of 200 gives 200 - 44 usable frames.
    margin = SPEED_TAPS // 2 + SPEED_AVERAGE // 2 - HALF
    pairs = []
    for i, chunk in enumerate(torch.split(segments, 50)):
        seen = noisers[i % len(noisers)](chunk)[1]
        pairs.append((seen, chunk))
    speeds = torch.cat([speed(seen)[:, margin:-margin].reshape(-1, 72) for seen, _ in pairs])
    quantiles = torch.linspace(0, 1, args.bands + 1)[1:-1].double()
    edges = torch.quantile(speeds.double(), quantiles, dim=0).T.reshape(24, 3, args.bands - 1).contiguous()
    keep = [k for k in range(TAPS) if k != HALF]
    gram = torch.zeros(args.bands, 24, 3, TAPS - 1, TAPS - 1, dtype=torch.float64)
    moment = torch.zeros(args.bands, 24, 3, TAPS - 1, dtype=torch.float64)
    for seen, clean in pairs:
        lo = SPEED_TAPS // 2 - HALF + margin
        bands = band_of(speed(seen)[:, margin:-margin], edges)
        windows = seen.unfold(1, TAPS, 1).double()[:, lo : lo + bands.shape[1]]
        centre = windows[..., HALF : HALF + 1]
        x = windows[..., keep] - centre
        start = lo + HALF
        y = clean[:, start : start + bands.shape[1]].double() - centre[..., 0]
        for k in range(args.bands):
            mask = (bands == k).double()[..., None]
            xm = x * mask
            gram[k] += torch.einsum("bfjak,bfjal->jakl", xm, x)
            moment[k] += torch.einsum("bfjak,bfja->jak", xm, y)
    free = torch.linalg.solve(gram + 1e-9 * torch.eye(TAPS - 1, dtype=torch.float64), moment.unsqueeze(-1))[..., 0]
    taps = torch.zeros(args.bands, 24, 3, TAPS, dtype=torch.float64)
    taps[..., keep] = free
    taps[..., HALF] = 1.0 - free.sum(-1)
    report = {
        "fitted_by": "training/fit_bank.py",
        "command": f"training/fit_bank.py --train {args.train} --profiles {args.profiles} --bands {args.bands} "
        f"--segments {args.segments} --seed {args.seed}",
        "profiles": profiles,
        "frame": "performer (x forward, y left, z up), m",
        "input": "median of three frames",
        "speed_taps": [round(float(v), 10) for v in speed_taps()],
        "speed_average_frames": SPEED_AVERAGE,
        "band_edges_m_per_frame": [[[round(float(v), 8) for v in axis] for axis in joint] for joint in edges],
        "taps": [[[[round(float(v), 8) for v in axis] for axis in joint] for joint in band] for band in taps],
        "seconds": round(time.time() - started, 1),
    }
    args.out.write_text(json.dumps(report, separators=(",", ":")))
    print(f"{args.bands} bands, {time.time() - started:.0f} s -> {args.out}")


if __name__ == "__main__":
    main()
