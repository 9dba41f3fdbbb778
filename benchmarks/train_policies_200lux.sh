#!/usr/bin/env bash
# Record, train and export the learned E-VLA policies of policies/*_200lux.json, resumable: run
# it again after a kill and each stage continues where it stopped (evla-record --resume skips
# the saved episodes, evla-train --resume the trained steps; an exported policy is replaced).
#
#   bash benchmarks/train_policies_200lux.sh [image_only overlay adapter]
#
# Data: 92 Pick-Place demonstrations at 200 lux (36 from home, 36 from random arm poses, 20
# recovery episodes from random poses), the paper's per-lux count, regenerated deterministically
# under data/ (not committed). Each policy trains STEPS steps (default 4000, batch 32) into
# runs/<name>_200lux/ and is exported (float16 weights + training.json) to
# policies/checkpoints/<name>_200lux/, the folder its recipe names. THREADS=N sets torch's
# threads (default: all cores); the committed policies trained image_only and overlay side by
# side with THREADS=1, then adapter with the default.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYENV_VERSION="${PYENV_VERSION:-3.12.1}" MUJOCO_GL="${MUJOCO_GL:-egl}"
bin=.venv/bin
data=data/pickplace-200lux
steps="${STEPS:-4000}"

record=("$bin/evla-record" --out "$data" --task EVLA/PickPlace-v0 --lux 200 --episodes-per-lux 72 --recovery 20)
if [ -f "$data/meta/evla_sim/recording.json" ]; then "${record[@]}" --resume; else "${record[@]}"; fi

declare -A fusion_of=([image_only]=image [overlay]=overlay [adapter]=adapter)
for name in "${@:-image_only overlay adapter}"; do
    for one in $name; do
        fusion="${fusion_of[$one]:?unknown policy $one (image_only, overlay or adapter)}"
        out="runs/${one}_200lux"
        train=("$bin/evla-train" --dataset "$data" --out "$out" --steps "$steps" --batch-size 32
               --checkpoint-every 250 --export "policies/checkpoints/${one}_200lux" ${THREADS:+--threads "$THREADS"})
        if compgen -G "$out/checkpoints/[0-9]*/training_state.pt" >/dev/null; then
            "${train[@]}" --resume
        else
            "${train[@]}" --fusion "$fusion" --seed 0
        fi
    done
done
