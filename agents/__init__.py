"""Spacecraft-side control: the pure MPC core (model, QP, controllers) and, later, its node.

Core modules (`params`, `model`, `qp`, `neighbors`, `controllers`, `central`) do no I/O,
read no clock and import no transport; `tests/test_purity.py` enforces it.
"""
