"""Many bodies from few: every training window is retargeted onto a randomly drawn body before it is noised.

Why: every Bandai performer has the same bone offsets, so a model trained on the clips as they are can memorise one
skeleton and "correct" every other body towards it. A window here gets

1. a base layout: its own, or one of the rig templates `esfp dataset export` writes (the SMPL rest skeleton of the
   demo, and the first frame of a Bandai Namco, an iClone CC_Base and a raw CMU 31-joint file, each as the Rust
   loader maps it onto SMPL-24). Only the template's *geometry* is used (bone lengths and the rigid layout of the
   pelvis and shoulder girdle); the motion is always the training clip's.
2. human proportions on top (`ANTHROPOMETRY`): an overall size factor and one factor per body segment group, plus a
   small left/right asymmetry.
3. with probability `blazepose_probability`, the layout the estimator produces (`estimate::smpl`: pelvis at mid-hip,
   spine and neck on the straight line from pelvis to the neck point, collars interpolated), using the constants
   the export copies from the Rust source.

The ranges (`ANTHROPOMETRY`) are the spread of adult bodies as published anthropometric surveys give it, stated
as facts, not fitted here: adult stature has a standard deviation of about 6.5-7 cm within each sex around means of
about 163 cm (women) and 176 cm (men) (US Army ANSUR II, 2012), so a pooled population spans about 1.52-1.88 m
between its 5th and 95th percentiles, i.e. about +-10 % around 1.70 m: the size factor is normal with sd 5.5 %
truncated at 2 sd. Segment lengths scale with stature (Drillis & Contini 1966: thigh 0.245 H, shank 0.246 H, upper
arm 0.186 H, forearm 0.146 H, shoulder width 0.259 H, hip width 0.191 H) with a residual spread of their ratio to
stature of a few percent: about 4 % for the long limb segments and 5-7 % for the trunk, neck and widths (shoulder and
hip breadth vary most between sexes and builds). Left/right limb length asymmetry is about 1-2 % in healthy adults.
"""

import numpy as np
import torch

from model import MULTI_CHILD_FRAMES, PARENTS, frame_from_children

# Standard deviation of each group's length factor, relative to the overall size (see the module note).
ANTHROPOMETRY = {
    "size": 0.055,
    "groups": {
        # group: (sd, SMPL joints whose parent bone belongs to it)
        "hip_width": (0.07, [1, 2]),
        "thigh": (0.04, [4, 5]),
        "shank": (0.04, [7, 8]),
        "foot": (0.05, [10, 11]),
        "trunk": (0.05, [3, 6, 9]),
        "neck": (0.07, [12]),
        "head": (0.06, [15]),
        "shoulder_width": (0.06, [13, 14, 16, 17]),
        "upper_arm": (0.04, [18, 19]),
        "forearm": (0.04, [20, 21]),
        "hand": (0.05, [22, 23]),
    },
    "asymmetry": 0.015,
}
LEFT = [1, 4, 7, 10, 13, 16, 18, 20, 22]
RIGHT = [2, 5, 8, 11, 14, 17, 19, 21, 23]
# The children whose offsets form a rigid set with their parent: placed from the template's layout.
RIGID_CHILDREN = {child: parent for parent, children in MULTI_CHILD_FRAMES.items() for child in children}


def _frames_of(joints: torch.Tensor, parent: int) -> torch.Tensor:
    """The frame [..., 3, 3] (columns forward, left, up) that `parent`'s children span, as the model defines it."""
    up, left, right = MULTI_CHILD_FRAMES[parent]
    direction = lambda c: joints[..., c, :] - joints[..., parent, :]
    return frame_from_children(direction(up), direction(left), direction(right))


def layout_of(poses: torch.Tensor):
    """Bone lengths [..., 23] and the rigid children's offset directions in their parent's children frame
    [..., 24, 3] (rows of the other joints zero), averaged over the poses of axis -3 of `poses` [..., N, 24, 3]."""
    poses = poses.double()
    lengths = (poses[..., 1:, :] - poses[..., PARENTS[1:], :]).norm(dim=-1).mean(-2)
    local = torch.zeros(poses.shape[:-3] + (24, 3), dtype=torch.float64)
    for child, parent in RIGID_CHILDREN.items():
        frame = _frames_of(poses, parent)
        offset = poses[..., child, :] - poses[..., parent, :]
        mean = (frame.transpose(-1, -2) @ offset.unsqueeze(-1)).squeeze(-1).mean(-2)
        local[..., child, :] = mean / mean.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return lengths.float(), local.float()


