#!/usr/bin/env bash
# The image-based closed-loop experiment, prepared for one GPU: the three wrist cameras (96x128, drawn from the
# task world) and the 21 joint values, stock ACT with its ResNet18 trained from scratch (pretrained weights cannot
# be downloaded here), or act_siglip2 with SIGLIP2=DIR (a local SigLIP 2 checkpoint). Raw, DATS and Gap, the same
# ACT settings for each. Sized by estimate for about 10 minutes on one H100; it has not been run (no device was
# lent to the session that wrote it). Extra arguments go to closed_loop.py (e.g. --tasks bag_tape --steps 500).
set -euo pipefail
cd "$(dirname "$0")/.."
extra=()
if [[ -n "${SIGLIP2:-}" ]]; then extra+=(--siglip2-model "$SIGLIP2"); fi
exec "${PYTHON:-.venv/bin/python}" benchmarks/closed_loop.py --observation wrist_cameras --device cuda \
  --threads 8 --num-workers 4 --tasks lid_eraser,bag_tape,tray_wipe --demonstrations 20 --steps 1500 \
  --trials 20 --batch-size 32 --dim-model 256 --layers 4 --chunk-size 100 --lr 1e-4 --timelines raw,dats,gap \
  --seed 0 --out outputs/closed_loop_gpu --overwrite "${extra[@]}" "$@"
