"""`python -m tests.forked_probe MODE [ARG]`: a node stand-in for tests/test_launcher.py.

Prints what a forked node sees (argv, environment, process group, stdin, whether numpy was
already imported, what the server did for every node: orchestrator/swarm/warm.py), then:
``exit N`` exits with status N, ``wait`` sleeps until a signal."""

import os
import sys
import time

print("argv", sys.argv[1:])
print("probe-env", os.environ.get("PROBE", "<unset>"))
print("own-session", os.getsid(0) == os.getpid())
print("stdin", os.path.realpath(f"/proc/self/fd/{sys.stdin.fileno()}"))
blas = sys.modules.get("ringmpc.messages.blas")
print("warm-blas", blas is not None and blas.keep_one_blas_thread.cache_info().currsize == 1)
agent_node = sys.modules.get("ringmpc.agents.node")
print("warm-parser", agent_node is not None and agent_node.parser.cache_info().currsize == 1)
typed = sys.modules.get("ringmpc.messages.typed")
print("warm-types", typed is not None and typed.field_types.cache_info().currsize)
print("preloaded-numpy", "numpy" in sys.modules, flush=True)
print("to-stderr", file=sys.stderr, flush=True)
if sys.argv[1] == "exit":
    sys.exit(int(sys.argv[2]))
while True:
    time.sleep(0.05)
