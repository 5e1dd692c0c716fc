"""HPSTM-style smoother: encoder-decoder Transformer over a window of noisy joints, decoded through forward kinematics.

One forward pass maps a window of T noisy poses [B, T, 24, 3] (metres, body frame x forward / y left / z up) to
T smoothed poses in the same frame plus a 3x3 covariance per joint and frame. Everything that is not learned
(centring, heading canonicalisation, the analytic initial pose, FK) is inside the graph, so the exported ONNX file is
the whole smoother and the Rust side only slides windows and fuses.

Why a residual formulation: on a shared 2-core CPU the network gets only a few thousand optimiser steps. Starting it
at a sound estimate -- a reduced-rank linear regression from the whole (centred, heading-aligned) noisy window to the
clean window, fitted in closed form before training and then frozen, turned into joint rotations by closed-form
inverse kinematics -- means the decoder only has to learn corrections (a rotation per joint, a root offset, a length
factor per bone), all initialised to zero, and training starts at the linear estimate's accuracy.
"""

import math

import torch
from torch import nn
import torch.nn.functional as F

PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
JOINTS = 24
BONES = 23
WINDOW = 31
CHILDREN = [[c for c in range(JOINTS) if PARENTS[c] == j] for j in range(JOINTS)]
# Joints whose rotation is fixed by several children: (primary child giving "up", left child, right child).
MULTI_CHILD_FRAMES = {0: (3, 1, 2), 9: (12, 13, 14)}
LEFT_HIP, RIGHT_HIP, LEFT_SHOULDER, RIGHT_SHOULDER = 1, 2, 16, 17

# SMPL rest offsets (parent-relative, metres) from ../shared/data/reference/smpl24_skeleton.derived.json
# ("rest_offsets_EDGE"), converted from SMPL's frame (x left, y up, z forward) to ours (x forward, y left, z up).
# Only their directions are used; the head gets its real upward direction. The children of multi-child joints get
# data-derived directions at training time (see `derive_rest_directions`).
_SMPL_REST_OFFSETS_YUP = [
    [0.0, 0.0, 0.0], [0.05858135, -0.08228004, -0.01766408], [-0.06030973, -0.09051332, -0.01354254],
    [0.00443945, 0.12440352, -0.03838522], [0.04345142, -0.38646945, 0.008037], [-0.04325663, -0.38368791, -0.00484304],
    [0.00448844, 0.1379564, 0.02682033], [-0.01479032, -0.42687458, -0.037428], [0.01905555, -0.4200455, -0.03456167],
    [-0.00226458, 0.05603239, 0.00285505], [0.04105436, -0.06028581, 0.12204243], [-0.03483987, -0.06210566, 0.13032329],
    [-0.0133902, 0.21163553, -0.03346758], [0.07170245, 0.11399969, -0.01889817], [-0.08295366, 0.11247234, -0.02361407],
    [0.01011321, 0.08893734, 0.05040987], [0.12292141, 0.04520509, -0.019046], [-0.11322832, 0.04685326, -0.00847207],
    [0.2553319, -0.01564902, -0.02294649], [-0.26012748, -0.01436928, -0.03126873], [0.26570925, 0.01269811, -0.00737473],
    [-0.26910836, 0.00679372, -0.00602676], [0.08669055, -0.01063603, -0.01559429], [-0.0887537, -0.00865157, -0.01010708],
]


def default_rest_directions() -> torch.Tensor:
    yup = torch.tensor(_SMPL_REST_OFFSETS_YUP, dtype=torch.float64)
    ours = torch.stack([yup[:, 2], yup[:, 0], yup[:, 1]], dim=1)
    ours[0] = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)  # root has no bone; any unit vector
    return (ours / ours.norm(dim=1, keepdim=True)).float()


def _depth(joint: int) -> int:
    return 0 if PARENTS[joint] < 0 else 1 + _depth(PARENTS[joint])


# Joints grouped by tree depth. Every parent of a depth-d joint has depth d-1, so forward and inverse kinematics
# run one depth at a time with all of that depth's joints in one batched op: the exported graph has a few hundred
# nodes instead of a couple of thousand, which is what sets the streaming cost at batch 1 (ONNX Runtime's time per
# node, not arithmetic).
def _kind(joint: int) -> int:
    """0: one child (aimed by a swing), 1: several children (a frame), 2: a leaf (inherits its parent's rotation)."""
    return 1 if joint in MULTI_CHILD_FRAMES else (0 if CHILDREN[joint] else 2)


