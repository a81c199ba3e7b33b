#!/usr/bin/env bash
# Mutation testing (mutmut, [tool.mutmut] in pyproject.toml) of sim/, agents/ and training/trainer.py
# against the fast suite, on a copy of the tracked tree so the checkout is never touched:
#   bash scripts/mutation.sh [MAX_CHILDREN [MUTANT_GLOB ...]]   (default 2 children, every mutant:
#   hours on 2 cores; e.g. `bash scripts/mutation.sh 2 'agents.dqn*' 'training.trainer*'` for the learner)
# Leaves the mutmut results in docs/mutation/results.txt (one line per mutant: name: status) and
# prints the score per package. Surviving mutants that are equivalent are listed with the reason in
# tests/mutation_survivors.md.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BOXPUSH_EXTRAS=dev,mutation bash scripts/setup.sh
repo=$(pwd)
work=${BOXPUSH_MUTATION_DIR:-$(mktemp -d)}
mkdir -p "$work"
# The committed tree (HEAD), so work in progress in the checkout cannot change the baseline.
git archive HEAD | tar xf - -C "$work"
cd "$work"
export SDL_VIDEODRIVER=dummy
children=${1:-2}
shift || true
"$repo/.venv/bin/mutmut" run --max-children "$children" "$@" || true
mkdir -p "$repo/docs/mutation"; "$repo/.venv/bin/mutmut" results --all true > "$repo/docs/mutation/results.txt" 2>&1 || true
"$repo/.venv/bin/python" "$repo/scripts/mutation_score.py" "$repo/docs/mutation/results.txt"
