#!/usr/bin/env bash
# Rebuild a committed result's tables from its committed networks (assets/pretrained/) on a clean
# clone, into a scratch directory, and compare them byte for byte with the committed files:
#   bash scripts/regenerate.sh NAME [OUT]
# NAME is a result (docs/results/R) or one of its tables, as its manifest docs/results/R/result.toml
# names them (`bash scripts/regenerate.sh list` prints every one with its command and time); OUT
# (default runs/regenerate/NAME) receives the rebuilt files, the committed ones are never written.
# Exit status 0 when every committed file is rebuilt identical, 1 when one differs (each is named).
# Training curves are not rebuilt: they need the runs' metrics.csv, which assets/ does not keep.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
name=${1:?"NAME: a result or a table; bash scripts/regenerate.sh list names them"}
bash scripts/setup.sh
if [ "$name" = list ]; then
  exec .venv/bin/boxpush regenerate --list
fi
exec .venv/bin/boxpush regenerate "$name" ${2:+--out "$2"}
