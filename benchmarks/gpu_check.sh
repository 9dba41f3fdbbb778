#!/usr/bin/env bash
# GPU check (under 5 minutes on one H100-class GPU; the test suite never needs a GPU):
# E-VLA on SmolVLA at the paper's size trained for a few hundred steps (steps/s, peak memory),
# then the env rendered and simulated through EGL. Run from a checkout with the README's install.
#   bash benchmarks/gpu_check.sh [--vlm /path/to/SmolVLM2-500M-Video-Instruct] [--steps 300] ...
# Writes runs/gpu_check.json. Extra arguments go to benchmarks/smolvla_gpu_check.py.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || { echo "no nvidia-smi: no GPU"; exit 2; }
mkdir -p runs
export MUJOCO_GL=egl HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
timeout 300 "$PY" benchmarks/smolvla_gpu_check.py --json runs/gpu_check.json "$@"
