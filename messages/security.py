"""`--secure` swarm mode: per-run user/password credentials and the router's access control.

Every node of a run gets its own Zenoh user (``plant``, ``agent-<sat>``, ``central``,
``viewer``, ``orchestrator``) with a fresh random password, and so does ``operator``, the one
user that may inject faults into the running swarm (`ringmpc inject`). The router authenticates each
client against a ``user:password`` dictionary file (mode 0600, in a private directory) and
filters every message by who sent it and who would receive it: default deny, then one
policy per user allowing exactly what that node does (agents/node.py, plant/node.py,
agents/central_node.py, orchestrator/viewer/node.py, orchestrator/swarm/supervisor.py).

Credentials reach a child process through its environment (``env_for``), never on a
command line, in a result or in a log; :func:`messages.transport.client_config` picks them
up. Never print a client's ``zenoh.Config`` (its str() holds the password) and never run a
secure node with Zenoh's debug logging on (it logs the whole config).

Facts this module is built on (eclipse-zenoh 1.10.2, measured in tests/test_secure_links.py):

- A rule allows a message when one of its key expressions *includes* the message's key
  expression: a subscriber declared on ``sat/*/sense`` is not allowed by a rule on
  ``sat/3/sense``; the router drops the declaration silently (no error at the client).
- The router filters each client both ways: ``ingress`` is what the client sends (puts,
  declarations, queries, replies), ``egress`` what the router forwards to it (samples for
  its subscribers, other nodes' tokens, queries for its queryable, replies). A subscriber
  needs ``declare_subscriber`` ingress *and* ``put`` egress; the egress rules alone keep
  another satellite's sensing from an agent even if its declarations were allowed widely.
  A publisher needs only ``put`` ingress (no declaration is forwarded to it).
- Liveliness: declaring a token is ``liveliness_token`` ingress; a watcher (history
  included) needs ``declare_liveliness_subscriber`` ingress and receives tokens, and their
  loss, as ``liveliness_token`` egress. A forged token (agent-3 declaring alive/agent/5)
  never reaches anyone.
- A denied query gets no reply and returns at once, not after its timeout.
- Within one session Zenoh delivers a put to the session's own matching subscribers
  without the router: the ACL cannot (and need not) stop a node hearing itself.
- A wrong password, an unknown user or none at all: ``zenoh.open`` raises ``zenoh.ZError``
  ("Unable to connect to any of [...]. Timeout!") only after the client's whole
  ``connect/timeout_ms`` (it keeps retrying); the router logs "Invalid password" at debug.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterable
from pathlib import Path

import zenoh

from ringmpc.messages import keys
from ringmpc.messages.names import Role
from ringmpc.messages.transport import ENV_PASSWORD, ENV_USER, router_config

DICTIONARY_FILE = "zenoh-users.txt"

PLANT, AGENT, CENTRAL, VIEWER, ORCHESTRATOR, OPERATOR = Role  # AGENT: one per sat, agent_user
ROLES = tuple(Role)


def agent_user(sat: int) -> str:
    return f"{AGENT}-{int(sat)}"


def _check_roles(roles: Iterable[str]) -> set[str]:
    roles = set(roles)
    unknown = roles - set(ROLES)
    if unknown:
        raise ValueError(f"unknown roles {sorted(unknown)}; known: {ROLES}")
    return roles


class RunCredentials:
    """One random password per node of one run: ``plant``, ``agent-<sat>`` for each of
    ``satellite_ids``, ``central``, ``viewer``, ``orchestrator`` (those of ``roles``).
    Nothing here prints a password: repr() and str() name the users only."""

    def __init__(self, satellite_ids: Iterable[int], roles: Iterable[str] = ROLES):
        roles = _check_roles(roles)
        self.satellite_ids = tuple(sorted({int(s) for s in satellite_ids}))
        users = [agent_user(s) for s in self.satellite_ids] if AGENT in roles else []
        users += [role for role in (CENTRAL, VIEWER, ORCHESTRATOR, OPERATOR) if role in roles]
        if PLANT in roles:
            users.insert(0, PLANT)
        self._passwords = {user: secrets.token_urlsafe(24) for user in users}  # 192 bits

    @property
    def users(self) -> tuple[str, ...]:
        return tuple(self._passwords)

    def password(self, user: str) -> str:
        try:
            return self._passwords[user]
        except KeyError:
            raise KeyError(f"no such user in this run: {user!r}") from None

    def env_for(self, user: str) -> dict[str, str]:
        """The environment variables that authenticate a child process as ``user``."""
        return {ENV_USER: user, ENV_PASSWORD: self.password(user)}

    def write_dictionary(self, directory: str | os.PathLike) -> Path:
        """The router's ``user:password`` file in ``directory`` (created 0700 if missing),
        written with mode 0600 from the start (never readable by others, not even briefly)."""
        directory = Path(directory)
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        path = directory / DICTIONARY_FILE
        text = "".join(f"{user}:{pwd}\n" for user, pwd in self._passwords.items())
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
        with os.fdopen(fd, "w") as fh:
            os.fchmod(fh.fileno(), 0o600)  # an existing file keeps its mode through O_CREAT
            fh.write(text)
        return path

    def __repr__(self) -> str:
        return f"RunCredentials(users={list(self._passwords)!r})"

    __str__ = __repr__


# Access control -------------------------------------------------------------------------


class _Policy:
    """What one user may send (ingress at the router) and receive (egress)."""

    def __init__(self, user: str):
        self.user = user
        self.rules: list[dict] = []

    def allow(self, flow: str, messages: Iterable[str], key_exprs: Iterable[str]) -> _Policy:
        self.rules.append(
            {
                "id": f"{self.user}/{len(self.rules)}",
                "permission": "allow",
                "flows": [flow],
                "messages": list(messages),
                "key_exprs": list(key_exprs),
            }
        )
        return self

    def puts(self, *key_exprs: str) -> _Policy:
        return self.allow("ingress", ["put"], key_exprs)

    def subscribes(self, *key_exprs: str) -> _Policy:
        """Declares a subscriber on exactly these keys and receives their samples."""
        self.allow("ingress", ["declare_subscriber"], key_exprs)
        return self.allow("egress", ["put"], key_exprs)

    def watches(self, *key_exprs: str) -> _Policy:
        """A liveliness subscriber (history included) on these keys, and their tokens."""
        self.allow("ingress", ["declare_liveliness_subscriber"], key_exprs)
        return self.allow("egress", ["liveliness_token"], key_exprs)

    def token(self, key: str) -> _Policy:
        """The node's liveliness tokens: ``key`` (keys.alive) / any incarnation."""
        return self.allow("ingress", ["liveliness_token"], [f"{key}/*"])


