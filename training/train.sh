#!/usr/bin/env bash
# One command: export the training data through the Rust CLI, train the smoother from scratch, export ONNX and
# copy it to assets/models/hpstm-bodies.onnx (the default model file).
# Usage: training/train.sh [MINUTES] (default 55; extra args go to train.py).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
minutes="${1:-55}"
shift || true
training/setup.sh
# Debug build: the export is I/O-bound enough, and release builds are kept for benchmarks on this shared machine.
cargo build --bin esfp
data="training/out/data"
mkdir -p "$data"
[[ -f "$data/train.npy" ]] || "${CARGO_TARGET_DIR:-target}"/debug/esfp dataset export --split train --out "$data" --mirror
[[ -f "$data/validation.npy" ]] || "${CARGO_TARGET_DIR:-target}"/debug/esfp dataset export --split validation --out "$data"
commit="$(git rev-parse HEAD)"
training/.venv/bin/python training/train.py --data "$data" --out training/out/run --minutes "$minutes" "$@"
mkdir -p assets/models
# The replaced card's stream settings (bone prior, layout correction, fallback) carry over to the new one.
previous_card="training/out/run/replaced_card.json"
if [[ -f assets/models/hpstm-bodies.json ]]; then cp assets/models/hpstm-bodies.json "$previous_card"; fi
cp training/out/run/hpstm.onnx assets/models/hpstm-bodies.onnx
training/.venv/bin/python training/model_card.py --run training/out/run --commit "$commit" \
    --command "training/train.sh $minutes $*" --settings-from "$previous_card" --out assets/models/hpstm-bodies.json
