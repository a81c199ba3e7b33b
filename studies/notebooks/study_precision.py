"""How far the study's 100-episode tables are from 1000-episode ones (docs/results/ablations/eval_1000).

    .venv/bin/python studies/notebooks/study_precision.py

For each variant with a 1000-episode table in eval_1000/<variant>/default, the diagonal,
scaling down and scaling up at 10 % noise [%] of that table and of the study's own
(tables/<variant>/default, 100 episodes per seed and cell), as a markdown table.
"""

from __future__ import annotations

import json
from pathlib import Path

from training.studies.ablate import read_table, triangles

STUDY = Path(__file__).resolve().parents[2] / "docs" / "results" / "ablations"


def cells_of(directory: Path) -> list:
    meta = {k: v for k, v in json.loads((directory / "meta.json").read_text()).items()
            if k not in ("wall_s", "per_run")}
    return read_table(directory, meta)[0]


def main() -> None:
    print("| variant | 100 episodes: diag / down / up at 10 % | 1000 episodes | largest difference |")
    print("|---|---|---|---|")
    for checked in sorted((STUDY / "eval_1000").glob("*/default")):
        name = checked.parent.name
        study = STUDY / "tables" / name / "default"
        if not study.exists():
            continue
        a, b = triangles(cells_of(study), 0.1), triangles(cells_of(checked), 0.1)
        largest = max(abs(x - y) for x, y in zip(a, b))
        print(f"| {name} | " + " / ".join(f"{100 * x:.1f}" for x in a) + " | "
              + " / ".join(f"{100 * x:.1f}" for x in b) + f" | {100 * largest:.1f} |")


if __name__ == "__main__":
    main()
