#!/usr/bin/env bash
# Rebuild a committed result's tables from the committed networks (assets/pretrained/) on a clean
# clone, into a scratch directory, and compare them byte for byte with the committed files:
#   bash scripts/regenerate.sh RESULT [OUT]
# RESULT is one of the names below (`bash scripts/regenerate.sh list` prints them); OUT (default
# runs/regenerate/RESULT) receives the rebuilt files, the committed ones are never written. Exit
# status 0 when every committed file is rebuilt identical, 1 when one differs (each is named).
# Training curves are not rebuilt: they need the runs' metrics.csv, which assets/ does not keep.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
names=$(sed -n 's/^  \([a-z0-9_|*-]*\)) *#.*/\1/p' "$0" | tr '\n' ' ')
result=${1:?"RESULT: expected one of: $names"}
out=${2:-runs/regenerate/$result}
boxpush=.venv/bin/boxpush
nets=assets/pretrained
# The venv, set up once, on the first table played (a bad RESULT fails before it).
setup() { [ -n "${set_up:-}" ] || { bash scripts/setup.sh; set_up=1; }; }
# evaluate DIR NETWORKS ARGS...: the tables of one evaluation, played into $out/DIR and compared
# with docs/results/DIR.
evaluate() {
  local dir=$1 networks=$2; shift 2
  setup
  mkdir -p "$out/$dir"
  $boxpush evaluate "$networks" --out "$out/$dir" --force "$@"
  compare "docs/results/$dir" "$out/$dir"
}
failed=0
# compare COMMITTED REBUILT: every transfer table file the committed directory holds, byte for byte.
compare() {
  local committed=$1 rebuilt=$2 file
  [ -d "$committed" ] || { echo "new: $committed holds nothing to compare with"; return; }
  for file in "$committed"/transfer*.csv "$committed"/transfer*.md; do
    [ -f "$file" ] || continue
    if cmp -s "$file" "$rebuilt/$(basename "$file")"; then
      echo "identical: $file"
    else
      echo "DIFFERS:   $file (rebuilt: $rebuilt/$(basename "$file"))"; failed=1
    fi
  done
}
case "$result" in
  list) sed -n 's/^  \([a-z0-9_|*-]*\)) *# \(.*\)/\1: \2/p' "$0"; exit 0 ;;
  kinematic)  # Tables 2-4 of the kinematic grid, 1000 episodes, evaluation seed 0 (7 min on 2 cores)
    evaluate kinematic "$nets/kinematic" --episodes 1000 ;;
  kinematic-seed1)  # the same tables with the independent evaluation seed 1
    evaluate kinematic/eval_seed1 "$nets/kinematic" --episodes 1000 --seed 1 ;;
  kinematic-cross)  # the kinematic networks on pymunk, 50 episodes, noise 0/10 %
    evaluate kinematic/cross_pymunk "$nets/kinematic" --physics pymunk --noise 0,0.1 --episodes 50 ;;
  pymunk)  # Tables 2-4 of the pymunk grid (3 seeds), 100 episodes
    evaluate pymunk "$nets/pymunk" --physics pymunk --episodes 100 ;;
  authors_2019)  # the authors' reading (100 seeds) tested their way, ours, and with untrained extras (about 72 min)
    evaluate authors_2019/eval_authors "$nets/authors_2019" --assignment cyclic --max-steps 201 \
      --episodes 500 --select top:50
    evaluate authors_2019/eval_ours "$nets/authors_2019" --episodes 500
    evaluate authors_2019/eval_authors_fresh "$nets/authors_2019" --assignment cyclic --max-steps 201 \
      --episodes 500 --select top:50 --extra-members fresh ;;
  parameter_sharing|team_pool|obstacle_off_40|viscous_off_40)  # a study variant's 10-seed grid, 1000 episodes
    evaluate "$result" "$nets/ablations/$result" --episodes 1000 ;;
  momentum-viscous|momentum-coulomb)  # a momentum grid's tables, with and without its momentum
    model=${result#momentum-}
    evaluate "$result" "$nets/$result" --episodes 1000
    evaluate "$result/cross_none" "$nets/$result" --scenario paper --episodes 200
    evaluate "$result/none_networks_with_$model" "$nets/kinematic" --scenario "momentum_$model" --episodes 200 ;;
  study-*)  # one variant's own table of the paper-readings study (study-VARIANT), 5 seeds, 100 episodes
    variant=${result#study-}
    setup
    case "$variant" in
      baseline) networks=$nets/kinematic ;;
      momentum_viscous|momentum_coulomb) networks=$nets/${variant/_/-} ;;
      *) networks=$nets/ablations/$variant ;;
    esac
    $boxpush ablate studies/paper_readings.toml --out "$out" --seeds 0-4 --update-kernel torch \
      --eval-episodes 100 --no-interactions --variants "$variant" --networks "$variant=$networks" --force
    compare "docs/results/ablations/tables/$variant/default" "$out/tables/$variant/default" ;;
  *) echo "RESULT: expected one of: $names, got '$result'" >&2
     exit 2 ;;
esac
exit "$failed"
