#!/usr/bin/env bash
# The full 10-seed grid of one study variant (the variants that come closest to the
# paper get it), as committed in docs/results/<VARIANT>/:
#   bash scripts/variant_grid.sh VARIANT [EVAL_EPISODES]
# trains seeds 5-9 beside the study's seeds 0-4 (scripts/study_runs.sh, same flags, same
# directory runs/ablations/runs/VARIANT), plays the transfer table of all 10 seeds at noises
# 0/10/30/50 % with EVAL_EPISODES per network (default 1000, the paper's), writes the report to
# docs/results/VARIANT and copies seeds 5-9's networks beside 0-4's in
# assets/pretrained/ablations/VARIANT. A killed run resumes: finished runs are skipped, and a
# transfer table already written is kept (delete it to replay).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
variant=${1:?usage: variant_grid.sh VARIANT [EVAL_EPISODES]}
episodes=${2:-1000}
runs=runs/ablations/runs/$variant
docs=docs/results/$variant
bash scripts/study_runs.sh 5-9 "$variant"
# evaluate takes the env settings (obstacle, momentum, ...) from each run's config.json.
[ -f "$runs/transfer.csv" ] || .venv/bin/boxpush evaluate "$runs" --episodes "$episodes" --out "$runs"
.venv/bin/boxpush report "$runs" --out "$docs" --force
cp "$runs/transfer.csv" "$runs/transfer.md" "$docs/"
.venv/bin/python -m training.reports.final_epsilon "$runs" > "$docs/final_epsilon.md"
for run in "$runs"/n*_s[5-9]; do
  mkdir -p "assets/pretrained/ablations/$variant/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/ablations/$variant/$(basename "$run")/"
done
echo "10-seed grid: $docs/REPORT.md; networks: assets/pretrained/ablations/$variant/"
