#!/usr/bin/env bash
# Set up .venv, then run the tests headless; extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER=dummy
exec .venv/bin/python -m pytest "$@"
