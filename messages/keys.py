"""Key expressions of the swarm; the only place they are spelled.

ringmpc/<run>/sat/<id>/sense            plant -> agent (own state, sensed neighbors)
ringmpc/<run>/sat/<from>/plan/<to>/...  agent -> the neighbors it chose (one put, the router
                                        copies it to each recipient named in the key)
ringmpc/<run>/sat/<from>/round/<to>/... agent -> the neighbors named (dmpc-coop: one round of
                                        a step's distributed solve; copied as a plan is)
ringmpc/<run>/sat/<from>/plugin-round/<to>/...
                                        agent -> the neighbors named (a plugin controller's
                                        rounds, agents/api.py RoundsControl; copied alike)
ringmpc/<run>/sat/<id>/cmd              agent or central -> plant
ringmpc/<run>/truth                     plant -> viewer, recorder, central
ringmpc/<run>/control                   plant, orchestrator -> everyone
ringmpc/<run>/stats/<role>/<node>       any node -> orchestrator at exit
ringmpc/<run>/alive/<role>/<node>/<i>   liveliness tokens (agent, plant, central, viewer);
                                        <i>: one per process, so a restart is a new token;
                                        <i>-from<k>: a restarted agent answering from step k
ringmpc/<run>/claim                     the plant's queryable: a satellite for an agent
ringmpc/<run>/inject                    the plant's queryable: a fault injected live
                                        (`ringmpc inject`, plant/injections.py)
ringmpc/<run>/hold                      the orchestrator's queryable: a step's network faults
                                        between hosts, carried out while the plant waits
"""

from __future__ import annotations

import re

from ringmpc.messages.names import MessageKind

PREFIX = "ringmpc"
_RUN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_run(run: str) -> str:
    if not isinstance(run, str) or not _RUN.fullmatch(run):
        raise ValueError(f"run id must match [A-Za-z0-9_-]{{1,64}}, got {run!r}")
    return run


def sense(run: str, sat: int) -> str:
    return f"{PREFIX}/{run}/sat/{sat}/sense"


def sense_all(run: str) -> str:
    return f"{PREFIX}/{run}/sat/*/sense"


def plan(run: str, sender: int, recipients) -> str:
    """One plan publication: ``sender``'s plan for each of ``recipients`` (ids, at least one;
    sorted, so a neighbor set keeps one key and the router one route)."""
    return _addressed(run, MessageKind.PLAN, sender, recipients)


def plans_to(run: str, to: int) -> str:
    """Every plan that names ``to`` among its recipients."""
    return _naming(run, MessageKind.PLAN, to)


def plans_from(run: str, sender: int) -> str:
    """Every plan ``sender`` may publish, whoever it names."""
    return f"{PREFIX}/{run}/sat/{sender}/plan/**"


def plans_every(run: str) -> str:
    return f"{PREFIX}/{run}/sat/*/plan/**"


def coop_round(run: str, sender: int, recipients) -> str:
    """One dmpc-coop round message for each of ``recipients`` (as :func:`plan`)."""
    return _addressed(run, MessageKind.ROUND, sender, recipients)


def coop_rounds_to(run: str, to: int) -> str:
    return _naming(run, MessageKind.ROUND, to)


def coop_rounds_from(run: str, sender: int) -> str:
    return f"{PREFIX}/{run}/sat/{sender}/round/**"


def plugin_round(run: str, sender: int, recipients) -> str:
    """One round of a plugin's values for each of ``recipients`` (as :func:`plan`)."""
    return _addressed(run, MessageKind.PLUGIN_ROUND, sender, recipients)


def plugin_rounds_to(run: str, to: int) -> str:
    return _naming(run, MessageKind.PLUGIN_ROUND, to)


def plugin_rounds_from(run: str, sender: int) -> str:
    return f"{PREFIX}/{run}/sat/{sender}/plugin-round/**"


def _addressed(run: str, kind: str, sender: int, recipients) -> str:
    to = sorted({int(r) for r in recipients})
    if not to:
        raise ValueError(f"a {kind} needs at least one recipient")
    return f"{PREFIX}/{run}/sat/{sender}/{kind}/" + "/".join(map(str, to))


def _naming(run: str, kind: str, to: int) -> str:
    return f"{PREFIX}/{run}/sat/*/{kind}/**/{to}/**"


def command(run: str, sat: int) -> str:
    return f"{PREFIX}/{run}/sat/{sat}/cmd"


def command_all(run: str) -> str:
    return f"{PREFIX}/{run}/sat/*/cmd"


def truth(run: str) -> str:
    return f"{PREFIX}/{run}/truth"


def control(run: str) -> str:
    return f"{PREFIX}/{run}/control"


def stats(run: str, role: str, node: int) -> str:
    return f"{PREFIX}/{run}/stats/{role}/{node}"


def stats_all(run: str) -> str:
    return f"{PREFIX}/{run}/stats/**"


def alive(run: str, role: str, node: int) -> str:
    """A node's liveliness prefix; each process of it declares ``<prefix>/<incarnation>``."""
    return f"{PREFIX}/{run}/alive/{role}/{node}"


def alive_all(run: str, role: str) -> str:
    return f"{PREFIX}/{run}/alive/{role}/*/*"


def token_node(key: str) -> str:
    """The node prefix (``alive(run, role, node)``) of a token key."""
    return str(key).rsplit("/", 1)[0]


FROM_STEP = "-from"  # in a token's last chunk: <incarnation>-from<step>, a restarted agent's


def token_answers_from(key: str) -> int:
    """The step a token's process answers from (a restarted agent's, started at its crash
    step to answer from its restart step), 0 when the token does not say."""
    last = str(key).rsplit("/", 1)[-1]
    _, sep, step = last.partition(FROM_STEP)
    return int(step) if sep and step.isdigit() else 0


def sat_of(key: str) -> int | None:
    """The satellite id in ``ringmpc/<run>/sat/<id>/...``, or None."""
    parts = str(key).split("/")
    if len(parts) < 4 or parts[0] != PREFIX or parts[2] != "sat":
        return None
    try:
        return int(parts[3])
    except ValueError:
        return None


def last_int(key: str) -> int | None:
    """The trailing integer of a key (the node of a token)."""
    try:
        return int(str(key).rsplit("/", 1)[-1])
    except ValueError:
        return None


def claim(run: str) -> str:
    return f"{PREFIX}/{run}/claim"


def node_role(node: str) -> str:
    """The role of a node prefix ``ringmpc/<run>/alive/<role>/<node>``."""
    return str(node).rsplit("/", 2)[-2]


def inject(run: str) -> str:
    return f"{PREFIX}/{run}/inject"


def hold(run: str) -> str:
    return f"{PREFIX}/{run}/hold"
