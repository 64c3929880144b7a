"""Token reports through a restarting router (messages.liveness), and when a node takes the
plant for gone (messages.transport.Lifecycle), with synthetic times."""

from __future__ import annotations

from types import SimpleNamespace

from ringmpc.messages import keys
from ringmpc.messages.liveness import Liveness
from ringmpc.messages.transport import PLANT_QUIET_S, ROUTER_GONE_S, Lifecycle


def joined(live: Liveness, *keys: str, now: float = 0.0) -> None:
    for key in keys:
        assert live.token("peer", key, True, now)


def test_an_appearance_is_reported_once():
    live = Liveness(grace_s=0.5)
    assert live.token("peer", "a/1", True, 0.0)
    assert not live.token("peer", "a/1", True, 0.1)
    assert live.present == {"a/1"}


def test_a_real_loss_is_reported_after_the_grace_period():
    live = Liveness(grace_s=0.5)
    joined(live, "a/1", "a/2")
    assert not live.token("peer", "a/1", False, 1.0)
    assert live.poll(1.4) == [], "not yet: it may be the router"
    assert live.poll(1.6) == [("peer", "a/1")]
    assert live.present == {"a/2"}
    assert live.poll(2.0) == [], "reported once"


def test_a_router_restart_is_no_event_at_all():
    live = Liveness(grace_s=0.5)
    joined(live, "a/1", "a/2")
    live.token("peer", "a/1", False, 1.000)  # the loss may come just before the link event
    live.link(False, 1.002)
    live.token("peer", "a/2", False, 1.003)
    assert live.poll(3.0) == [], "nothing is certain while the router is away"
    live.link(True, 3.5)
    assert not live.token("peer", "a/1", True, 3.501)
    assert not live.token("peer", "a/2", True, 3.502)
    assert live.poll(4.5) == []
    assert live.present == {"a/1", "a/2"} and live.losses == 2


def test_a_node_that_died_during_the_outage_is_lost_after_the_reconnection():
    live = Liveness(grace_s=0.5)
    joined(live, "a/1", "a/2")
    live.link(False, 1.0)
    live.token("peer", "a/1", False, 1.001)
    live.token("peer", "a/2", False, 1.001)
    live.link(True, 2.0)
    live.token("peer", "a/2", True, 2.001)  # a/1 never comes back
    assert live.poll(2.3) == [], "the reconnection is too fresh"
    assert live.poll(2.6) == [("peer", "a/1")]
    assert live.present == {"a/2"}


def test_a_token_whose_loss_was_never_reported_must_still_come_back():
    live = Liveness(grace_s=0.5)
    joined(live, "a/1")
    live.link(False, 1.0)
    live.link(True, 1.5)  # no report for a/1 at all, and it does not reappear
    assert live.poll(2.1) == [("peer", "a/1")]


def test_a_restarted_node_after_a_real_loss_is_a_new_appearance():
    live = Liveness(grace_s=0.5)
    joined(live, "a/1")
    live.token("peer", "a/1", False, 1.0)
    assert live.poll(1.6) == [("peer", "a/1")]
    assert live.token("peer", "a/1", True, 3.0), "a new process: it joins again"


def test_a_quick_restart_with_the_router_steady_is_an_appearance():
    live = Liveness(grace_s=0.5)
    joined(live, "a/1")
    live.token("peer", "a/1", False, 1.0)
    assert live.token("peer", "a/1", True, 1.2), "a new process took the token over"
    assert live.poll(2.0) == [] and live.present == {"a/1"}


def test_a_token_says_from_which_step_a_restarted_agent_answers():
    key = keys.alive("r1", "agent", 3)
    assert keys.token_answers_from(f"{key}/i0a1b2c") == 0, "a first process answers at once"
    assert keys.token_answers_from(f"{key}/i0a1b2c{keys.FROM_STEP}5") == 5
    assert keys.token_answers_from(f"{key}/i0a1b2c{keys.FROM_STEP}x") == 0, "not a step"
    assert keys.token_node(f"{key}/i0a1b2c{keys.FROM_STEP}5") == key, "still the node's token"


# When a node takes the plant for gone (messages.transport.Lifecycle) ------------------------


def lifecycle(grace_s: float = 2.0) -> Lifecycle:
    """A node's lifecycle over a real Liveness filter (the bus is only what holds it)."""
    return Lifecycle(SimpleNamespace(liveness=Liveness(grace_s)), "r")


def test_the_plant_gone_with_the_router_steady_ends_the_run_as_soon_as_its_loss_is_certain():
    life = lifecycle()
    life.heard(0.0)
    life.plant_lost_s = 2.05  # reported after the grace: it was silent for as long already
    life.check(2.05)
    assert life.stopping


def test_a_plant_that_still_speaks_after_its_token_went_keeps_the_run_going():
    life = lifecycle()
    life.plant_lost_s = 1.0
    for t in (1.5, 2.5, 3.5):  # its sensing still comes (a mesh brings the data back first)
        life.heard(t)
        life.check(t + 0.1)
    assert not life.stopping
    life.check(3.5 + PLANT_QUIET_S + 0.1)
    assert life.stopping


def test_nothing_counts_while_the_nodes_own_router_is_away_and_the_quiet_starts_when_back():
    life = lifecycle()
    life.heard(0.0)
    life.bus.liveness.link(False, 0.01)  # its router SIGKILLed; a new one is slow to start
    life.check(20.0)
    assert not life.stopping, "the node can hear nothing: silence says nothing"
    life.bus.liveness.link(True, 20.0)
    life.plant_lost_s = 22.1  # the plant's token did not come back within the grace
    life.check(22.1)
    assert not life.stopping, "the restarted router may still be rejoining the mesh"
    life.check(22.1 + PLANT_QUIET_S + 0.1)
    assert life.stopping, "back, and nothing of the plant for PLANT_QUIET_S"


def test_a_router_back_and_the_plant_heard_again_keeps_the_run_going():
    life = lifecycle()
    life.heard(0.0)
    life.bus.liveness.link(False, 0.01)
    life.bus.liveness.link(True, 5.0)
    life.plant_lost_s = 7.1
    life.heard(7.5)
    life.check(7.6)
    assert not life.stopping


def test_a_router_gone_for_good_ends_the_run():
    life = lifecycle()
    life.bus.liveness.link(False, 1.0)
    life.check(1.0 + ROUTER_GONE_S - 0.1)
    assert not life.stopping
    life.check(1.0 + ROUTER_GONE_S + 0.1)
    assert life.stopping
