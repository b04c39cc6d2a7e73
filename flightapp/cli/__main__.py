"""`python -m flightapp.cli ...`: the same as the `flightapp` command."""

import sys

from flightapp.cli import main

sys.exit(main())
