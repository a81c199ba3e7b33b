#!/usr/bin/env bash
# Mutation testing (mutmut, [tool.mutmut] in pyproject.toml) of sim/, agents/ and training/trainer.py
# against the fast suite, on a copy of the tracked tree so the checkout is never touched:
#   bash scripts/mutation.sh [MAX_CHILDREN [MUTANT_GLOB ...]]   (default 2 children, every mutant:
#   hours on 2 cores; e.g. `bash scripts/mutation.sh 2 'agents.dqn*' 'training.trainer*'` for the learner)
# Writes docs/mutation/scores.md (killed / checked per module, then the survivors by name; the
# status of every mutant stays in WORK/results.txt). Each survivor is explained, or killed by a
# later test, in docs/mutation/survivors.md.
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
"$repo/.venv/bin/mutmut" results --all true > "$work/results.txt" 2>&1 || true
mkdir -p "$repo/docs/mutation"
"$repo/.venv/bin/python" "$repo/tests/mutation/mutation_score.py" "$work/results.txt" > "$repo/docs/mutation/scores.md"
cat "$repo/docs/mutation/scores.md"
