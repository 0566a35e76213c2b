"""`python -m stsopt ...`: the `stsopt` command (the same as `python -m stsopt.cli`)."""

import sys

from stsopt.cli.main import main

sys.exit(main())
