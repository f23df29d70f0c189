#!/usr/bin/env bash
# The teacher chain of `make teacher-demo` with a pretrained Qwen2.5-VL-3B on one GPU
# (docs/teacher.md). Needs the model in the Hugging Face cache or MODEL=a local folder; runs
# unchanged wherever `torch.cuda.is_available()`. Every setting is in examples/train/teacher-gpu.toml.
#
#   MODEL=/models/Qwen2.5-VL-3B-Instruct examples/teacher_gpu.sh build/teacher-gpu
set -euo pipefail
OUT=${1:-build/teacher-gpu}
MODEL=${MODEL:-Qwen/Qwen2.5-VL-3B-Instruct}
PY=${PYTHON:-python}
DEMOS=${DEMOS:-200}
export MUJOCO_GL=${MUJOCO_GL:-egl}

"$PY" -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else "no GPU: use make teacher-demo")'
rm -rf "$OUT"
"$PY" -m vla0_data.testing.reach_demos "$OUT/demos" --episodes "$DEMOS"
"$PY" -m vla0_data convert "$OUT"/demos/episode_* --pipeline pipelines/reach_demos.toml --out "$OUT/shards"
"$PY" -m vla0_data train "$OUT/shards" --out "$OUT/run" --config examples/train/teacher-gpu.toml --model "$MODEL"
"$PY" -m vla0_data.jumpstart.chain "$OUT/run" --episodes 100 --report "$OUT/policy_alone.json"
"$PY" -m vla0_data jumpstart --teacher "$OUT/run" --steps 60000 --seeds 3 \
    --report "$OUT/report.json" --plot "$OUT/teacher.png"