# Within a level, joints are ordered by kind so that each kind's rotations are one contiguous block.
LEVELS = [sorted((j for j in range(JOINTS) if _depth(j) == d), key=lambda j: (_kind(j), j))
          for d in range(max(_depth(j) for j in range(JOINTS)) + 1)]
# Position of each joint inside its level's list.
_SLOT = {j: level.index(j) for level in LEVELS for j in level}
# For each level, the slot of every joint's parent inside the previous level.
_PARENT_SLOTS = [[_SLOT[PARENTS[j]] for j in level] if d else [] for d, level in enumerate(LEVELS)]
# Level-concatenated order back to joint order.
_JOINT_ORDER = [[j for level in LEVELS for j in level].index(k) for k in range(JOINTS)]


def _skew_basis() -> torch.Tensor:
    """E [3, 9] with skew(v).flatten() = v @ E, skew(v) @ u = v x u."""
    basis = torch.zeros(3, 3, 3)
    for k, (i, j) in enumerate([(2, 1), (0, 2), (1, 0)]):
        basis[k, i, j] = 1.0
        basis[k, j, i] = -1.0
    return basis.reshape(3, 9)


_SKEW = _skew_basis()


def _quaternion_basis() -> torch.Tensor:
    """Q [16, 9]: the rotation matrix of a unit quaternion q = (w, x, y, z) is (q q^T).flatten() @ Q, using
    w^2 + x^2 + y^2 + z^2 = 1 for the diagonal."""
    w, x, y, z = range(4)
    entries = [
        {(w, w): 1, (x, x): 1, (y, y): -1, (z, z): -1}, {(x, y): 2, (w, z): -2}, {(x, z): 2, (w, y): 2},
        {(x, y): 2, (w, z): 2}, {(w, w): 1, (x, x): -1, (y, y): 1, (z, z): -1}, {(y, z): 2, (w, x): -2},
        {(x, z): 2, (w, y): -2}, {(y, z): 2, (w, x): 2}, {(w, w): 1, (x, x): -1, (y, y): -1, (z, z): 1},
    ]
    basis = torch.zeros(16, 9)
    for entry, terms in enumerate(entries):
        for (a, b), weight in terms.items():
            basis[4 * a + b, entry] = weight
    return basis


_QUATERNION = _quaternion_basis()

# Lower-triangular Cholesky factor from its 6 entries (diagonal 0..2, then (1,0), (2,0), (2,1)): L.flatten() = e @ C.
_CHOLESKY = torch.zeros(6, 9)
for _entry, _at in enumerate([0, 4, 8, 3, 6, 7]):
    _CHOLESKY[_entry, _at] = 1.0


# Kinematics work in a components-first layout: a vector is [3, *S] and a matrix [3, 3, *S], with S the batch
# axes (joints last). ONNX Runtime multiplies thousands of separate 3x3 blocks one tiny GEMM at a time (~100 us for a
# window's 744 at batch 1); with the components first, the same product is one broadcast multiply and one sum over
# long contiguous rows (~10 us). The public functions below take and return the usual [..., 3] / [..., 3, 3] layout.

def to_components(v: torch.Tensor) -> torch.Tensor:
    """[..., 3] -> [3, ...]. (Explicit permutations: the ONNX exporter writes movedim's negative axes as is.)"""
    n = v.dim()
    return v.permute([n - 1] + list(range(n - 1)))


def matrices_to_components(m: torch.Tensor) -> torch.Tensor:
    """[..., 3, 3] -> [3, 3, ...]."""
    n = m.dim()
    return m.permute([n - 2, n - 1] + list(range(n - 2)))


def from_components(v: torch.Tensor) -> torch.Tensor:
    return v.permute(list(range(1, v.dim())) + [0])


def matrices_from_components(m: torch.Tensor) -> torch.Tensor:
    return m.permute(list(range(2, m.dim())) + [0, 1])