def _lifecycle(p: _Policy, run: str) -> _Policy:
    """messages.transport.Lifecycle: the plant's "stop" and its liveliness token."""
    return p.subscribes(keys.control(run)).watches(keys.alive_all(run, PLANT))


def _policies(run: str, satellite_ids: Iterable[int], roles: Iterable[str]) -> list[_Policy]:
    roles = _check_roles(roles)
    out = []
    if PLANT in roles:
        p = _Policy(PLANT)
        p.puts(keys.truth(run), keys.sense_all(run), keys.control(run), keys.stats(run, PLANT, 0))
        p.subscribes(keys.command_all(run))
        p.watches(*(keys.alive_all(run, role) for role in (AGENT, CENTRAL, VIEWER)))
        p.token(keys.alive(run, PLANT, 0))
        # The claim queryable is declared (plant/node.py always does with agents), but no
        # user may query it: an agent's credentials bind it to one satellite already.
        p.allow("ingress", ["declare_queryable"], [keys.claim(run)])
        # the injections' queryable: queries from the operator in, the replies out
        p.allow("ingress", ["declare_queryable", "reply"], [keys.inject(run)])
        p.allow("egress", ["query"], [keys.inject(run)])
        out.append(p)
    if AGENT in roles:
        for sat in sorted({int(s) for s in satellite_ids}):
            p = _Policy(agent_user(sat))
            plans = keys.plans_from(run, sat)  # its plans, whichever neighbors they name
            rounds = keys.coop_rounds_from(run, sat)  # dmpc-coop's rounds, likewise
            values = keys.plugin_rounds_from(run, sat)  # a plugin's rounds, likewise
            p.puts(keys.command(run, sat), plans, rounds, values, keys.stats(run, AGENT, sat))
            p.subscribes(
                keys.sense(run, sat), keys.plans_to(run, sat), keys.coop_rounds_to(run, sat),
                keys.plugin_rounds_to(run, sat),
            )  # fmt: skip
            _lifecycle(p, run).watches(keys.alive_all(run, AGENT))
            p.token(keys.alive(run, AGENT, sat))
            out.append(p)
    if CENTRAL in roles:
        p = _Policy(CENTRAL)
        p.puts(keys.command_all(run), keys.stats(run, CENTRAL, 0))
        p.subscribes(keys.sense_all(run), keys.truth(run))
        _lifecycle(p, run).token(keys.alive(run, CENTRAL, 0))
        out.append(p)
    if VIEWER in roles:
        p = _Policy(VIEWER)
        p.puts(keys.stats(run, VIEWER, 0))
        p.subscribes(keys.truth(run), keys.plans_every(run))  # the truth says what was applied
        _lifecycle(p, run).token(keys.alive(run, VIEWER, 0))
        out.append(p)
    if ORCHESTRATOR in roles:
        p = _Policy(ORCHESTRATOR)
        p.puts(keys.control(run))
        p.subscribes(keys.truth(run), keys.stats_all(run), keys.control(run))  # injections
        out.append(p)
    if OPERATOR in roles:
        p = _Policy(OPERATOR)  # asks the plant to inject a fault, and hears its answer
        p.allow("ingress", ["query"], [keys.inject(run)])
        p.allow("egress", ["reply"], [keys.inject(run)])
        out.append(p)
    return out


