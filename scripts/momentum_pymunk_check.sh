#!/usr/bin/env bash
# The momentum pymunk check: 3 seeds of 4 agents trained on the rigid-body backend with ground
# friction MODEL, their same-size success at 10 % noise on pymunk and on the kinematic backend,
# into docs/results/momentum-MODEL/pymunk_check and assets/pretrained/momentum-MODEL/pymunk.
#   bash scripts/momentum_pymunk_check.sh viscous|coulomb [EVAL_EPISODES] [TRAIN_EPISODES]
# TRAIN_EPISODES defaults to the committed check's 3000; the issue asks for as many as the
# kinematic grid's 4-agent runs (viscous 5000, coulomb 7000, so that epsilon anneals), which the
# sessions' two cores have not run.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
model=${1:-viscous}
episodes=${2:-100}
train_episodes=${3:-3000}
case "$model" in
  viscous|coulomb) ;;
  *) echo "model: expected viscous or coulomb, got '$model'" >&2; exit 2 ;;
esac
runs=runs/momentum-$model
docs=docs/results/momentum-$model
boxpush=.venv/bin/boxpush
check=$runs-pymunk
$boxpush sweep --agents 4 --seeds 0-2 --episodes "$train_episodes" --physics pymunk \
  --scenario "momentum_$model" --update-kernel torch --workers 2 --out "$check"
[ -f "$check/transfer.csv" ] || $boxpush evaluate "$check" --physics pymunk --run-agents 4 \
  --noise 0.1 --episodes "$episodes" --out "$check"
[ -f "$check/cross_kinematic/transfer.csv" ] || $boxpush evaluate "$check" --physics kinematic \
  --run-agents 4 --noise 0.1 --episodes "$episodes" --out "$check/cross_kinematic"
mkdir -p "$docs/pymunk_check/cross_kinematic"
cp "$check/transfer.csv" "$check/transfer.md" "$docs/pymunk_check/"
cp "$check/cross_kinematic/transfer.csv" "$check/cross_kinematic/transfer.md" "$docs/pymunk_check/cross_kinematic/"
.venv/bin/python -m training.reports.final_epsilon "$check" > "$docs/pymunk_check/final_epsilon.md"
for run in "$check"/n*_s*; do
  mkdir -p "assets/pretrained/momentum-$model/pymunk/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/momentum-$model/pymunk/$(basename "$run")/"
done
echo "pymunk check: $docs/pymunk_check/"
