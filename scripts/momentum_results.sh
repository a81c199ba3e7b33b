#!/usr/bin/env bash
# The momentum experiments of issue 11 (docs/momentum.md) end to end, as committed:
#   bash scripts/momentum_results.sh viscous|coulomb [TRAIN_EPISODES] [SEEDS] [EPISODES] [CROSS_EPISODES]
# trains the kinematic grid (team sizes 3-6 x SEEDS) with ground friction MODEL into
# runs/momentum-MODEL (TRAIN_EPISODES per run: 5000 for viscous; 8000 for coulomb, where 5000
# episodes end before epsilon has annealed; SEEDS: 0-9 for viscous, 0-4 for coulomb, which the
# session's time allowed), evaluates the transfer tables at 0/10/30/50 % noise
# with EPISODES per network (default 200) under MODEL, the cross-dynamics tables at 0/10 % noise
# with CROSS_EPISODES (default 200): the momentum networks run with momentum none (cross_none),
# and the committed momentum-none networks (assets/pretrained/kinematic) run with MODEL; writes
# docs/results/momentum-MODEL and copies every run's networks to assets/pretrained/momentum-MODEL.
# A killed run of this script resumes: finished runs and transfer tables are kept.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
model=${1:-viscous}
case "$model" in
  viscous) default_train=5000; default_seeds=0-9 ;;
  coulomb) default_train=8000; default_seeds=0-4 ;;
  *) echo "model: expected viscous or coulomb, got '$model'" >&2; exit 2 ;;
esac
train_episodes=${2:-$default_train}
seeds=${3:-$default_seeds}
episodes=${4:-200}
cross_episodes=${5:-200}
runs=runs/momentum-$model
docs=docs/results/momentum-$model
boxpush=.venv/bin/boxpush
$boxpush sweep --agents 3,4,5,6 --seeds "$seeds" --episodes "$train_episodes" --momentum "$model" \
  --workers 1 --out "$runs"
# evaluate refuses to replace a table it wrote before: a rerun keeps the finished ones.
[ -f "$runs/transfer.csv" ] || $boxpush evaluate "$runs" --episodes "$episodes" --out "$runs"
[ -f "$runs/cross_none/transfer.csv" ] || $boxpush evaluate "$runs" --momentum none \
  --noise 0,0.1 --episodes "$cross_episodes" --out "$runs/cross_none"
none_nets="$runs/none_networks_with_$model"
[ -f "$none_nets/transfer.csv" ] || $boxpush evaluate assets/pretrained/kinematic \
  --momentum "$model" --noise 0,0.1 --episodes "$cross_episodes" --out "$none_nets"
$boxpush report "$runs" --out "$docs" --force
cp "$runs/transfer.csv" "$runs/transfer.md" "$runs/timings.json" "$docs/"
for table in cross_none "none_networks_with_$model"; do
  mkdir -p "$docs/$table"
  cp "$runs/$table/transfer.csv" "$runs/$table/transfer.md" "$runs/$table/timings.json" "$docs/$table/"
done
.venv/bin/python scripts/final_epsilon.py "$runs" > "$docs/final_epsilon.md"
for run in "$runs"/n*_s*; do
  mkdir -p "assets/pretrained/momentum-$model/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/momentum-$model/$(basename "$run")/"
done
echo "results: $docs/REPORT.md; networks: assets/pretrained/momentum-$model/"
