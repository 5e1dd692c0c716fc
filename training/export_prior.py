"""Exports the ablation "linear prior alone": the trained model with its Transformer's corrections switched off.

The pose and length heads are zeroed, so every window's output is the frozen reduced-rank linear estimate put
through the same inverse/forward kinematics (initial bone lengths, no rotation or root corrections); the
covariance head is kept so the file runs in the Rust smoother unchanged. `esfp eval` with
ESFP_HPSTM_MODEL=<this file> then measures what the Transformer adds over its prior.

Usage: export_prior.py CHECKPOINT.pt OUT.onnx
"""

import argparse
from pathlib import Path

import torch

from export import export_onnx, load_checkpoint

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("out", type=Path)
    args = parser.parse_args()
    model = load_checkpoint(args.checkpoint)
    with torch.no_grad():
        for head in (model.pose_head, model.length_head):
            head.weight.zero_()
            head.bias.zero_()
    export_onnx(model, args.out)
    print(f"exported the prior-only model to {args.out}")
