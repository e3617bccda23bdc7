#!/usr/bin/env bash
# The paper suite (paper_suite.py: its six tasks, its operator's regime and numbers of demonstrations, Raw at 10
# epochs and DATS at Raw's steps, 25 trials per policy and execution) in the paper's image configuration: the three
# wrist cameras (96x128, drawn from the task world) and the 21 joint values, act_siglip2 with SIGLIP2=DIR (a local
# SigLIP 2 checkpoint; without it stock ACT with its ResNet18 from scratch, as weights cannot be downloaded here).
# Not run yet: no device was lent to the session that wrote it. One part per call by default (--max-parts 1);
# results go to benchmarks/results/paper_suite_gpu/; extra arguments go to closed_loop.py (e.g. --tasks bag_tape).
set -euo pipefail
cd "$(dirname "$0")/.."
extra=()
if [[ -n "${SIGLIP2:-}" ]]; then extra+=(--siglip2-model "$SIGLIP2"); fi
exec "${PYTHON:-.venv/bin/python}" benchmarks/paper_suite.py --parts --observation=wrist_cameras --device=cuda \
  --threads=8 --num-workers=4 --batch-size=16 --dim-model=256 --layers=4 --lr=1e-5 --max-parts=1 \
  --work=outputs/paper_suite_gpu --results=benchmarks/results/paper_suite_gpu "${extra[@]}" "$@"
