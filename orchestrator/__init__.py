"""Everything around the pure core, one subpackage per concern (docs/ARCHITECTURE.md):
``cli`` (the command line), ``sim`` (the in-process run), ``swarm`` (the multi-process
swarm), ``viewer`` (Rerun), ``experiments`` (sweep and report)."""
