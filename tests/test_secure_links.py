"""`--secure` links: real sessions over 127.0.0.1 against a router with usrpwd auth and the
run's access control (messages/security.py). Every check has a positive control (the
allowed message does arrive), so a denial that is really a routing delay cannot pass."""

from __future__ import annotations

import os
import socket
import stat
import threading
import time
from contextlib import contextmanager

import pytest
import zenoh

from ringmpc.messages import keys
from ringmpc.messages.security import (
    ENV_PASSWORD,
    ENV_USER,
    RunCredentials,
    acl_config,
    agent_user,
    secure_router_config,
)
from ringmpc.messages.transport import client_config, free_loopback_port, router_config

RUN = "sec-test"


def token(role: str, node: int) -> str:
    """A process's liveliness token of a node (keys.alive plus an incarnation)."""
    return f"{keys.alive(RUN, role, node)}/i1"


SATS = (3, 5)
FAIL_FAST = {"connect/timeout_ms": 500}  # a refused client fails after its whole timeout
SETTLE_S = 0.3  # after the allowed message arrived, how long a denied one gets to show up


class Recorder:
    """A subscriber callback keeping (key, payload) of every sample, thread-safe."""

    def __init__(self):
        self.lock = threading.Lock()
        self.samples: list[tuple[str, bytes]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))

    def got(self) -> set[tuple[str, bytes]]:
        with self.lock:
            return set(self.samples)


class Tokens:
    """A liveliness callback: the keys whose tokens are currently seen alive."""

    def __init__(self):
        self.lock = threading.Lock()
        self.alive: set[str] = set()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            key = str(sample.key_expr)
            (self.alive.add if sample.kind == zenoh.SampleKind.PUT else self.alive.discard)(key)

    def seen(self) -> set[str]:
        with self.lock:
            return set(self.alive)


def until(cond, action=None, timeout_s: float = 3.0) -> bool:
    """Repeat ``action`` (e.g. the puts) until ``cond()`` holds; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if action is not None:
            action()
        if cond():
            return True
        time.sleep(0.05)
    return cond()


class Net:
    """The clients of one secure router: each connects as one of the run's users."""

    def __init__(self, endpoint: str, creds: RunCredentials):
        self.endpoint, self.creds = endpoint, creds
        self.sessions: list[zenoh.Session] = []
        self.keep: list = []  # declared entities, undeclared before the sessions close

    def connect(self, user: str) -> zenoh.Session:
        auth = {
            "transport/auth/usrpwd/user": user,
            "transport/auth/usrpwd/password": self.creds.password(user),
        }
        session = zenoh.open(client_config(self.endpoint, {"connect/timeout_ms": 5000} | auth))
        self.sessions.append(session)
        return session

    def subscribe(self, session: zenoh.Session, key: str) -> Recorder:
        rec = Recorder()
        self.keep.append(session.declare_subscriber(key, rec))
        return rec


