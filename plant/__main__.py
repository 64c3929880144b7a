"""`python -m ringmpc.plant ...`: the plant node."""

import sys

from ringmpc.plant.node import main

sys.exit(main())
