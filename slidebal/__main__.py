"""python -m slidebal: the command line."""

import sys

from slidebal.cli import main

sys.exit(main())
