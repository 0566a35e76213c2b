"""python -m stsopt.cli: the stsopt command."""

import sys

from stsopt.cli.main import main

sys.exit(main())
