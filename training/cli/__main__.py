"""`python -m training.cli ...`: the `boxpush` command line, as the installed script runs it."""

import sys

from training.cli import main

sys.exit(main())