def _take(x: torch.Tensor, slots: list[int]) -> torch.Tensor:
    """x[..., slots] along the joint (last) axis; no op at all when that is the whole axis in order."""
    return x if slots == list(range(x.shape[-1])) else x[..., slots]


def mm3(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Matrix product, components first: [3, 3, *S] x [3, 3, *S] (broadcasting over S)."""
    return (a.unsqueeze(2) * b).sum(1)  # b broadcasts as [1, 3, 3, *S]


def mv3(a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Matrix times vector, components first: [3, 3, *S] x [3, *S] -> [3, *S]."""
    return (a * v).sum(1)  # v broadcasts as [1, 3, *S]


def transpose3(a: torch.Tensor) -> torch.Tensor:
    return a.transpose(0, 1)


def _batch_shape(shape) -> tuple[int, ...]:
    """`shape` with its first axis (the batch) as -1 and the others as plain integers: in the exported graph a
    reshape to it is one constant, where a shape read off a tensor with a dynamic batch costs a Shape, Gather,
    Unsqueeze and Concat per reshape. Only the batch is dynamic in this model (window and joints are fixed)."""
    return (-1,) + tuple(int(d) for d in shape[1:])


def _linear_map(basis: torch.Tensor, v: torch.Tensor, rows: int) -> torch.Tensor:
    """Components-first [k, *S] through a constant [k, 9] basis -> [3, 3, *S] (one GEMM over all of S)."""
    return (basis.T.to(v) @ v.reshape(int(v.shape[0]), -1)).reshape((rows, 3) + _batch_shape(v.shape[1:]))


def rotate_rows(points: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """points [B, ..., 3] as row vectors times one matrix per window, rotation [B, 3, 3] (or [B, 1, 1, 3, 3]): a
    single batched MatMul over all of a window's points."""
    per_window = math.prod(int(d) for d in points.shape[1:-1])
    rotated = points.reshape(-1, per_window, 3) @ rotation.reshape(-1, 3, 3)
    return rotated.reshape(_batch_shape(points.shape))


def skew(v: torch.Tensor) -> torch.Tensor:
    """Components first: [3, *S] -> [3, 3, *S] cross-product matrix, as a broadcast multiply by the constant
    Levi-Civita tensor and a sum (no reshape: with a dynamic batch each reshape costs the graph a shape
    computation)."""
    levi_civita = _SKEW.to(v).reshape((3, 3, 3) + (1,) * (v.dim() - 1)).permute(
        [1, 2, 0] + list(range(3, v.dim() + 2)))  # [i, j, k, 1...]
    return (levi_civita * v).sum(2)  # v broadcasts as [1, 1, 3, *S]


def cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return mv3(skew(a), b)


def _normalize(v: torch.Tensor, eps: float = 1e-8, dim: int = -1) -> torch.Tensor:
    return v / torch.sqrt((v * v).sum(dim, keepdim=True) + eps)


def _unit(v: torch.Tensor) -> torch.Tensor:
    """Components first."""
    return _normalize(v, dim=0)


def _frame(up_dir: torch.Tensor, left_dir: torch.Tensor, right_dir: torch.Tensor) -> torch.Tensor:
    """Components first: frame_from_children."""
    up = _unit(up_dir)
    lateral = left_dir - right_dir
    left = _unit(lateral - (lateral * up).sum(0, keepdim=True) * up)
    forward = cross(left, up)
    return torch.stack([forward, left, up], dim=1)


def frame_from_children(up_dir: torch.Tensor, left_dir: torch.Tensor, right_dir: torch.Tensor) -> torch.Tensor:
    """Orthonormal frame [forward, left, up] as matrix columns from a primary 'up' child and a left/right pair."""
    return matrices_from_components(_frame(*(to_components(d) for d in (up_dir, left_dir, right_dir))))


def _swing(from_dir: torch.Tensor, to_dir: torch.Tensor) -> torch.Tensor:
    """Components first: smallest rotation taking unit `from_dir` onto unit `to_dir` (Rodrigues). Degenerates only
    at 180 degrees, which the clamp turns into a bounded, non-orthonormal matrix instead of a NaN."""
    vx = skew(cross(from_dir, to_dir))
    scale = 1.0 / torch.clamp(1.0 + (from_dir * to_dir).sum(0), min=1e-2)
    eye = torch.eye(3, dtype=vx.dtype, device=vx.device).reshape((3, 3) + (1,) * (vx.dim() - 2))
    return eye + vx + mm3(vx, vx) * scale


def _quaternion_matrix(q: torch.Tensor) -> torch.Tensor:
    """Components first: unit quaternion [4, *S] (w, x, y, z) -> [3, 3, *S]."""
    outer = (q.unsqueeze(1) * q.unsqueeze(0)).reshape((16,) + _batch_shape(q.shape[1:]))
    return _linear_map(_QUATERNION, outer, 3)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (w, x, y, z), Hamilton convention, to rotation matrix."""
    return matrices_from_components(_quaternion_matrix(to_components(q)))


def bone_vectors(joints: torch.Tensor) -> torch.Tensor:
    """[..., 24, 3] -> [..., 23, 3]: child minus parent for joints 1..23."""
    return joints[..., 1:, :] - joints[..., PARENTS[1:], :]


def _rest_of(rest: torch.Tensor, joints: list[int], like: torch.Tensor) -> torch.Tensor:
    """Rest directions of `joints`, components first and shaped to broadcast against `like` [3, *S, n]. `rest` is
    either one skeleton's [24, 3] or per window, components first [3, B, 1, 24] (see `Hpstm.window_rest`)."""
    if rest.dim() == 2:
        return rest[joints].T.reshape((3,) + (1,) * (like.dim() - 2) + (len(joints),))
    return _take(rest, joints)


def _place(level: int, parent_positions, parent_rotations, rest, lengths):
    """Components first: positions [3, *S, n] of the joints of `level` from their parents' (previous level)
    positions and global rotations: p[j] = p[parent] + R_global[parent] rest[j] length[j]; lengths [*S', 23]."""
    slots, joints = _PARENT_SLOTS[level], LEVELS[level]
    parents = _take(parent_positions, slots)
    offsets = mv3(_take(parent_rotations, slots), _rest_of(rest, joints, parents))
    return parents + offsets * lengths[..., [j - 1 for j in joints]]


def _inverse_kinematics(joints: torch.Tensor, rest: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Components first: joints [3, *S, 24] -> global rotations [3, 3, *S, 24]. Closed-form inverse kinematics
    towards target joints with bone `lengths` [*S', 23]: walking root-outward, each bone is aimed from the
    *reconstructed* parent position at the target child (follow-the-target), so FK with these rotations stays close
    to every target instead of accumulating each bone's error down the chain. Single-child joints get the
    least-twisted (swing) rotation; the pelvis and spine3 match the frame spanned by their children. Leaves inherit
    their parent's rotation."""
    positions = joints[..., :1]
    rotations_by_level = []
    rotations = None
    for level, members in enumerate(LEVELS):
        blocks = []  # in the level's order: one-child joints, then several-children joints, then leaves
        single = [j for j in members if _kind(j) == 0]
        if single:
            slots = [_SLOT[j] for j in single]
            children = [CHILDREN[j][0] for j in single]
            parent_rotations = _take(rotations, [_PARENT_SLOTS[level][s] for s in slots])
            origins = _take(positions, slots)
            predicted = mv3(parent_rotations, _rest_of(rest, children, origins))
            aim = _unit(joints[..., children] - origins)
            blocks.append(mm3(_swing(_unit(predicted), aim), parent_rotations))
        for j in (j for j in members if _kind(j) == 1):
            origin = positions[..., _SLOT[j] : _SLOT[j] + 1]
            children = MULTI_CHILD_FRAMES[j]
            observed = _frame(*(_unit(joints[..., c : c + 1] - origin) for c in children))
            at_rest = _frame(*(_rest_of(rest, [c], origin) for c in children))
            blocks.append(mm3(observed, transpose3(at_rest)))
        leaves = [j for j in members if _kind(j) == 2]
        if leaves:
            blocks.append(_take(rotations, [_PARENT_SLOTS[level][_SLOT[j]] for j in leaves]))
        rotations = torch.cat(blocks, dim=-1) if len(blocks) > 1 else blocks[0]
        rotations_by_level.append(rotations)
        if level + 1 < len(LEVELS):
            positions = _place(level + 1, positions, rotations, rest, lengths)
    return torch.cat(rotations_by_level, dim=-1)[..., _JOINT_ORDER]


def _forward_kinematics(root: torch.Tensor, local: torch.Tensor, lengths: torch.Tensor, rest: torch.Tensor):
    """Components first: root [3, *S], local [3, 3, *S, 24] -> joints [3, *S, 24], one tree depth at a time."""
    rotations = local[..., :1]
    positions = root.unsqueeze(-1)
    positions_by_level = [positions]
    for level in range(1, len(LEVELS)):
        positions = _place(level, positions, rotations, rest, lengths)
        positions_by_level.append(positions)
        if level + 1 < len(LEVELS):
            rotations = mm3(_take(rotations, _PARENT_SLOTS[level]), local[..., LEVELS[level]])
    return torch.cat(positions_by_level, dim=-1)[..., _JOINT_ORDER]


def forward_kinematics(root: torch.Tensor, local: torch.Tensor, lengths: torch.Tensor, rest: torch.Tensor):
    """root [..., 3], local rotations [..., 24, 3, 3] (joint 0: root orientation), lengths [..., 23] ->
    joints [..., 24, 3]. p[j] = p[parent] + R_global[parent] rest[j] length[j]."""
    joints = _forward_kinematics(to_components(root), matrices_to_components(local), lengths, rest)
    return from_components(joints)


def sinusoidal_encoding(length: int, dim: int) -> torch.Tensor:
    position = torch.arange(length, dtype=torch.float32).unsqueeze(1)
    rate = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    encoding = torch.zeros(length, dim)
    encoding[:, 0::2] = torch.sin(position * rate)
    encoding[:, 1::2] = torch.cos(position * rate)
    return encoding


class Attention(nn.Module):
    """Plain multi-head attention written out so the ONNX graph is a few MatMuls (no fused kernels)."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.query = nn.Linear(dim, dim)
        self.key_value = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """x [1 or B, T, dim] attends to memory [B, S, dim]. A batch-1 `x` broadcasts: the decoder's first queries
        are the same for every window, so their projection is a constant of the exported graph."""
        length, dim = int(x.shape[1]), int(x.shape[2])
        head_dim = dim // self.heads
        q = self.query(x).reshape(-1, length, self.heads, head_dim).transpose(1, 2)
        kv = self.key_value(memory).reshape(-1, int(memory.shape[1]), 2, self.heads, head_dim)
        k = kv[:, :, 0].transpose(1, 2)
        v = kv[:, :, 1].transpose(1, 2)
        weights = torch.softmax(q @ k.transpose(-1, -2) * (1.0 / math.sqrt(head_dim)), dim=-1)
        return self.out((weights @ v).transpose(1, 2).reshape(-1, length, dim))


class EncoderLayer(nn.Module):
    def __init__(self, dim: int, heads: int, ff: int):
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attention = Attention(dim, heads)
        self.ff = nn.Sequential(nn.Linear(dim, ff), nn.GELU(), nn.Linear(ff, dim))

    def forward(self, x):
        h = self.norm1(x)
        x = x + self.attention(h, h)
        return x + self.ff(self.norm2(x))


class DecoderLayer(nn.Module):
    def __init__(self, dim: int, heads: int, ff: int):
        super().__init__()
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.self_attention = Attention(dim, heads)
        self.cross_attention = Attention(dim, heads)
        self.ff = nn.Sequential(nn.Linear(dim, ff), nn.GELU(), nn.Linear(ff, dim))

    def forward(self, x, memory):
        """x [1 or B, T, dim] (batch 1: the same queries for every window), memory [B, S, dim]."""
        h = self.norm1(x)
        x = x + self.self_attention(h, h)
        x = x + self.cross_attention(self.norm2(x), memory)
        return x + self.ff(self.norm3(x))


# Per window: the window mean of log |r|² per joint, and the same for the mean of r over joints.
EVIDENCE_FEATURES = JOINTS + 1


def noise_evidence(noisy: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
    """What the window shows of its noise, [B, T, EVIDENCE_FEATURES] (the same at every position), from the
    canonical noisy input and the smoothed joints [B, T, 24, 3] (metres): r = noisy - smoothed is the part the
    network removed. The network's decoder features are trained to be the same whatever the noise (they carry the
    pose), so a covariance read from them alone is one value for every noise; r says how much noise each joint had
    over the window, and its mean over the joints how much of it moved the whole body at once (a monocular depth
    error), which a smoother cannot tell from motion. Window means of logarithms (of squared metres, shifted to
    about zero for centimetre noise): a one-frame outlier moves them little, so the covariance does not jump from
    frame to frame with the estimator's glitches, which would also make the precision-weighted fusion of the
    windows jitter."""
    r = noisy - joints
    own = torch.log((r * r).sum(-1) + 1e-6) + 9.0  # [B, T, 24]
    shared_r = r.mean(dim=2)
    shared = torch.log((shared_r * shared_r).sum(-1, keepdim=True) + 1e-6) + 9.0  # [B, T, 1]
    window = torch.cat([own, shared], -1).mean(dim=1, keepdim=True)
    return window.expand(-1, r.shape[1], -1) * 0.5


class Hpstm(nn.Module):
    def __init__(self, dim=128, heads=4, encoder_layers=3, decoder_layers=3, ff=256, window=WINDOW,
                 rest_directions: torch.Tensor | None = None, initial_rank: int = 192, adaptive_rest: bool = True,
                 evidence_head: bool = False):
        super().__init__()
        self.window = window
        # False rebuilds models whose covariance head saw the decoder's features only (see `noise_evidence`).
        self.has_evidence_head = evidence_head
        # False rebuilds models trained before the per-window layout (`window_rest`) existed.
        self.adaptive_rest = adaptive_rest
        rest = default_rest_directions() if rest_directions is None else rest_directions.float()
        self.register_buffer("rest", rest)
        # Initial estimate: rank-limited linear map from the flattened canonical window to the flattened clean
        # window (see `set_initial_regression`); identity until fitted, frozen afterwards.
        values = window * JOINTS * 3
        self.initial_encoder = nn.Linear(values, initial_rank)
        self.initial_decoder = nn.Linear(initial_rank, values)
        for layer in (self.initial_encoder, self.initial_decoder):
            layer.weight.requires_grad_(False)
            layer.bias.requires_grad_(False)
        self.embed = nn.Linear(2 * JOINTS * 3, dim)
        self.register_buffer("encoding", sinusoidal_encoding(window, dim))
        self.queries = nn.Parameter(0.02 * torch.randn(window, dim))
        self.encoder = nn.ModuleList(EncoderLayer(dim, heads, ff) for _ in range(encoder_layers))
        self.decoder = nn.ModuleList(DecoderLayer(dim, heads, ff) for _ in range(decoder_layers))
        self.final_norm = nn.LayerNorm(dim)
        self.pose_head = nn.Linear(dim, JOINTS * 3 + 3)  # rotation correction (quaternion xyz) per joint, root offset
        self.length_head = nn.Linear(dim, BONES)  # log length factor per bone, one per window
        self.covariance_head = nn.Linear(dim, JOINTS * 6)  # Cholesky factor entries per joint, centimetres
        for head in (self.pose_head, self.length_head):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)
        nn.init.zeros_(self.covariance_head.weight)
        with torch.no_grad():
            bias = self.covariance_head.bias.view(JOINTS, 6)
            bias.zero_()
            bias[:, :3] = 0.5  # softplus(0.5) ~ 1 cm standard deviation to start with
        if evidence_head:
            # A correction to the covariance head's output from the decoder's features and the noise evidence;
            # zero at the start, so that a model it is added to begins as it was.
            self.evidence_head = nn.Sequential(nn.Linear(dim + EVIDENCE_FEATURES, 64), nn.GELU(),
                                               nn.Linear(64, JOINTS * 6))
            nn.init.zeros_(self.evidence_head[2].weight)
            nn.init.zeros_(self.evidence_head[2].bias)

    @classmethod
    def from_config(cls, c: dict) -> "Hpstm":
        """The untrained model of an architecture as checkpoints and cards record it (`config`, `architecture`)."""
        return cls(c["dim"], c["heads"], c["encoder_layers"], c["decoder_layers"], c["ff"], c["window"],
                   initial_rank=c.get("initial_rank", 192), adaptive_rest=c.get("adaptive_rest", False),
                   evidence_head=c.get("evidence_head", False))

    def window_rest(self, initial: torch.Tensor) -> torch.Tensor:
        """Rest directions per window, components first [3, B, 1, 24]: the fixed ones, but for the children of the
        pelvis and spine3, whose layout is the body's (hips beside or below the pelvis, collars on or off the
        neck-shoulder line differ between rigs, people and the estimator) and is read off the window's initial
        estimate: each child's direction in the frame its siblings span, averaged over the window. With one fixed
        layout the decoder could only rotate a wrong rigid shape onto a body it does not fit."""
        joints = to_components(initial)  # [3, B, T, 24]
        zero = joints[:1, :, :1, :1] * 0.0  # [1, B, 1, 1]: broadcasts the fixed directions to the batch
        columns = [self.rest[j].reshape(3, 1, 1, 1) + zero for j in range(JOINTS)]
        for parent, children in MULTI_CHILD_FRAMES.items():
            origin = joints[..., parent : parent + 1]
            directions = [_unit(joints[..., c : c + 1] - origin) for c in children]
            frame = _frame(*directions)  # [3 component, 3 column, B, T, 1]
            for child, direction in zip(children, directions):
                local = (frame * direction.unsqueeze(1)).sum(0).mean(dim=2, keepdim=True)  # [3, B, 1, 1]
                columns[child] = _unit(local)
        return torch.cat(columns, dim=-1)

    def initial_estimate(self, canonical: torch.Tensor) -> torch.Tensor:
        flat = canonical.reshape(-1, self.window * JOINTS * 3)
        return self.initial_decoder(self.initial_encoder(flat)).reshape(_batch_shape(canonical.shape))

    def canonicalise(self, noisy: torch.Tensor) -> torch.Tensor:
        centre, rotation = self.canonical_frame(noisy)
        return rotate_rows(noisy - centre, rotation.transpose(-1, -2))

    @torch.no_grad()
    def set_initial_regression(self, noisy: torch.Tensor, clean: torch.Tensor, ridge: float = 1e-3) -> None:
        """Fits the initial estimate in closed form: ridge regression B from canonical noisy windows to canonical
        clean windows (same centring and heading), then its best rank-r approximation (reduced-rank regression:
        project onto the top principal directions of the fitted values)."""
        centre, rotation = self.canonical_frame(noisy)
        x = rotate_rows(noisy - centre, rotation.transpose(-1, -2)).reshape(len(noisy), -1)
        y = rotate_rows(clean - centre, rotation.transpose(-1, -2)).reshape(len(noisy), -1)
        x, y = x.double(), y.double()
        mean_x, mean_y = x.mean(0), y.mean(0)
        xc, yc = x - mean_x, y - mean_y
        cxx = xc.T @ xc / len(x)
        cyx = yc.T @ xc / len(x)
        cxx += ridge * torch.diagonal(cxx).mean() * torch.eye(cxx.shape[0], dtype=cxx.dtype)
        b = torch.linalg.solve(cxx, cyx.T).T  # [values, values]
        fitted_cov = b @ cxx @ b.T
        _, vectors = torch.linalg.eigh(fitted_cov)
        rank = self.initial_encoder.out_features
        u = vectors[:, -rank:]
        encoder = u.T @ b
        self.initial_encoder.weight.copy_(encoder.float())
        self.initial_encoder.bias.copy_((-encoder @ mean_x).float())
        self.initial_decoder.weight.copy_(u.float())
        self.initial_decoder.bias.copy_(mean_y.float())

    @staticmethod
    def canonical_frame(noisy: torch.Tensor):
        """Window centre (mean pelvis) [B,1,1,3] and heading rotation [B,1,1,3,3] (rows: forward, left, up) from
        the noisy window, so the network sees every window facing +x."""
        centre = noisy[:, :, 0:1, :].mean(dim=1, keepdim=True)
        lateral = (noisy[:, :, LEFT_HIP] - noisy[:, :, RIGHT_HIP] + noisy[:, :, LEFT_SHOULDER]
                   - noisy[:, :, RIGHT_SHOULDER]).mean(dim=1)
        left_xy = _normalize(lateral[:, :2])
        zero = torch.zeros_like(left_xy[:, 0])
        one = torch.ones_like(zero)
        left = torch.stack([left_xy[:, 0], left_xy[:, 1], zero], -1)
        forward = torch.stack([left_xy[:, 1], -left_xy[:, 0], zero], -1)
        up = torch.stack([zero, zero, one], -1)
        rotation = torch.stack([forward, left, up], dim=-2)  # v_canonical = rotation @ v_body
        return centre, rotation[:, None, None]

    def forward(self, noisy: torch.Tensor):
        """noisy [B, T, 24, 3] -> (joints [B,T,24,3] body frame, covariance [B,T,24,3,3] body frame, m^2,
        cholesky [B,T,24,3,3] canonical frame, m, bone lengths [B,23] m)."""
        centre, rotation = self.canonical_frame(noisy)
        x = rotate_rows(noisy - centre, rotation.transpose(-1, -2))
        initial = self.initial_estimate(x)

        tokens = torch.cat([x, x - initial], dim=-1).reshape(-1, self.window, 2 * JOINTS * 3)
        h = self.embed(tokens) + self.encoding
        for layer in self.encoder:
            h = layer(h)
        # Not expanded to the batch: until the first cross-attention the decoder only sees its own (learned)
        # queries, so that part folds into constants of the exported graph.
        q = (self.queries + self.encoding).unsqueeze(0)
        for layer in self.decoder:
            q = layer(q, h)
        q = self.final_norm(q)

        pose = self.pose_head(q)
        rotation_correction = pose[..., : JOINTS * 3].reshape(-1, self.window, JOINTS, 3)
        root_offset = pose[..., JOINTS * 3 :]
        correction_q = torch.cat([torch.ones_like(rotation_correction[..., :1]), rotation_correction], -1)
        # Kinematics components first (see mm3): [3, 3, B, T, 24] matrices, [3, B, T, 24] positions.
        correction = _quaternion_matrix(to_components(_normalize(correction_q)))

        rest = self.window_rest(initial) if self.adaptive_rest else self.rest
        initial_lengths = bone_vectors(initial).norm(dim=-1).mean(dim=1)  # [B, 23], one per window
        lengths = initial_lengths * torch.exp(self.length_head(q.mean(dim=1)))
        global_initial = _inverse_kinematics(to_components(initial), rest, lengths.unsqueeze(1))
        parent_initial = global_initial[..., [max(p, 0) for p in PARENTS]]
        local_initial = torch.cat(
            [global_initial[..., :1], mm3(transpose3(parent_initial[..., 1:]), global_initial[..., 1:])], dim=-1
        )
        local = mm3(local_initial, correction)
        root = to_components(initial[:, :, 0] + root_offset)
        joints = from_components(_forward_kinematics(root, local, lengths.unsqueeze(1), rest))

        raw = self.covariance_head(q)
        if self.has_evidence_head:
            features = noise_evidence(x, joints)
            raw = raw + self.evidence_head(torch.cat([q.expand(features.shape[0], -1, -1), features], -1))
        raw = raw.reshape(-1, self.window, JOINTS, 6)
        entries = torch.cat([F.softplus(raw[..., :3]) + 1e-6, raw[..., 3:]], -1)
        cholesky = _linear_map(_CHOLESKY, to_components(entries), 3) * 0.01  # centimetres -> metres
        covariance_canonical = mm3(cholesky, transpose3(cholesky))
        turn = matrices_to_components(rotation)  # [3, 3, B, 1, 1]
        covariance = matrices_from_components(mm3(mm3(transpose3(turn), covariance_canonical), turn))
        cholesky = matrices_from_components(cholesky)

        joints_body = rotate_rows(joints, rotation) + centre
        return joints_body, covariance, cholesky, lengths


class Exported(nn.Module):
    """The ONNX surface: noisy windows in, joints and covariances out."""

    def __init__(self, model: Hpstm):
        super().__init__()
        self.model = model

    def forward(self, noisy):
        joints, covariance, _, _ = self.model(noisy)
        return joints, covariance
