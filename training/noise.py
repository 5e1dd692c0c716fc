"""The benchmark's corruption model in torch, for drawing fresh noise on every training batch.

The reference implementation is the Rust `esfp::noise` module; this file follows the same definitions
(../shared/design/SMOOTHING.md, "Noise model") and `tests/hpstm_noise_parity.rs` checks that the statistics
of both agree (fixture written by `make_fixtures.py`).
"""

import math
from dataclasses import dataclass

import torch

PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]


@dataclass(frozen=True)
class Profile:
    gaussian_sigma_m: float
    temporal_sigma_m: float
    temporal_width: int
    bone_scale: float
    outlier_probability: float
    outlier_amplitude_m: float


PROFILES = {
    "train": Profile(0.01, 0.015, 7, 0.03, 0.005, 0.25),
    "complex": Profile(0.03, 0.03, 7, 0.08, 0.0025, 0.25),
    "none": Profile(0.0, 0.0, 1, 0.0, 0.0, 0.0),
}


def moving_average_reflect(x: torch.Tensor, width: int) -> torch.Tensor:
    """Centred moving average of `width` frames along dim 1 with half-sample reflection at the ends
    (... b a | a b c ... y z | z y ...), as the Rust implementation does."""
    if width <= 1:
        return x
    before = (width - 1) // 2
    frames = x.shape[1]
    index = torch.arange(-before, frames - before + width - 1, device=x.device)
    # Half-sample reflection is periodic with period 2n: fold into [0, 2n), then mirror the upper half.
    index = torch.remainder(index, 2 * frames)
    index = torch.where(index >= frames, 2 * frames - 1 - index, index)
    padded = x.index_select(1, index)
    windows = padded.unfold(1, width, 1)  # [B, frames, ..., width]
    return windows.mean(dim=-1)


def corrupt(clean: torch.Tensor, profile: Profile, generator: torch.Generator | None = None) -> torch.Tensor:
    """Corrupts clean joints [B, frames, 24, 3] (metres) in the order Gaussian, bone jitter, temporal jitter, outliers.

    Each sequence along dim 0 is treated as its own clip (temporal reflection happens at its ends)."""
    g = generator
    x = clean
    if profile.gaussian_sigma_m > 0:
        x = x + profile.gaussian_sigma_m * torch.randn(x.shape, generator=g, device=x.device)
    if profile.bone_scale > 0:
        s = profile.bone_scale
        multiplier = 1.0 + s * (2.0 * torch.rand(x.shape[:2] + (24, 1), generator=g, device=x.device) - 1.0)
        rebuilt = [x[:, :, 0]]
        for joint in range(1, 24):
            parent = PARENTS[joint]
            offset = x[:, :, joint] - x[:, :, parent]
            rebuilt.append(rebuilt[parent] + offset * multiplier[:, :, joint])
        x = torch.stack(rebuilt, dim=2)
    if profile.temporal_sigma_m > 0:
        jitter = profile.temporal_sigma_m * torch.randn(x.shape, generator=g, device=x.device)
        x = x + moving_average_reflect(jitter, profile.temporal_width)
    if profile.outlier_probability > 0:
        hit = torch.rand(x.shape[:3] + (1,), generator=g, device=x.device) < profile.outlier_probability
        offset = profile.outlier_amplitude_m * (2.0 * torch.rand(x.shape, generator=g, device=x.device) - 1.0)
        x = x + hit * offset
    return x


# ---- The estimator profile (`blazepose`): fitted to real BlazePose output by `fit_noise.py`, stored in
# assets/models/noise_blazepose.json, implemented in Rust by `esfp::noise::estimator` (same definitions):
# per sequence a horizontal camera ray at a uniform random azimuth; per axis class (image plane: the horizontal
# axis across the ray and the vertical; depth: along the ray) an AR(1) process per joint and one shared by all
# joints (the whole body moving in depth), the per-joint processes mixed by a fitted Cholesky factor of their
# correlation between joints (with heavy tails: with probability p an innovation of `outlier_scale` sd, mixed
# like the rest so that correlated joints jump together); then left/right swaps of a limb and
# dropped frames (the previous noisy frame repeated).

SWAP_CHAINS = [([16, 18, 20, 22], [17, 19, 21, 23]), ([1, 4, 7, 10], [2, 5, 8, 11])]  # arm, leg


