#!/usr/bin/env bash
# Set up .venv, then run the main job: the paper's default training (4 agents, kinematic,
# 5000 episodes, seed 0) into runs/, ending with its learning curve; extra arguments go to train.py.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
out="runs/main-$(date +%Y%m%d-%H%M%S)"
.venv/bin/python train.py --agents 4 --episodes 5000 --physics kinematic --seed 0 --out "$out" "$@"
echo "learning curve: $out/learning_curve_n4.png"
