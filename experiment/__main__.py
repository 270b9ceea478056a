"""`python -m experiment` is the same as the `phri` console script."""

import sys

from experiment.cli import main

sys.exit(main())
