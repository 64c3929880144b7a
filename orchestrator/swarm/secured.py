"""``ringmpc swarm --secure``: one Zenoh user per node of the run, and where their secrets live.

The router's user dictionary goes to a private temporary folder that is deleted when the run
ends; each child gets its own user and password by environment (messages.security).
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterable

from ringmpc.messages.names import Role
from ringmpc.messages.security import RunCredentials, client_auth


class SecuredRun:
    def __init__(self, satellite_ids: Iterable[int], roles: Iterable[str]):
        self.credentials = RunCredentials(satellite_ids, roles)
        self.dir = tempfile.mkdtemp(prefix="ringmpc-users-")
        self.credentials.write_dictionary(self.dir)

    def env_for(self, user: str) -> dict[str, str]:
        """A child's credentials (nothing for a name that is not one of the run's users)."""
        if user in self.credentials.users:
            return self.credentials.env_for(user)
        return {}

    def own_auth(self) -> dict:
        """The orchestrator's own session: its user's client config entries."""
        return client_auth(self.credentials, Role.ORCHESTRATOR)

    def forget(self) -> None:
        """Delete the user dictionary (again: harmless)."""
        shutil.rmtree(self.dir, ignore_errors=True)
