"""The multi-process swarm: node configurations, process supervision, fault injection,
the router node."""
