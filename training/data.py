"""Loading `esfp dataset export` output and cutting it into training windows.

Export format: DIR/<split>.npy float32 [total_frames, 24, 3] (body frame, metres, 30 fps, absolute) and
DIR/<split>.json {"fps", "joint_names", "parents", "clips": [{"name", "start", "frames", "mirrored"}]}.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from model import PARENTS, WINDOW
from noise import corrupt_named

# Frames of clean context kept on each side of a window before noising, so the temporal jitter's moving average
# (width 7) sees real neighbours instead of reflecting at the window's edge.
NOISE_MARGIN = 3


@dataclass
class Split:
    joints: np.ndarray  # [frames, 24, 3] float32
    clip_starts: np.ndarray  # [clips]
    clip_frames: np.ndarray  # [clips]
    meta: dict


def load_split(directory: Path, split: str) -> Split:
    meta_path = directory / f"{split}.json"
    meta = json.loads(meta_path.read_text())
    if meta.get("fps") != 30:
        raise ValueError(f"{meta_path}: expected fps 30, found {meta.get('fps')}")
    if list(meta.get("parents", [])) not in (PARENTS, [None if p < 0 else p for p in PARENTS]):
        raise ValueError(f"{meta_path}: parents differ from the SMPL-24 table the model was built for")
    joints = np.load(directory / f"{split}.npy", mmap_mode="r")
    joints = np.ascontiguousarray(joints, dtype=np.float32)
    if joints.ndim != 3 or joints.shape[1:] != (24, 3):
        raise ValueError(f"{directory / (split + '.npy')}: expected [frames, 24, 3], found {joints.shape}")
    starts = np.array([c["start"] for c in meta["clips"]], dtype=np.int64)
    frames = np.array([c["frames"] for c in meta["clips"]], dtype=np.int64)
    if len(starts) and (starts + frames).max() > len(joints):
        raise ValueError(f"{meta_path}: a clip runs past the end of the array ({len(joints)} frames)")
    return Split(joints, starts, frames, meta)


class WindowSampler:
    """Draws random windows (clip-weighted by length) with fresh noise on every call."""

    def __init__(self, split: Split, seed: int, padded_fraction: float = 0.15, bodies=None,
                 occlusion_probability: float = 0.0, input_median: bool = False):
        """`bodies`: a `bodies.Bodies` that retargets every window onto a drawn body before noising (None: the
        clips' own bodies). `input_median`: the noisy input goes through `median_of_three`, as the Rust smoother
        does when the model's card names that input filter."""
        self.split = split
        self.input_median = input_median
        self.bodies = bodies
        self.occlusion_probability = occlusion_probability
        self.rng = np.random.default_rng(seed)
        self.generator = torch.Generator().manual_seed(seed)
        self.padded_fraction = padded_fraction
        self.weights = split.clip_frames / split.clip_frames.sum()
        self.joints = torch.from_numpy(split.joints)

    def draw(self, batch: int, profiles: list[str] | None):
        """Returns (noisy [B,T,24,3], clean [B,T,24,3], valid [B,T] bool). `profiles`: one profile name per sample,
        or None for clean input. Padded windows repeat the first / last noisy frame, as streaming inference does."""
        clips = self.rng.choice(len(self.weights), size=batch, p=self.weights)
        starts = self.split.clip_starts[clips]
        lengths = self.split.clip_frames[clips]
        offsets = np.empty(batch, dtype=np.int64)
        for i, n in enumerate(lengths):
            if self.rng.random() < self.padded_fraction or n < WINDOW:
                offsets[i] = self.rng.integers(-(WINDOW - 1), n)  # any window touching the clip
            else:
                offsets[i] = self.rng.integers(0, n - WINDOW + 1)
        span = WINDOW + 2 * NOISE_MARGIN
        seg = offsets[:, None] - NOISE_MARGIN + np.arange(span)[None, :]
        seg_clamped = np.clip(seg, 0, lengths[:, None] - 1)
        clean_segment = self.joints[torch.from_numpy(starts[:, None] + seg_clamped)]
        if self.bodies is not None:
            clean_segment = self.bodies.apply(clean_segment, self.rng)
        if profiles is None:
            noisy_segment = clean_segment
        else:
            noisy_segment = torch.empty_like(clean_segment)
            for name in set(profiles):
                rows = torch.tensor([i for i, p in enumerate(profiles) if p == name])
                noisy_segment[rows] = corrupt_named(clean_segment[rows], name, self.generator)
        if profiles is not None and self.occlusion_probability > 0:
            noisy_segment = occlude(noisy_segment, self.rng, self.occlusion_probability)
        if self.input_median:
            noisy_segment = median_of_three(noisy_segment, torch.from_numpy((seg > 0) & (seg < lengths[:, None] - 1)))
        frame = offsets[:, None] + np.arange(WINDOW)[None, :]
        frame_clamped = np.clip(frame, 0, lengths[:, None] - 1)
        in_segment = torch.from_numpy(frame_clamped - offsets[:, None] + NOISE_MARGIN)
        rows = torch.arange(batch)[:, None]
        noisy = noisy_segment[rows, in_segment]
        clean = clean_segment[rows, in_segment]
        valid = torch.from_numpy(frame == frame_clamped)
        return noisy, clean, valid


def median_of_three(noisy: torch.Tensor, interior: torch.Tensor) -> torch.Tensor:
    """Per coordinate, the median of each frame and its two neighbours, [B, S, 24, 3] -> the same; frames where
    `interior` [B, S] is False (a clip's first and last frame, which a stream passes on as they are) stay."""
    out = noisy.clone()
    middle = torch.stack([noisy[:, :-2], noisy[:, 1:-1], noisy[:, 2:]]).median(dim=0).values
    keep = interior[:, 1:-1, None, None]
    out[:, 1:-1] = torch.where(keep, middle, noisy[:, 1:-1])
    return out


# Limbs an occlusion hits: (shoulder, elbow, wrist, hand) and (hip, knee, ankle, foot) of either side.
OCCLUDED_LIMBS = [[16, 18, 20, 22], [17, 19, 21, 23], [1, 4, 7, 10], [2, 5, 8, 11]]


def occlude(noisy: torch.Tensor, rng: np.random.Generator, probability: float) -> torch.Tensor:
    """With `probability` per window, one limb is hidden for 5-40 frames: what an estimator guesses for a joint it
    cannot see jumps about (white noise of 4-8 cm plus a drifting offset of up to ~15 cm), growing from the limb's
    root to its end. The covariance head must learn that such frames are bad: it is what slows and holds the arm."""
    out = noisy.clone()
    frames = noisy.shape[1]
    for b in np.nonzero(rng.random(len(noisy)) < probability)[0]:
        limb = OCCLUDED_LIMBS[rng.integers(len(OCCLUDED_LIMBS))]
        length = int(rng.integers(5, 41))
        start = int(rng.integers(-length + 1, frames))
        span = slice(max(start, 0), min(start + length, frames))
        count = span.stop - span.start
        if count <= 0:
            continue
        sigma = rng.uniform(0.04, 0.08)
        drift = np.cumsum(rng.normal(0.0, 0.03, (count, 1, 3)), axis=0).clip(-0.15, 0.15)
        for depth, joint in enumerate(limb):
            weight = (depth + 1) / len(limb)
            offset = weight * (drift[:, 0] + rng.normal(0.0, sigma, (count, 3)))
            out[b, span, joint] += torch.from_numpy(offset).float()
    return out


def fixed_windows(split: Split, stride: int, limit: int, profile: str, seed: int, bodies=None,
                  input_median: bool = False):
    """A reproducible evaluation set: full windows every `stride` frames (on drawn bodies if `bodies`), noised
    once."""
    sampler = WindowSampler(split, seed, padded_fraction=0.0)
    rng = np.random.default_rng(seed)
    picks = []
    for start, n in zip(split.clip_starts, split.clip_frames):
        for offset in range(0, max(n - WINDOW, -1) + 1, stride):
            picks.append((start, n, offset))
    rng.shuffle(picks)
    picks = picks[:limit]
    span = WINDOW + 2 * NOISE_MARGIN
    generator = torch.Generator().manual_seed(seed)
    noisy_all, clean_all = [], []
    for chunk in range(0, len(picks), 256):
        part = picks[chunk : chunk + 256]
        index = np.stack([np.clip(o - NOISE_MARGIN + np.arange(span), 0, n - 1) + s for s, n, o in part])
        clean_segment = sampler.joints[torch.from_numpy(index)]
        if bodies is not None:
            clean_segment = bodies.apply(clean_segment, rng)
        noisy_segment = corrupt_named(clean_segment, profile, generator)
        if input_median:
            raw = np.stack([o - NOISE_MARGIN + np.arange(span) for _, _, o in part])
            lengths = np.array([n for _, n, _ in part])[:, None]
            noisy_segment = median_of_three(noisy_segment, torch.from_numpy((raw > 0) & (raw < lengths - 1)))
        clean_all.append(clean_segment[:, NOISE_MARGIN : NOISE_MARGIN + WINDOW])
        noisy_all.append(noisy_segment[:, NOISE_MARGIN : NOISE_MARGIN + WINDOW])
    return torch.cat(noisy_all), torch.cat(clean_all)
