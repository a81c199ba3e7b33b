"""Hand-made mutants of the Numba code that mutmut cannot reach (its trampolines do not compile):
the step (sim/kernel.py) and the fused learner update (agents/numba_update.py).

    .venv/bin/python tests/mutation/kernel_mutants.py            # every mutant, a table of the outcomes
    .venv/bin/python tests/mutation/kernel_mutants.py --list     # the mutants only
    .venv/bin/python tests/mutation/kernel_mutants.py --only truncation   # those whose name holds a word

Each mutant is one textual edit of the committed tree (`git archive HEAD`, copied to a temporary
directory, so the checkout is never touched), then the tests that cover that code run with `-x`
against it; a mutant is killed when they fail. The outcomes go to stdout as a Markdown table
(docs/testing.md keeps the last one). A mutant whose text no longer matches is reported as
stale, not skipped silently.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
KERNEL_TESTS = ["tests/test_kernel.py", "tests/test_batched.py", "tests/test_env.py", "tests/test_rewards.py",
                "tests/test_sensors.py", "tests/test_contact.py", "tests/test_authors_scenario.py",
                "tests/test_momentum.py"]
UPDATE_TESTS = ["tests/test_numba_learner.py"]


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


def kernel(name: str, old: str, new: str) -> Mutant:
    return Mutant(name, "sim/kernel.py", old, new, tuple(KERNEL_TESTS))


def update(name: str, old: str, new: str) -> Mutant:
    return Mutant(name, "agents/numba_update.py", old, new, tuple(UPDATE_TESTS))


MUTANTS = (
    Mutant("the pose's second obstacle: the nearest reported again", "sim/kernel.py",
           "if k != taken and gap < nearest:", "if gap < nearest:", ("tests/test_distill.py",)),
    Mutant("the pose's second obstacle left at zero, as in a layout of one", "sim/kernel.py",
           "            if best >= 0:\n", "            if best >= 0 and taken < 0:\n", ("tests/test_distill.py",)),
    kernel("summed effects: the turn of each region counted once, whatever its count",
           "turn += counts[k] * effects[k, 2]", "turn += min(counts[k], 1.0) * effects[k, 2]"),
    kernel("the push rotated to the world with the wrong sign of sin",
           "dx, dy = c * push_x - s * push_y, s * push_x + c * push_y",
           "dx, dy = c * push_x + s * push_y, s * push_x + c * push_y"),
    kernel("the heading not wrapped into [0, 360)",
           "return x + dx, y + dy, wrap360(theta + turn), vx, vy, spin, obstacle, wall",
           "return x + dx, y + dy, theta + turn, vx, vy, spin, obstacle, wall"),
    kernel("the angle wrap's fast range past 720 (fmod's result is no longer one subtraction)",
           "if 360.0 <= angle < 720.0:", "if 360.0 <= angle < 1080.0:"),
    kernel("the angle wrap's first range takes -0.0 as it is (Python's modulo gives +0.0)",
           "if 0.0 < angle < 360.0:", "if 0.0 <= angle < 360.0:"),
    kernel("the threaded step's shares leave the last box of each out",
           "(share + 1) * n_boxes // shares)\n", "(share + 1) * n_boxes // shares - 1)\n"),
    kernel("the threaded step's shares overlap (a box stepped twice)",
           "autoreset, share * n_boxes // shares,", "autoreset, max(share * n_boxes // shares - 1, 0),"),
    kernel("success at the corner's x without |sin| (the box's length ignored when turned)",
           "corner_x = x + geo[HW] * abs(c) + geo[HL] * abs(s)", "corner_x = x + geo[HW] * abs(c)"),
    kernel("success on a contact step too (contact no longer voids it)",
           "success = reached and not (touched and geo[CONTACT_VOIDS] != 0.0)", "success = reached"),
    kernel("an earlier contact forgotten (success checks only this step's)",
           "touched = row[TOUCHED] != 0.0 or contact", "touched = contact"),
    kernel("R_dis with the distances swapped (eq. 6's sign)",
           "r_dis = (row[DISTANCE] - distance) * geo[DIST_COEF]", "r_dis = (distance - row[DISTANCE]) * geo[DIST_COEF]"),
    kernel("R_rot of the goal angle's change with its sign flipped inside the cosine's argument",
           "r_rot = math.cos(math.radians(alpha - row[ANGLE])) - geo[ROT_OFFSET]",
           "r_rot = math.cos(math.radians(alpha + row[ANGLE])) - geo[ROT_OFFSET]"),
    kernel("eq. (10) without the goal reward's weight",
           "r_col * geo[W_COL] + r_goal * geo[W_GOAL]", "r_col * geo[W_COL] + r_goal"),
    kernel("s9 of eq. (5) off by its -1", "out[i] = alpha / 180.0 - 1.0", "out[i] = alpha / 180.0"),
    kernel("the sensor disc's edge inclusive (<= instead of <) for the points sensor",
           "if dx * dx + dy * dy < within:", "if dx * dx + dy * dy <= within:"),
    kernel("octant: the diagonal of the first quadrant put in sector 0",
           "return 0 if v < u else 1", "return 0 if v <= u else 1"),
    kernel("sector bits read from the wrong end of the mask", "out[k] = (mask >> k) & 1",
           "out[k] = (mask >> (N_SECTORS - 1 - k)) & 1"),
    kernel("segment vs rectangle: an entering segment not seen (clip test one-sided)",
           "if max(t_in, 0.0) <= min(t_out, 1.0):", "if t_in <= min(t_out, 1.0):"),
    kernel("a wall not terminating the episode on contact", "contact = obstacle or wall", "contact = obstacle"),
    kernel("truncation one step late", "truncated = not terminated and row[STEPS] >= geo[MAX_STEPS]",
           "truncated = not terminated and row[STEPS] > geo[MAX_STEPS]"),
    kernel("autoreset keeps the step count", "row[STEPS], row[TOUCHED] = 0.0, 0.0", "row[TOUCHED] = 0.0"),
    kernel("viscous momentum: the velocity carried on not decayed",
           "vx, vy, spin = svx * left, svy * left, sspin * left", "vx, vy, spin = svx, svy, sspin"),
    update("eq. (3): a terminal s' keeps its future",
           "targets[b] = reward + gamma * (one - terminal) * targets[b]",
           "targets[b] = reward + gamma * targets[b]"),
    update("eq. (2): the TD error of the advantage not centred",
           "td_error = targets[b] - ((out_t[1 + taken[b], b] - adv_means[b]) + out_t[0, b])",
           "td_error = targets[b] - (out_t[1 + taken[b], b] + out_t[0, b])"),
    update("Adam: the first moment's bias correction dropped", "step_size = np.float32(learning_rate / (1.0 - beta1 ** step))",
           "step_size = np.float32(learning_rate)"),
    update("Adam: the second moment without beta2's decay", "v = exp_avg_sq[g, k] * beta2_f + keep2 * group_grad[k] * group_grad[k]",
           "v = exp_avg_sq[g, k] + keep2 * group_grad[k] * group_grad[k]"),
    update("eq. (4): the first layer's bias gradient halved", "grad[b1 + h] = acc_ih[d, h]",
           "grad[b1 + h] = acc_ih[d, h] * np.float32(0.5)"),
)


def tree_at_head(into: Path) -> None:
    """The committed tree (HEAD) into `into`, docs excluded."""
    with tempfile.TemporaryFile() as archive:
        subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, stdout=archive, check=True)
        archive.seek(0)
        with tarfile.open(fileobj=archive) as tar:
            tar.extractall(into, members=[m for m in tar.getmembers() if not m.name.startswith("docs/")],
                           filter="data")


def run_mutant(mutant: Mutant) -> tuple[str, float]:
    """('killed' | 'survived' | 'stale', seconds)."""
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        tree = Path(work) / "tree"
        tree.mkdir()
        tree_at_head(tree)
        target = tree / mutant.path
        text = target.read_text()
        if text.count(mutant.old) != 1:
            return "stale", time.perf_counter() - started
        target.write_text(text.replace(mutant.old, mutant.new))
        env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "NUMBA_CACHE_DIR": str(Path(work) / "numba")}
        # From the copy's root, so `import sim` finds the mutated copy before the editable install.
        result = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                                 "-m", "not slow", *mutant.tests], cwd=tree, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return ("killed" if result.returncode != 0 else "survived"), time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="print the mutants, run nothing")
    parser.add_argument("--only", default="", help="run only the mutants whose name holds this text")
    args = parser.parse_args()
    print("| mutant | file | outcome | seconds |\n|---|---|---|---|")
    outcomes = []
    for mutant in MUTANTS:
        if args.only not in mutant.name:
            continue
        if args.list:
            print(f"| {mutant.name} | `{mutant.path}` | | |")
            continue
        outcome, seconds = run_mutant(mutant)
        outcomes.append(outcome)
        print(f"| {mutant.name} | `{mutant.path}` | {outcome} | {seconds:.0f} |", flush=True)
    if outcomes:
        print(f"\n{outcomes.count('killed')} of {len(outcomes)} killed, {outcomes.count('survived')} survived, "
              f"{outcomes.count('stale')} stale")
    return 1 if "survived" in outcomes or "stale" in outcomes else 0


if __name__ == "__main__":
    sys.exit(main())