class Bodies:
    """Draws bodies and retargets windows onto them (see the module note)."""

    def __init__(self, meta: dict, own_probability: float = 0.2, blazepose_probability: float = 0.3):
        templates = meta.get("rig_templates", [])
        self.template_names = [t["name"] for t in templates]
        layouts = [layout_of(torch.tensor(t["pose"])[None]) for t in templates]
        self.lengths = torch.stack([l for l, _ in layouts]) if layouts else torch.zeros(0, 23)
        self.local = torch.stack([d for _, d in layouts]) if layouts else torch.zeros(0, 24, 3)
        self.layout = meta.get("blazepose_layout")
        self.own_probability = own_probability if layouts else 1.0
        self.blazepose_probability = blazepose_probability if self.layout else 0.0

    def describe(self) -> dict:
        return {"templates": self.template_names, "own_probability": self.own_probability,
                "blazepose_probability": self.blazepose_probability, "anthropometry": ANTHROPOMETRY}

    def draw_factors(self, rng: np.random.Generator, batch: int) -> torch.Tensor:
        """Length factors [batch, 23] (bone b ends at joint b + 1)."""
        size = np.clip(rng.normal(1.0, ANTHROPOMETRY["size"], batch), 1 - 2 * ANTHROPOMETRY["size"],
                       1 + 2 * ANTHROPOMETRY["size"])
        factors = np.repeat(size[:, None], 24, axis=1)
        for sd, joints in ANTHROPOMETRY["groups"].values():
            factors[:, joints] *= np.clip(rng.normal(1.0, sd, batch), 1 - 2.5 * sd, 1 + 2.5 * sd)[:, None]
        asymmetry = rng.normal(0.0, ANTHROPOMETRY["asymmetry"], (batch, 1))
        factors[:, LEFT] *= 1 + asymmetry
        factors[:, RIGHT] *= 1 - asymmetry
        return torch.from_numpy(factors[:, 1:]).float()

    def apply(self, clean: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
        """clean [B, S, 24, 3] windows (each one clip, one body) -> the same motion on drawn bodies."""
        batch = clean.shape[0]
        old_lengths, local = layout_of(clean)
        lengths = old_lengths
        if len(self.lengths):
            pick = rng.integers(0, len(self.lengths), batch)
            use_template = torch.from_numpy(rng.random(batch) >= self.own_probability)
            lengths = torch.where(use_template[:, None], self.lengths[pick], lengths)
            local = torch.where(use_template[:, None, None], self.local[pick], local)
        new_lengths = lengths * self.draw_factors(rng, batch)
        leg = [3, 6]  # bones ending at the knees (4) and ankles (7)
        root_scale = new_lengths[:, leg].sum(1) / old_lengths[:, leg].sum(1).clamp_min(1e-6)
        frames = {parent: _frames_of(clean, parent) for parent in MULTI_CHILD_FRAMES}
        rebuilt = [clean[:, :, 0] * root_scale[:, None, None]]
        for joint in range(1, 24):
            parent = PARENTS[joint]
            if joint in RIGID_CHILDREN:
                direction = (frames[parent] @ local[:, None, joint, :, None]).squeeze(-1)
            else:
                offset = clean[:, :, joint] - clean[:, :, parent]
                direction = offset / offset.norm(dim=-1, keepdim=True).clamp_min(1e-9)
            rebuilt.append(rebuilt[parent] + direction * new_lengths[:, None, joint - 1, None])
        out = torch.stack(rebuilt, dim=2)
        if self.blazepose_probability > 0:
            chosen = torch.from_numpy(rng.random(batch) < self.blazepose_probability)
            if chosen.any():
                out[chosen] = self.blazepose_layout(out[chosen])
        return out

    def blazepose_layout(self, joints: torch.Tensor) -> torch.Tensor:
        """The joints `estimate::smpl` would derive from BlazePose landmarks placed on this body's hips, shoulders,
        head (for mid-ear) and limbs: the interpolated joints move, the direct ones stay."""
        c = self.layout
        out = joints.clone()
        pelvis = 0.5 * (joints[..., 1, :] + joints[..., 2, :])
        mid_shoulder = 0.5 * (joints[..., 16, :] + joints[..., 17, :])
        neck = mid_shoulder + c["neck_toward_ears"] * (joints[..., 15, :] - mid_shoulder)
        out[..., 0, :] = pelvis
        for joint, fraction in zip((3, 6, 9), c["spine_fractions"]):
            out[..., joint, :] = pelvis + fraction * (neck - pelvis)
        out[..., 12, :] = neck
        for collar, shoulder in ((13, 16), (14, 17)):
            out[..., collar, :] = neck + c["collar_toward_shoulder"] * (joints[..., shoulder, :] - neck) \
                + c["collar_toward_pelvis"] * (pelvis - neck)
        return out
