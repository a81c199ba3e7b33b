#!/usr/bin/env bash
# Create or reuse .venv at the repo root and install boxpush into it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
if [[ ! -x .venv/bin/python ]]; then
  python3 -m venv .venv
fi
# Two set-ups at once (two scripts started together) would race in pip: the second waits.
if command -v flock >/dev/null; then
  exec 9>.venv/.setup.lock
  flock 9
fi
# The CPU wheel of torch 2.13.0 first: an unpinned torch would pull a CUDA build of several GB.
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
  .venv/bin/pip install --quiet "torch==2.13.0"
fi
# BOXPUSH_EXTRAS sets the optional extras (default dev), e.g. "dev,ray" (CI tests the Ray path too).
# numba is a dependency; its extra is kept empty, so a list that still names it installs the same.
.venv/bin/pip install --quiet -e ".[${BOXPUSH_EXTRAS:-dev}]"
