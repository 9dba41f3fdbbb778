#!/usr/bin/env bash
# GPU check (under 5 minutes on one H100-class GPU; the test suite never needs a GPU): E-VLA on
# SmolVLA at the paper's size trained for a few hundred steps (steps/s, peak memory), the small
# policies' training steps/s, then the env rendered and simulated through EGL in 1 and 16
# processes. Writes runs/gpu_check.json. Extra arguments go to benchmarks/smolvla_gpu_check.py.
#
# On a machine with the README's install:        bash benchmarks/gpu_check.sh
# On a bare CUDA machine (PyTorch, no network):   build the bundle where pip works,
#     .venv/bin/python benchmarks/gpu_bundle.py --out runs/gpu_bundle
# copy the checkout with runs/gpu_bundle/ to the GPU machine (benchmarks/gpu_carry.py trim first
# leaves the committed checkpoints and results behind, where a copy is limited to 64 MiB), then there
#     PYTHON=python3 bash benchmarks/gpu_check.sh --bundle runs/gpu_bundle
# which installs the bundle's wheels with pip --no-index --no-deps into a folder of its own
# (EVLA_GPU_SITE, default /tmp/evla_gpu_site) and runs the project from the checkout.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
if [ "${1:-}" = "--bundle" ]; then
    bundle="$2"
    shift 2
    site="${EVLA_GPU_SITE:-/tmp/evla_gpu_site}"
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$site" "$bundle"/*.whl
    export PYTHONPATH="$site:$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || { echo "no nvidia-smi: no GPU"; exit 2; }
mkdir -p runs
export MUJOCO_GL=egl HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
timeout 300 "$PY" benchmarks/smolvla_gpu_check.py --json runs/gpu_check.json "$@"
