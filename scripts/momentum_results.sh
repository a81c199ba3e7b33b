#!/usr/bin/env bash
# The momentum experiments (docs/momentum.md) end to end, as committed:
#   bash scripts/momentum_results.sh viscous|coulomb [EPISODES] [NOISES] [CROSS_EPISODES]
# trains the kinematic grid with ground friction MODEL into runs/momentum-MODEL (3-6 agents x 10
# seeds; coulomb sizes train until epsilon has annealed, which 5000 episodes of its short episodes
# do not reach), evaluates its transfer table at NOISES (default 0,0.1,0.3,0.5) with EPISODES per
# network (default 1000, the paper's) under MODEL, and the cross-dynamics tables at NOISES with
# CROSS_EPISODES (default 200): the momentum networks run with momentum none (cross_none), and the
# committed momentum-none networks (assets/pretrained/kinematic) run with MODEL
# (none_networks_with_MODEL); writes docs/results/momentum-MODEL (REPORT.md, tables,
# final_epsilon.md) and copies every run's networks to assets/pretrained/momentum-MODEL. The
# 3-seed pymunk check is scripts/momentum_pymunk_check.sh. A killed run of this script resumes:
# finished runs and transfer tables are kept (delete a table to replay it).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
model=${1:-viscous}
episodes=${2:-1000}
noise=${3:-0,0.1,0.3,0.5}
cross_episodes=${4:-200}
case "$model" in
  # team size:seeds:episodes
  viscous) grid="3-6:0-9:5000" ;;
  coulomb) grid="3:0-9:5000 4:0-9:7000 5:0-9:8500 6:0-9:11000" ;;
  *) echo "model: expected viscous or coulomb, got '$model'" >&2; exit 2 ;;
esac
runs=runs/momentum-$model
docs=docs/results/momentum-$model
boxpush=.venv/bin/boxpush
for cell in $grid; do
  IFS=: read -r n seeds train_episodes <<< "$cell"
  # The committed grids were trained with the torch update: --update-kernel torch gives their bits.
  $boxpush sweep --agents "$n" --seeds "$seeds" --episodes "$train_episodes" --scenario "momentum_$model" \
    --update-kernel torch --workers 2 --out "$runs"
done
# evaluate refuses to replace a table it wrote before: a rerun keeps the finished ones.
[ -f "$runs/transfer.csv" ] || $boxpush evaluate "$runs" --noise "$noise" --episodes "$episodes" \
  --out "$runs"
[ -f "$runs/cross_none/transfer.csv" ] || $boxpush evaluate "$runs" --scenario paper --noise "$noise" \
  --episodes "$cross_episodes" --out "$runs/cross_none"
none_nets="$runs/none_networks_with_$model"
[ -f "$none_nets/transfer.csv" ] || $boxpush evaluate assets/pretrained/kinematic \
  --scenario "momentum_$model" --noise "$noise" --episodes "$cross_episodes" --out "$none_nets"
$boxpush report "$runs" --out "$docs" --force
cp "$runs/transfer.csv" "$runs/transfer.md" "$docs/"
for table in cross_none "none_networks_with_$model"; do
  mkdir -p "$docs/$table"
  cp "$runs/$table/transfer.csv" "$runs/$table/transfer.md" "$docs/$table/"
done
.venv/bin/python -m training.reports.final_epsilon "$runs" > "$docs/final_epsilon.md"
for run in "$runs"/n*_s*; do
  mkdir -p "assets/pretrained/momentum-$model/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/momentum-$model/$(basename "$run")/"
done
echo "results: $docs/REPORT.md; networks: assets/pretrained/momentum-$model/"
