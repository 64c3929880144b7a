"""`python -m ringmpc ...`: the `ringmpc` command."""

import sys

from ringmpc.orchestrator.cli.entry import main

sys.exit(main())
