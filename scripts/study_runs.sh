#!/usr/bin/env bash
# The training runs of the declared study (studies/paper_readings.toml), as committed:
#   [WORKERS=N] bash scripts/study_runs.sh [SEEDS] [VARIANT ...]
# trains each train variant's grid (team sizes 3-6 x SEEDS, default 0-4, 5000 episodes) with its
# settings as `boxpush sweep` flags into runs/ablations/runs/<variant>, the directory that
# `boxpush ablate studies/paper_readings.toml --out runs/ablations` trains into, so the study then
# finds them finished and only plays its tables. baseline and momentum_viscous reuse the committed
# grids (--networks), momentum_coulomb the momentum experiment's grid (scripts/momentum_results.sh).
# A killed run resumes: finished runs are skipped, started ones continue exactly. WORKERS
# (default 2) worker processes per sweep; on two cores, two of these scripts with WORKERS=1 on
# disjoint variants finish sooner than one with 2 (a stack's lockstep costs little more for twice
# the runs: docs/performance.md). The committed runs were trained with the torch update, so the
# sweeps pass --update-kernel torch to give them again bit for bit.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
seeds=${1:-0-4}
shift || true
declare -A flags=(
  [contact_continue]="--scenario contact_continue --episodes 1000"  # the study file says why 1000
  [obstacle_off_40]="--scenario obstacle_off_40"
  [angle_sincos]="--scenario angle_sincos"
  [walls_not_sensed]="--scenario walls_not_sensed"
  [agent_bodies]="--scenario agent_bodies"
  [truncation_terminal]="--learner truncation_terminal"
  [double_dqn]="--learner double_dqn"
  [keras_defaults]="--learner keras_defaults"
  [parameter_sharing]="--learner parameter_sharing"
  [obstacle_off_80]="--scenario obstacle_off_80"
  [team_pool]="--learner team_pool"
  [viscous_off_40]="--scenario viscous_off_40"  # added after results: a combination
)
order="contact_continue obstacle_off_40 angle_sincos walls_not_sensed agent_bodies truncation_terminal double_dqn keras_defaults parameter_sharing obstacle_off_80 team_pool viscous_off_40"
# Team sizes:episodes of a variant whose runs need longer to anneal epsilon (the study's rule);
# the others train 3-6 agents for 5000 episodes.
declare -A grids=(
  [viscous_off_40]="3-5:5000 6:6000"  # at 5000, a 6-agent seed ended at epsilon 0.023
)
for variant in ${@:-$order}; do
  for cell in ${grids[$variant]:-3-6:5000}; do
    IFS=: read -r sizes episodes <<< "$cell"
    # shellcheck disable=SC2086  # the flags are words
    .venv/bin/boxpush sweep --agents "$sizes" --seeds "$seeds" --episodes "$episodes" \
      --workers "${WORKERS:-2}" --out "runs/ablations/runs/$variant" --no-progress --update-kernel torch \
      ${flags[$variant]}
  done
done
