#!/usr/bin/env bash
# Set up .venv, then run the main job: the scripted team policy on the paper's layout.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
for noise in 0 0.1 0.3 0.5; do
  .venv/bin/boxpush scripted --agents 4 --episodes 1000 --noise "$noise" "$@"
done
