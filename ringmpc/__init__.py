"""ringmpc: decentralized MPC for re-spacing a satellite ring (the seed paper: Pippia et al.).

One import namespace: ``ringmpc.agents`` (the spacecraft side), ``ringmpc.plant`` (the
physics), ``ringmpc.messages`` (the wire and the vocabulary), ``ringmpc.orchestrator`` (the
scenario, runs, swarms, studies, the command line). The repository keeps them as top-level
folders; pyproject.toml maps them under this package (setuptools' package-dir).
"""

__version__ = "0.1.0"

__all__ = ["Result", "ScenarioError", "load", "run", "swarm", "sweep"]


def __getattr__(name: str):
    """The Python API (ringmpc/api.py), loaded on first use: a node process that imports
    ``ringmpc.agents`` does not pay for it."""
    if name in __all__:
        from ringmpc import api

        return getattr(api, name)
    raise AttributeError(f"module 'ringmpc' has no attribute {name!r}")
