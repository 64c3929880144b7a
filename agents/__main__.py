"""`python -m ringmpc.agents --sat ID ...` runs one spacecraft, `--sats I,J,...` several in this one
process (agents/host_node.py), `--central` the CentMPC ground station."""

import sys

if "--central" in sys.argv[1:]:
    from ringmpc.agents.central_node import main
elif any(a == "--sats" or a.startswith("--sats=") for a in sys.argv[1:]):
    from ringmpc.agents.host_node import main
else:
    from ringmpc.agents.node import main

sys.exit(main())