def _ar1(shape, sigma: torch.Tensor, rho: torch.Tensor, generator) -> torch.Tensor:
    """AR(1) noise along dim 1 of `shape` [B, S, ...] with stationary sd `sigma` and lag-1 correlation `rho`
    (both broadcast against shape[2:])."""
    innovations = torch.randn(shape, generator=generator)
    out = torch.empty(shape)
    out[:, 0] = innovations[:, 0] * sigma
    scale = torch.sqrt(1.0 - rho * rho) * sigma
    for t in range(1, shape[1]):
        out[:, t] = rho * out[:, t - 1] + scale * innovations[:, t]
    return out


def corrupt_estimator(clean: torch.Tensor, model: dict, generator: torch.Generator | None = None,
                      axes: tuple | None = None) -> torch.Tensor:
    """clean [B, S, 24, 3] -> noisy, by the fitted estimator model `model` (the JSON's "model" object). `axes`:
    (across, up, ray) unit vectors [B, 3] instead of a random horizontal camera (the fit checks itself in the camera
    frame this way)."""
    g = generator
    batch, frames = clean.shape[:2]
    azimuth = 2 * math.pi * torch.rand(batch, generator=g)
    if axes is None:
        ray = torch.stack([torch.cos(azimuth), torch.sin(azimuth), torch.zeros(batch)], -1)  # [B, 3]
        across = torch.stack([-torch.sin(azimuth), torch.cos(azimuth), torch.zeros(batch)], -1)
        up = torch.tensor([0.0, 0.0, 1.0]).expand(batch, 3)
    else:
        across, up, ray = axes
    joints = model["joints"]
    tensor = lambda key: torch.tensor([j[key] for j in joints], dtype=torch.float32)
    common = model["common"]
    offsets = torch.zeros_like(clean)
    for axis, kind in ((across, "plane"), (up, "plane"), (ray, "ray")):
        # Unit-variance AR(1) per joint, mixed across joints by the fitted Cholesky factor, then scaled.
        unit = _ar1((batch, frames, 24), torch.ones(24), tensor(f"{kind}_rho"), g)
        if model["outlier_probability"] > 0:
            # Outliers are heavy tails of the same processes: mixed like them, so correlated joints jump together.
            hit = torch.rand(unit.shape, generator=g) < model["outlier_probability"]
            unit = unit + hit * model["outlier_scale"] * torch.randn(unit.shape, generator=g)
        mix = torch.tensor(model[f"{kind}_mixing"], dtype=torch.float32)
        per_joint = (unit @ mix.T) * tensor(f"{kind}_sigma_m")
        shared = _ar1((batch, frames, 1), torch.tensor(common[f"{kind}_sigma_m"]),
                      torch.tensor(common[f"{kind}_rho"]), g)
        offsets = offsets + (per_joint + shared)[..., None] * axis[:, None, None, :]
    x = clean + offsets
    if model["swap_probability"] > 0:
        length = max(int(round(model["swap_mean_frames"])), 1)
        for left, right in SWAP_CHAINS:
            start = torch.rand(batch, frames, generator=g) < model["swap_probability"] / length
            swapped = torch.zeros(batch, frames, dtype=torch.bool)
            for k in range(length):
                swapped[:, k:] |= start[:, : frames - k]
            source = x.clone()
            rows = swapped[..., None, None]
            x[:, :, left] = torch.where(rows, source[:, :, right], source[:, :, left])
            x[:, :, right] = torch.where(rows, source[:, :, left], source[:, :, right])
    if model["drop_probability"] > 0:
        length = max(int(round(model["drop_mean_frames"])), 1)
        start = torch.rand(batch, frames, generator=g) < model["drop_probability"] / length
        dropped = torch.zeros(batch, frames, dtype=torch.bool)
        for k in range(length):
            dropped[:, k:] |= start[:, : frames - k]
        for t in range(1, frames):
            x[:, t] = torch.where(dropped[:, t, None, None], x[:, t - 1], x[:, t])
    return x


def load_estimator_profile(path) -> dict | None:
    """The "model" object of a fitted profile file, or None when the file is absent."""
    import json
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        return None
    return json.loads(path.read_text())["model"]


# Estimator profiles loaded at run time (name -> the JSON's "model" object), beside the parametric PROFILES.
ESTIMATOR_MODELS: dict[str, dict] = {}


def corrupt_named(clean: torch.Tensor, name: str, generator: torch.Generator | None = None) -> torch.Tensor:
    if name in ESTIMATOR_MODELS:
        return corrupt_estimator(clean, ESTIMATOR_MODELS[name], generator)
    return corrupt(clean, PROFILES[name], generator)
