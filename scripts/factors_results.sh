#!/usr/bin/env bash
# The factor study of the authors' code, as committed in docs/results/authors_factors:
#   bash scripts/factors_results.sh [VARIANTS]
# plays (or reads back, where docs/results/authors_factors/tables holds them for the same networks)
# the transfer tables of every variant run so far (VARIANTS, default the list below) and writes
# ablations.csv, intervals.csv, differences.csv, interactions.csv, REPORT.md and figures. The
# networks are the committed ones: the authors' reading (assets/pretrained/authors_2019), our SPEC
# reading (assets/pretrained/kinematic) and each training factor (assets/pretrained/authors_factors/),
# so this runs on a clean clone. A training factor not yet run trains into runs/authors_factors/runs/
# (10 seeds x 8000 episodes: 5-33 min each on 2 cores); RUNS=1 takes a factor's networks from
# there where its training has finished (else from assets/) and copies them to
# assets/pretrained/authors_factors/ afterwards; the authors' reading from runs/authors_2019 where
# it lies there.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
trained="authors_open_arena authors_rotation_10 authors_swept_arcs authors_our_learner authors_5000_episodes authors_paper_places authors_paper_reward authors_cd1 spec_rotation_5 spec_checkpoints spec_authors_reward spec_authors_places spec_funnel spec_authors_learner"
evals="authors_random_assignment,authors_cap_500,authors_extra_fresh,authors_extra_explore,spec_cyclic,spec_cap_201,spec_extra_fresh,spec_extra_explore"
variants=${1:-authors,spec,$(echo $trained | tr ' ' ','),$evals}
bash scripts/setup.sh
authors=assets/pretrained/authors_2019
[ -z "${RUNS:-}" ] || [ ! -d runs/authors_2019 ] || authors=runs/authors_2019
networks=(--networks authors=$authors --networks spec=assets/pretrained/kinematic)
for variant in $trained; do
  # A factor whose training has finished (ablate_train.json, its wall time, is written last).
  for source in ${RUNS:+runs/authors_factors/runs} assets/pretrained/authors_factors; do
    if [ -f "$source/$variant/ablate_train.json" ]; then
      networks+=(--networks "$variant=$source/$variant")
      break
    fi
  done
done
.venv/bin/boxpush ablate studies/authors_factors.toml --seeds 0-9 --out docs/results/authors_factors \
  --workers "${WORKERS:-2}" "${networks[@]}" --variants "$variants"
if [ -n "${RUNS:-}" ]; then
  for variant in $trained; do
    [ -f "runs/authors_factors/runs/$variant/ablate_train.json" ] || continue
    for run in "runs/authors_factors/runs/$variant"/n*_s*; do
      mkdir -p "assets/pretrained/authors_factors/$variant/$(basename "$run")"
      cp "$run/networks.pt" "$run/config.json" "assets/pretrained/authors_factors/$variant/$(basename "$run")/"
    done
    cp "runs/authors_factors/runs/$variant/ablate_train.json" "assets/pretrained/authors_factors/$variant/"  # its wall time
  done
fi
echo "study: docs/results/authors_factors/REPORT.md"
