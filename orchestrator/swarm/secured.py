"""``ringmpc swarm --secure``: one Zenoh user per node of the run, and where their secrets live.

The router's user dictionary goes to a private temporary folder that is deleted when the run
ends; each child gets its own user and password by environment (messages.security).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable

from ringmpc.messages.names import Role
from ringmpc.messages.security import RunCredentials, client_auth

OPERATOR_ENV = "operator.env"  # `ringmpc inject --credentials`: the operator's user, 0600


class SecuredRun:
    def __init__(self, satellite_ids: Iterable[int], roles: Iterable[str]):
        self.credentials = RunCredentials(satellite_ids, roles)
        self.dir = tempfile.mkdtemp(prefix="ringmpc-users-")
        self.credentials.write_dictionary(self.dir)
        self.operator_env = os.path.join(self.dir, OPERATOR_ENV)
        env = self.credentials.env_for(Role.OPERATOR)
        fd = os.open(self.operator_env, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write("".join(f"{k}={v}\n" for k, v in env.items()))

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