def acl_config(run: str, satellite_ids: Iterable[int], roles: Iterable[str] = ROLES) -> dict:
    """The router's ``access_control`` section for one run: default deny, one subject per
    user of ``roles`` (``agent`` means ``agent-<i>`` for every i in ``satellite_ids``)."""
    keys.check_run(run)
    rules, subjects, policies = [], [], []
    for p in _policies(run, satellite_ids, roles):
        rules += p.rules
        subjects.append({"id": p.user, "usernames": [p.user]})
        policies.append({"id": p.user, "rules": [r["id"] for r in p.rules], "subjects": [p.user]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def secure_router_config(
    listen: str,
    credentials: RunCredentials,
    dict_dir: str | os.PathLike,
    run: str,
    sat_ids: Iterable[int],
    roles: Iterable[str] = ROLES,
) -> zenoh.Config:
    """A router that admits only ``credentials``' users and enforces :func:`acl_config`.
    Writes the dictionary file into ``dict_dir`` (keep it private; delete it after the run)."""
    dictionary = credentials.write_dictionary(dict_dir)
    extra = {
        "transport/auth/usrpwd/dictionary_file": str(dictionary),
        "access_control": acl_config(run, sat_ids, roles),
    }
    return router_config(listen, extra)


def router_auth(dict_dir: str | os.PathLike) -> dict:
    """The router config entry that points at a dictionary already written to ``dict_dir``."""
    return {"transport/auth/usrpwd/dictionary_file": str(Path(dict_dir) / DICTIONARY_FILE)}


def client_auth(credentials: RunCredentials, user: str) -> dict:
    """Client config entries for one user (for the orchestrator's own session)."""
    return {
        "transport/auth/usrpwd/user": user,
        "transport/auth/usrpwd/password": credentials.password(user),
    }
