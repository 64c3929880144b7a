import sys

from ringmpc.orchestrator.cli.entry import main

sys.exit(main())
