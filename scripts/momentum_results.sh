#!/usr/bin/env bash
# The momentum experiments of issue 11 (docs/momentum.md) end to end, as committed:
#   bash scripts/momentum_results.sh viscous|coulomb [EPISODES] [NOISE]
# trains the kinematic grid with ground friction MODEL into runs/momentum-MODEL, one sweep per
# team size with the seeds and episodes the committed grid has (below: the session's time allowed
# no more seeds; coulomb sizes train until epsilon has annealed, which 5000 episodes of its short
# episodes do not reach), evaluates the transfer table at NOISE (default 0.1; the issue's full set
# is 0,0.1,0.3,0.5) with EPISODES per network (default 100) under MODEL, the cross-dynamics tables
# at 10 % noise: the momentum networks run with momentum none (cross_none), and the committed
# momentum-none networks (assets/pretrained/kinematic) run with MODEL (none_networks_with_MODEL);
# writes docs/results/momentum-MODEL (REPORT.md, tables, final_epsilon.md) and copies every run's
# networks to assets/pretrained/momentum-MODEL; then the 3-seed pymunk check (pymunk_check/). A killed run of this script resumes: finished runs
# and transfer tables are kept. A run of E episodes equals a shorter run of the same seed run on
# to E (epsilon follows the env steps, not the episode count); the committed coulomb 4-, 5- and
# 6-agent runs were run on that way from 5000, 6500 and 8000 episodes.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
model=${1:-viscous}
episodes=${2:-100}
noise=${3:-0.1}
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
  $boxpush sweep --agents "$n" --seeds "$seeds" --episodes "$train_episodes" --momentum "$model" \
    --workers 2 --out "$runs"
done
# evaluate refuses to replace a table it wrote before: a rerun keeps the finished ones.
[ -f "$runs/transfer.csv" ] || $boxpush evaluate "$runs" --noise "$noise" --episodes "$episodes" \
  --out "$runs"
[ -f "$runs/cross_none/transfer.csv" ] || $boxpush evaluate "$runs" --momentum none --noise 0.1 \
  --episodes "$episodes" --out "$runs/cross_none"
none_nets="$runs/none_networks_with_$model"
[ -f "$none_nets/transfer.csv" ] || $boxpush evaluate assets/pretrained/kinematic \
  --momentum "$model" --noise 0.1 --episodes "$episodes" --out "$none_nets"
$boxpush report "$runs" --out "$docs" --force
cp "$runs/transfer.csv" "$runs/transfer.md" "$docs/"
for table in cross_none "none_networks_with_$model"; do
  mkdir -p "$docs/$table"
  cp "$runs/$table/transfer.csv" "$runs/$table/transfer.md" "$docs/$table/"
done
.venv/bin/python scripts/final_epsilon.py "$runs" > "$docs/final_epsilon.md"
for run in "$runs"/n*_s*; do
  mkdir -p "assets/pretrained/momentum-$model/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/momentum-$model/$(basename "$run")/"
done
# The pymunk check: 3 seeds of 4 agents for 3000 episodes on the rigid-body backend, their
# same-size success at 10 % noise on pymunk and on the kinematic backend.
check=$runs-pymunk
$boxpush sweep --agents 4 --seeds 0-2 --episodes 3000 --physics pymunk --momentum "$model" \
  --workers 1 --out "$check"
[ -f "$check/transfer.csv" ] || $boxpush evaluate "$check" --physics pymunk --run-agents 4 \
  --noise 0.1 --episodes "$episodes" --out "$check"
[ -f "$check/cross_kinematic/transfer.csv" ] || $boxpush evaluate "$check" --physics kinematic \
  --run-agents 4 --noise 0.1 --episodes "$episodes" --out "$check/cross_kinematic"
mkdir -p "$docs/pymunk_check/cross_kinematic"
cp "$check/transfer.csv" "$check/transfer.md" "$docs/pymunk_check/"
cp "$check/cross_kinematic/transfer.csv" "$check/cross_kinematic/transfer.md" "$docs/pymunk_check/cross_kinematic/"
.venv/bin/python scripts/final_epsilon.py "$check" > "$docs/pymunk_check/final_epsilon.md"
for run in "$check"/n*_s*; do
  mkdir -p "assets/pretrained/momentum-$model/pymunk/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/momentum-$model/pymunk/$(basename "$run")/"
done
echo "results: $docs/REPORT.md; networks: assets/pretrained/momentum-$model/"
