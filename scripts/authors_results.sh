#!/usr/bin/env bash
# The authors' reading end to end, as committed under docs/results/authors_2019/:
#   bash scripts/authors_results.sh [SEEDS] [TOP]
# trains team sizes 3-6 x SEEDS (default 0-99) x 8000 episodes of scenario authors_2019 with
# the learner overlay authors_2019 into runs/authors_2019, tests them the authors' way (cyclic
# copies, 201 steps, 500 episodes, the mean of all seeds and of the TOP best per cell, default
# half the seeds) and ours (a random assignment per episode, 500 steps), writes the report to
# docs/results/authors_2019 and copies every run's networks to assets/pretrained/authors_2019.
# A killed run resumes: finished runs are skipped, started ones continue exactly, finished
# evaluations are kept. RUNS=DIR trains into DIR instead (a fresh grid beside an old one).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
seeds=${1:-0-99}
bash scripts/setup.sh
runs=${RUNS:-runs/authors_2019}
docs=docs/results/authors_2019
boxpush=.venv/bin/boxpush
count=$(.venv/bin/python -c "from training.config import parse_seeds; print(len(parse_seeds('$seeds')))")
top=${2:-$((count / 2))}
$boxpush sweep --scenario authors_2019 --learner authors_2019 --agents 3-6 --seeds "$seeds" \
  --episodes 8000 --workers 2 --out "$runs"
[ -f "$runs/eval_authors/transfer_summary.md" ] || $boxpush evaluate "$runs" --assignment cyclic \
  --max-steps 201 --episodes 500 --select "top:$top" --out "$runs/eval_authors"
[ -f "$runs/eval_ours/transfer_summary.md" ] || $boxpush evaluate "$runs" --episodes 500 --out "$runs/eval_ours"
# The extra members of a larger team untrained (a filling the stored code leaves open).
[ -f "$runs/eval_authors_fresh/transfer_summary.md" ] || $boxpush evaluate "$runs" --assignment cyclic \
  --max-steps 201 --episodes 500 --select "top:$top" --extra-members fresh --out "$runs/eval_authors_fresh"
# Figs. 10-11, traces, failures and the authors'-way tables of the runs (its own REPORT.md, which
# reads the sweep directory's transfer.csv), redrawn from the runs each time.
cp "$runs/eval_authors/transfer.csv" "$runs/eval_authors/transfer.md" "$runs/"
$boxpush report "$runs" --out "$docs/sweep" --force
.venv/bin/python -m training.reports.authors_report "$runs" --authors-eval "$runs/eval_authors" \
  --ours-eval "$runs/eval_ours" --top "$top" --out "$docs" \
  --also "Tested the authors' way, extra members untrained=$runs/eval_authors_fresh"
for ev in eval_authors eval_ours eval_authors_fresh; do
  mkdir -p "$docs/$ev"
  cp "$runs/$ev"/transfer*.csv "$runs/$ev"/transfer*.md "$runs/$ev/timings.json" "$docs/$ev/"
done
# The headline tables (the authors' protocol: all seeds, and the top half) and the grid's wall time.
cp "$runs/eval_authors/transfer.csv" "$runs/eval_authors/transfer_top$top.csv" "$runs/timings.json" "$docs/"
for run in "$runs"/n*_s*; do
  mkdir -p "assets/pretrained/authors_2019/$(basename "$run")"
  cp "$run/networks.pt" "$run/config.json" "assets/pretrained/authors_2019/$(basename "$run")/"
done
echo "results: $docs/REPORT.md; networks: assets/pretrained/authors_2019/"
