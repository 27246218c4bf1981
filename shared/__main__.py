"""`python -m slipguard` runs the command line."""

import sys

from slipguard.cli import main

sys.exit(main())
