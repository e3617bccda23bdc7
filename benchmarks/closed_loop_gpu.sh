#!/usr/bin/env bash
# The closed-loop study's protocol (closed_loop.py: person-like demonstrations, objects moved per episode, E = 10
# epochs of each training set, DATS also at Raw's steps, held-out loss per checkpoint, chunked and temporally
# ensembled trials, the 10 s no-progress rule) with images: the three wrist cameras (96x128, drawn from the task
# world) and the 21 joint values, stock ACT with its ResNet18 trained from scratch (pretrained weights cannot be
# downloaded here), or act_siglip2 with SIGLIP2=DIR (a local SigLIP 2 checkpoint). One part (bag_tape, seed 0) is
# sized by estimate for under 10 minutes on one H100; it has not been run (no device was lent to the session that
# wrote it). Results go to benchmarks/results/closed_loop_gpu/; extra arguments go to closed_loop.py.
set -euo pipefail
cd "$(dirname "$0")/.."
extra=()
if [[ -n "${SIGLIP2:-}" ]]; then extra+=(--siglip2-model "$SIGLIP2"); fi
exec "${PYTHON:-.venv/bin/python}" benchmarks/closed_loop.py --observation wrist_cameras --device cuda \
  --threads 8 --num-workers 4 --tasks bag_tape --seeds 0 --batch-size 32 --dim-model 256 --layers 4 \
  --lr 1e-4 --checkpoint-every 250 --work outputs/closed_loop_gpu --results benchmarks/results/closed_loop_gpu \
  "${extra[@]}" "$@"
