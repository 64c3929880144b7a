"""Token reports through a restarting router (messages.liveness), with synthetic times."""

from __future__ import annotations

from ringmpc.messages import keys
from ringmpc.messages.liveness import Liveness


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
