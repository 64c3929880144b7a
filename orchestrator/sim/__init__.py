"""The in-process simulation: scenarios, the lockstep runner over an in-memory bus,
results and metrics."""
