#!/usr/bin/env bash
# The declared study's tables and report, as committed in docs/results/ablations:
#   bash scripts/study_results.sh [EVAL_EPISODES] [VARIANTS]
# plays every variant's transfer tables (noises 0/10/30/50 %) and the interaction table on the
# networks that scripts/study_runs.sh trained (runs/ablations/runs/<variant>), the committed
# baseline grid and the momentum grids (scripts/momentum_results.sh), with EVAL_EPISODES per seed
# and cell (default 100: the declared 1000 would take hours on two cores, agent_bodies' and
# contact_continue's long episodes most; docs/ablations.md), the cells in WORKERS processes
# (default 2), writes
# docs/results/ablations (ablations.csv, interactions.csv, REPORT.md, figures, tables) and copies
# each trained variant's networks to assets/pretrained/ablations/<variant>/ (with RUNS=1). VARIANTS (comma list)
# plays only those; stored tables are reused, so a killed or partial run resumes. A table stored
# with other settings (e.g. fewer episodes) is refused unless FORCE=1 replays and replaces it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
episodes=${1:-100}
variants=${2:-}
trained="agent_bodies contact_continue obstacle_off_40 obstacle_off_80 angle_sincos walls_not_sensed
truncation_terminal keras_defaults double_dqn parameter_sharing team_pool viscous_off_40"
# The networks every table is played with are the committed ones (assets/pretrained/), so this
# runs on a clean clone; RUNS=1 takes the trained variants from runs/ablations/runs/ instead (after
# scripts/study_runs.sh, before they are copied to assets/).
networks=(--networks baseline=assets/pretrained/kinematic --networks momentum_viscous=assets/pretrained/momentum-viscous
          --networks momentum_coulomb=assets/pretrained/momentum-coulomb)
source=assets/pretrained/ablations
[ -z "${RUNS:-}" ] || source=runs/ablations/runs
for variant in $trained; do
  networks+=(--networks "$variant=$source/$variant")
done
# The committed runs were trained with the torch update (before the fused one was the default).
.venv/bin/boxpush ablate studies/paper_readings.toml --out docs/results/ablations --seeds 0-4 \
  --update-kernel torch --eval-episodes "$episodes" --workers "${WORKERS:-2}" ${FORCE:+--force} "${networks[@]}" ${variants:+--variants "$variants"}
if [ -n "$variants" ] || [ -z "${RUNS:-}" ]; then exit 0; fi
for variant in $trained; do
  for run in "runs/ablations/runs/$variant"/n*_s[0-4]; do
    mkdir -p "assets/pretrained/ablations/$variant/$(basename "$run")"
    cp "$run/networks.pt" "$run/config.json" "assets/pretrained/ablations/$variant/$(basename "$run")/"
  done
done
echo "study: docs/results/ablations/REPORT.md; networks: assets/pretrained/ablations/"
