#!/usr/bin/env bash
# The deployment figures of benchmarks/deploy_latency.py for the paper's configuration (base-size SigLIP 2
# tower, ACT dim 512, chunk 100; chunked and temporal ensembling) on one CUDA GPU, e.g. through the device tool:
#   run(command="bash benchmarks/h100_deploy.sh", carry=[".venv"], timeout_s=600)
# Under 10 minutes: start-up ~1 min, 5 synchronous configurations x 30 s, 2 async runs, policy_latency.py.
# Not run yet: no GPU was lent to the session that wrote it.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export HF_HUB_OFFLINE=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
timeout 420 "$PY" benchmarks/deploy_latency.py --device cuda --seconds 30 --towers tiny,base --async-towers tiny,base
timeout 150 "$PY" benchmarks/policy_latency.py --device cuda --repeats 20 --batch 16
