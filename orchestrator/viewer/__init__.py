"""Rerun views: the ring logger, the viewer as an observer (targets, guard, report),
the viewer node."""