def port_of(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


def port_is_free(port: int) -> bool:
    """No listener left on ``port`` (refused clients' connections may linger in TIME_WAIT:
    SO_REUSEADDR lets those be, as a router's own listener would)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
        except OSError:
            return False
    return True


@contextmanager
def secure_router(private, acl: dict | None = None):
    """A router of the run ``RUN`` (satellites ``SATS``); ``acl`` replaces its ACL. On exit
    every session is closed and the port is free again."""
    creds = RunCredentials(SATS)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    if acl is None:
        cfg = secure_router_config(endpoint, creds, private, RUN, SATS)
    else:
        dictionary = creds.write_dictionary(private)
        extra = {"transport/auth/usrpwd/dictionary_file": str(dictionary), "access_control": acl}
        cfg = router_config(endpoint, extra)
    with zenoh.open(cfg):
        assert not port_is_free(port_of(endpoint))
        yield endpoint, creds
    assert until(lambda: port_is_free(port_of(endpoint)), timeout_s=2.0), "router port left open"


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    """One router for the module (opening one takes ~0.5 s); each test its own sessions."""
    with secure_router(tmp_path_factory.mktemp("private")) as (endpoint, creds):
        yield endpoint, creds


@contextmanager
def sessions_of(endpoint: str, creds: RunCredentials):
    net = Net(endpoint, creds)
    try:
        yield net
    finally:
        try:
            for entity in reversed(net.keep):
                entity.undeclare()
        finally:
            for session in reversed(net.sessions):
                session.close()


@pytest.fixture
def net(router):
    with sessions_of(*router) as net:
        yield net


# Authentication -----------------------------------------------------------------------------


def test_wrong_password_unknown_user_or_none_cannot_connect(net, monkeypatch):
    monkeypatch.delenv(ENV_USER, raising=False)
    monkeypatch.delenv(ENV_PASSWORD, raising=False)
    user = agent_user(3)
    refused = [
        {"transport/auth/usrpwd/user": user, "transport/auth/usrpwd/password": "wrong"},
        {"transport/auth/usrpwd/user": "mallory", "transport/auth/usrpwd/password": "wrong"},
        {  # another node's password
            "transport/auth/usrpwd/user": user,
            "transport/auth/usrpwd/password": net.creds.password(agent_user(5)),
        },
        {},  # no credentials at all
    ]
    for extra in refused:
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(client_config(net.endpoint, FAIL_FAST | extra)).close()
    net.connect(user)  # the right password does connect

    # client_config takes the credentials from the environment; explicit keys win.
    for name, value in net.creds.env_for(user).items():
        monkeypatch.setenv(name, value)
    with zenoh.open(client_config(net.endpoint, {"connect/timeout_ms": 5000})):
        pass
    wrong = FAIL_FAST | {"transport/auth/usrpwd/password": "wrong"}
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(client_config(net.endpoint, wrong)).close()


# Access control -----------------------------------------------------------------------------


def test_an_agent_cannot_command_another_satellite(net):
    plant, a3, a5 = net.connect("plant"), net.connect(agent_user(3)), net.connect(agent_user(5))
    viewer = net.connect("viewer")
    at_plant = net.subscribe(plant, keys.command_all(RUN))
    at_viewer = net.subscribe(viewer, keys.command_all(RUN))
    cmd3, cmd5 = keys.command(RUN, 3), keys.command(RUN, 5)
    forged, real, own = (cmd5, b"forged by agent-3"), (cmd5, b"agent-5"), (cmd3, b"agent-3")

    def puts():
        a3.put(*forged)  # first, so it would arrive before the real ones
        a5.put(*real)
        a3.put(*own)

    assert until(lambda: {real, own} <= at_plant.got(), puts)
    time.sleep(SETTLE_S)
    assert forged not in at_plant.got()
    assert not at_viewer.got(), "the viewer hears no commands (the truth says what was applied)"


def test_an_agent_receives_only_its_own_sensing(net):
    plant, a3, central = net.connect("plant"), net.connect(agent_user(3)), net.connect("central")
    own = net.subscribe(a3, keys.sense(RUN, 3))  # what agents/node.py declares
    wide = net.subscribe(a3, keys.sense_all(RUN))  # and a curious wildcard
    control = net.subscribe(central, keys.sense_all(RUN))
    s3, s5 = (keys.sense(RUN, 3), b"plant: 3"), (keys.sense(RUN, 5), b"plant: 5")

    def puts():
        plant.put(*s5)
        plant.put(*s3)

    assert until(lambda: {s3, s5} <= control.got() and s3 in own.got() & wide.got(), puts)
    time.sleep(SETTLE_S)
    assert {key for key, _ in wide.got() | own.got()} == {keys.sense(RUN, 3)}


def test_egress_rules_alone_keep_other_sensing_from_an_agent(tmp_path):
    """Even if agent-3 could declare anything, the router never forwards it another
    satellite's sensing, the truth, or the central node's token: the egress rules hold."""
    acl = acl_config(RUN, SATS)
    wide = {"id": "wide declarations", "permission": "allow", "flows": ["ingress"]}
    wide |= {"messages": ["declare_subscriber", "declare_liveliness_subscriber"]}
    acl["rules"].append(wide | {"key_exprs": ["**"]})
    acl["policies"].append({"id": "wide", "rules": [wide["id"]], "subjects": [agent_user(3)]})
    with secure_router(tmp_path / "private", acl) as router, sessions_of(*router) as net:
        plant, a3, central = (
            net.connect("plant"),
            net.connect(agent_user(3)),
            net.connect("central"),
        )
        everything = net.subscribe(a3, "**")
        tokens = Tokens()
        net.keep.append(a3.liveliness().declare_subscriber("**", tokens, history=True))
        net.keep.append(central.liveliness().declare_token(token("central", 0)))
        net.keep.append(plant.liveliness().declare_token(token("plant", 0)))
        s3 = (keys.sense(RUN, 3), b"plant: 3")

        def puts():
            plant.put(keys.sense(RUN, 5), b"plant: 5")
            plant.put(keys.truth(RUN), b"plant: truth")
            plant.put(*s3)

        plant_token = token("plant", 0)
        assert until(lambda: s3 in everything.got() and plant_token in tokens.seen(), puts)
        time.sleep(SETTLE_S)
        assert {key for key, _ in everything.got()} == {keys.sense(RUN, 3)}
        assert tokens.seen() == {plant_token}


def test_an_agent_cannot_put_sensing_truth_or_others_plans(net):
    plant, a3 = net.connect("plant"), net.connect(agent_user(3))
    a5, central, viewer = net.connect(agent_user(5)), net.connect("central"), net.connect("viewer")
    listeners = [
        at_a5 := net.subscribe(a5, keys.sense(RUN, 5)),
        inbox5 := net.subscribe(a5, keys.plans_to(RUN, 5)),
        at_central := net.subscribe(central, keys.sense_all(RUN)),
        truth_central := net.subscribe(central, keys.truth(RUN)),
        truth_viewer := net.subscribe(viewer, keys.truth(RUN)),
        plans_viewer := net.subscribe(viewer, keys.plans_every(RUN)),
    ]
    forged = [
        keys.sense(RUN, 5),
        keys.sense(RUN, 3),  # not even its own sensing
        keys.truth(RUN),
        keys.plan(RUN, 4, [5]),  # a plan in agent-4's name
        keys.plan(RUN, 4, [3, 5]),
    ]
    sense5, truth = (keys.sense(RUN, 5), b"plant"), (keys.truth(RUN), b"plant")
    plan = (keys.plan(RUN, 3, [2, 5]), b"agent-3")  # its own plan to neighbors: allowed

    def puts():
        for key in forged:
            a3.put(key, b"forged")
        plant.put(*sense5)
        plant.put(*truth)
        a3.put(*plan)

    def arrived():
        return (
            sense5 in at_a5.got() & at_central.got()
            and truth in truth_central.got() & truth_viewer.got()
            and plan in inbox5.got() & plans_viewer.got()
        )

    assert until(arrived, puts)
    time.sleep(SETTLE_S)
    received = set().union(*(r.got() for r in listeners))
    assert not {sample for sample in received if sample[1] == b"forged"}


def test_an_agent_cannot_fake_another_agents_liveliness(net):
    plant, a3, a5 = net.connect("plant"), net.connect(agent_user(3)), net.connect(agent_user(5))
    tokens = Tokens()
    watcher = plant.liveliness().declare_subscriber(
        keys.alive_all(RUN, "agent"), tokens, history=True
    )
    net.keep.append(watcher)
    for sat in (5, 7, 3):  # two forged, then its own
        net.keep.append(a3.liveliness().declare_token(token("agent", sat)))
    own = token("agent", 3)
    assert until(lambda: own in tokens.seen())
    time.sleep(SETTLE_S)
    assert tokens.seen() == {own}
    net.keep.append(a5.liveliness().declare_token(token("agent", 5)))
    assert until(lambda: tokens.seen() == {own, token("agent", 5)})


def test_nobody_may_query_the_claim_queryable(net):
    """Each agent's user is bound to one satellite: in secure mode there is no claiming."""
    plant, a3 = net.connect("plant"), net.connect(agent_user(3))
    net.keep.append(plant.declare_queryable(keys.claim(RUN), lambda q: q.reply(q.key_expr, b"5")))
    time.sleep(SETTLE_S)
    assert list(a3.get(keys.claim(RUN), payload=b"claim", timeout=1.0)) == []


# Secrets ------------------------------------------------------------------------------------


def test_credentials_never_show_and_the_dictionary_is_private(tmp_path):
    creds = RunCredentials(SATS)
    users = {"plant", "agent-3", "agent-5", "central", "viewer", "orchestrator", "operator"}
    assert set(creds.users) == users
    passwords = {creds.password(u) for u in users}
    assert len(passwords) == len(users)  # one each, none shared
    assert not passwords & {RunCredentials(SATS).password(u) for u in users}  # fresh per run
    for text in (repr(creds), str(creds), f"{creds}", f"{creds!r}", repr([creds])):
        assert not any(pwd in text for pwd in passwords)
    assert creds.env_for("agent-3") == {
        ENV_USER: "agent-3",
        ENV_PASSWORD: creds.password("agent-3"),
    }
    with pytest.raises(KeyError):
        creds.env_for("agent-4")
    central_run = RunCredentials(SATS, roles=("plant", "central", "orchestrator"))
    assert central_run.users == ("plant", "central", "orchestrator")

    path = creds.write_dictionary(tmp_path / "private")
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
    assert sorted(path.read_text().splitlines()) == sorted(
        f"{u}:{creds.password(u)}" for u in users
    )
    os.chmod(path, 0o644)  # rewritten over a too-open file: back to 0600
    creds.write_dictionary(tmp_path / "private")
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600

    # The router's config carries the dictionary's path, never a password.
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    cfg = secure_router_config(endpoint, creds, tmp_path / "again", RUN, SATS)
    assert not any(pwd in str(cfg) for pwd in passwords)
