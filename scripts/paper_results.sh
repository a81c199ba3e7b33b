#!/usr/bin/env bash
# The paper's experiments end to end on one dynamics, as committed under docs/results/:
#   bash scripts/paper_results.sh [kinematic|pymunk] [SEEDS] [EPISODES] [CROSS_EPISODES]
# trains the grid (team sizes 3-6 x SEEDS, 5000 episodes) into runs/PHYSICS, evaluates the
# transfer tables (EPISODES per network, default 1000, noise 0/10/30/50 %) on the same dynamics and,
# with CROSS_EPISODES per network at noise 0/10 %, on the other one, writes the report to
# docs/results/PHYSICS and copies every run's final networks to assets/pretrained/PHYSICS.
# A killed run of this script resumes: finished runs are skipped, started ones continue exactly.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
physics=${1:-kinematic}
seeds=${2:-0-9}
episodes=${3:-1000}
cross_episodes=${4:-100}
# The committed grids were trained with the torch update (before the fused kernel became the
# default): KERNEL=torch, the default here, gives their bits again on a CPU whose MKL and ATen code
# paths are those that trained them (docs/training.md, "Across machines"); KERNEL=auto trains new ones.
kernel=${KERNEL:-torch}
case "$physics" in
  kinematic) other=pymunk ;;
  pymunk) other=kinematic ;;
  *) echo "physics: expected kinematic or pymunk, got '$physics'" >&2; exit 2 ;;
esac
bash scripts/setup.sh
runs=runs/$physics
docs=docs/results/$physics
boxpush=.venv/bin/boxpush
$boxpush sweep --agents 3,4,5,6 --seeds "$seeds" --episodes 5000 --physics "$physics" \
  --update-kernel "$kernel" --out "$runs"
# evaluate refuses to replace its tables: a rerun keeps those a killed run of this script finished.
[ -f "$runs/transfer.csv" ] || $boxpush evaluate "$runs" --physics "$physics" --episodes "$episodes" --out "$runs"
[ -f "$runs/cross_$other/transfer.csv" ] || $boxpush evaluate "$runs" --physics "$other" --noise 0,0.1 \
  --episodes "$cross_episodes" --out "$runs/cross_$other"
$boxpush report "$runs" --out "$docs" --force  # the report is redrawn from the results each time
cp "$runs/transfer.csv" "$runs/transfer.md" "$runs/timings.json" "$docs/"
mkdir -p "$docs/cross_$other"
cp "$runs/cross_$other/transfer.csv" "$runs/cross_$other/transfer.md" "$docs/cross_$other/"
for run in "$runs"/n*_s*; do
  mkdir -p "assets/pretrained/$physics/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/$physics/$(basename "$run")/"
done
echo "results: $docs/REPORT.md; networks: assets/pretrained/$physics/"
