"""A running swarm as `ringmpc inject` finds it, and the replay of what was injected.

While a swarm runs, its run folder holds ``live.json``: the run id, the router's endpoint and,
under ``--secure``, where the operator's credentials are (a 0600 file in the run's private
folder of users, deleted with it). The card is removed when the run ends. After a run with
faults injected live, ``replay.toml`` is the scenario with them written in: `ringmpc run
--scenario replay.toml` flies the swarm's steps again, bit for bit (plant/injections.py).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import tomli_w

from ringmpc.orchestrator.scenario import Scenario

RUN_CARD = "live.json"
REPLAY = "replay.toml"


def write_card(
    out_dir: Path, run_id: str, endpoint: str, operator_env: str | None, hosts=()
) -> Path:
    """The run card (atomically: `ringmpc inject` never reads half of one); ``hosts``:
    --netns-hosts' namespaces (orchestrator/swarm/netns.py Host), each with its address."""
    card = {
        "run_id": run_id, "endpoint": endpoint, "operator_env": operator_env,
        "hosts": [{"netns": h.netns, "address": h.address, "router": h.router} for h in hosts],
    }  # fmt: skip
    path = out_dir / RUN_CARD
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(card) + "\n")
    os.replace(tmp, path)
    return path


def remove_card(out_dir: Path) -> None:
    (out_dir / RUN_CARD).unlink(missing_ok=True)


def replayed(scenario: Scenario, faults: dict) -> Scenario:
    """The scenario with the faults the run flew (``injections.faults`` of result.json: its
    own and those injected live) in place of its own; checked like any scenario."""
    return scenario.with_fields({f"faults.{name}": rows for name, rows in faults.items()})


def write_replay(out_dir: Path, scenario: Scenario) -> Path:
    path = out_dir / REPLAY
    header = "# The scenario with the faults injected live written in (ringmpc swarm).\n"
    text = header + tomli_w.dumps(scenario.to_dict())
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path
