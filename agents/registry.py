"""The controllers that can fly, by name: every ControllerSpec registered under the
entry-point group ``ringmpc.controllers`` (pyproject.toml registers the four built-ins there,
a plugin package its own). An adapter: it reads the installed packages' metadata, once per
process; the core is given what it finds.

A built-in's spec is found without reading the metadata (importlib.metadata costs the launch
path some 80 ms; tests/test_controllers.py checks that the registered built-ins are these)."""

from __future__ import annotations

import functools

from ringmpc.agents import builtin
from ringmpc.agents.api import ControllerSpec

GROUP = "ringmpc.controllers"


class RegistryError(ValueError):
    """A bad registration or an unknown name; ``str()`` is one line for the user."""


@functools.cache
def controllers() -> dict[str, ControllerSpec]:
    """name -> spec of every installed controller, the built-ins first."""
    from importlib.metadata import entry_points

    found: dict[str, ControllerSpec] = {}
    for ep in entry_points(group=GROUP):
        try:
            spec = ep.load()
        except Exception as exc:  # a broken plugin is named, not a traceback
            raise RegistryError(f"{GROUP}: {ep.name} = {ep.value} fails to load: {exc}") from None
        if not isinstance(spec, ControllerSpec) or spec.name != ep.name:
            raise RegistryError(
                f"{GROUP}: {ep.name} = {ep.value} is not a ControllerSpec named {ep.name!r}"
            )
        found[ep.name] = spec
    return dict(sorted(found.items(), key=lambda item: (not item[1].builtin, item[0])))


BUILTINS = {
    s.name: s for s in (builtin.CENTMPC, builtin.FD_MPC, builtin.DMPC_IS, builtin.DMPC_COOP)
}


def controller_spec(name: str) -> ControllerSpec:
    """The spec of the controller ``name``; RegistryError naming the installed ones."""
    if name in BUILTINS:
        return BUILTINS[name]
    try:
        return controllers()[name]
    except KeyError:
        raise RegistryError(
            f"no controller named {name!r} (installed: {', '.join(controllers())})"
        ) from None
