"""Train independent dueling DQNs on box pushing; the same as `boxpush train` (see --help)."""

import sys

from training.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
