"""Everything around the pure core, one subpackage per concern (docs/ARCHITECTURE.md), each
layer importing only those below it: ``cli`` (the command line) > ``experiments`` (sweeps,
studies, reports) > ``swarm`` (the multi-process swarm) > ``viewer`` (Rerun) > ``sim`` (the
in-process run) > ``scenario`` (the schema, its checks and the build of what a run needs)."""
