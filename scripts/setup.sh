#!/usr/bin/env bash
# Create or reuse .venv at the repo root and install boxpush into it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
if [[ ! -x .venv/bin/python ]]; then
  python3 -m venv .venv
fi
# The CPU wheel of torch 2.13.0 first: an unpinned torch would pull a CUDA build of several GB.
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
  .venv/bin/pip install --quiet "torch==2.13.0"
fi
# BOXPUSH_EXTRAS sets the optional extras (default dev,numba: numba compiles the batched env step,
# sim/numba_step.py, with the same bits as without it), e.g. "dev,numba,ray" (CI tests the Ray path too).
.venv/bin/pip install --quiet -e ".[${BOXPUSH_EXTRAS:-dev,numba}]"
