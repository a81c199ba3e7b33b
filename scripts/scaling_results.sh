#!/usr/bin/env bash
# The scaling study (studies/scaling.toml), as committed under docs/results/scaling/:
#   bash scripts/scaling_results.sh [RECIPES] [ARENAS]
# trains every runnable recipe (or the comma-separated RECIPES, each a recipe or ARENA/RECIPE for
# one arena only) in every arena (or ARENAS) into
# runs/scaling (10 seeds each; finished runs are skipped, started ones resume exactly, finished
# tables are read back), tests each at run sizes 2-12 and on the held-out layouts, writes
# scaling.csv, summary.csv, REPORT.md, figures/ and tables/ to docs/results/scaling and copies
# every trained run's networks to assets/pretrained/scaling/ARENA/RECIPE/. RUNS=DIR trains there.
# On a clean clone the committed recipes are read from assets/ and docs/, not trained again.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
runs=${RUNS:-runs/scaling}
docs=docs/results/scaling
# A clean clone: the committed recipes' networks (and training wall times) and tables are put
# where the study reads them, so it trains and plays only what is not committed.
for recipe in assets/pretrained/scaling/*/*; do
  where="$runs/runs/${recipe#assets/pretrained/scaling/}"
  [ -d "$where" ] || { mkdir -p "$(dirname "$where")"; cp -r "$recipe" "$where"; }
done
for table in "$docs"/tables/*/*; do
  where="$runs/tables/${table#"$docs"/tables/}"
  [ -d "$where" ] || { mkdir -p "$(dirname "$where")"; cp -r "$table" "$where"; }
done
# The planners' anchors (boxpush anchors: field 300, search 100 episodes per cell), shown in the REPORT.
[ -d "$docs/anchors" ] && [ ! -d "$runs/anchors" ] && cp -r "$docs/anchors" "$runs/"
.venv/bin/boxpush scale studies/scaling.toml --out "$runs" --workers "${WORKERS:-2}" \
  --recipes "${1:-}" --arenas "${2:-}"
mkdir -p "$docs"
cp "$runs/scaling.csv" "$runs/summary.csv" "$runs/REPORT.md" "$docs/"
rm -rf "$docs/figures" "$docs/tables"
cp -r "$runs/figures" "$runs/tables" "$docs/"
.venv/bin/boxpush claims scaling --write  # the REPORT's claims block, from the committed claims.toml
for recipe in "$runs"/runs/*/*; do  # each recipe's training wall times
  [ -f "$recipe/timings.json" ] || continue
  mkdir -p "assets/pretrained/scaling/${recipe#"$runs"/runs/}"
  cp "$recipe/timings.json" "assets/pretrained/scaling/${recipe#"$runs"/runs/}/"
done
for run in "$runs"/runs/*/*/n*_s*; do
  where="assets/pretrained/scaling/${run#"$runs"/runs/}"
  if [ -f "$run/networks.pt" ]; then  # a DQN, distill or torchrl recipe's networks (and record)
    mkdir -p "$where"
    cp "$run/networks.pt" "$run/config.json" "$where/"
    for record in distill.json marl.json; do
      [ -f "$run/$record" ] && cp "$run/$record" "$where/"
    done
  elif [ -f "$run/policy.pt" ]; then  # an sb3_ppo recipe's actor, with its learning curve
    mkdir -p "$where"
    cp "$run/policy.pt" "$run/ppo_config.json" "$run/metrics.csv" "$where/"
  fi
done
echo "results: $docs/REPORT.md; networks: assets/pretrained/scaling/"
