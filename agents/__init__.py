"""Team policies: the scripted baseline, rollouts with action noise, and the learners."""

import os

# MKL's conditional numerical reproducibility: without it, MKL picks its batched-matmul code path
# (the greedy actions' torch.bmm) from the CPU, and on an AVX-512 machine a rounding difference
# flipped an argmax that replayed the committed authors' table differently (3 -> 4 at 30 %:
# 0.46908 against 0.47008). COMPATIBLE takes the same path on every x86-64 CPU; a user's own
# MKL_CBWR wins. Read by MKL at its first call, so set before any network runs.
os.environ.setdefault("MKL_CBWR", "COMPATIBLE")
