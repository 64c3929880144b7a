"""The project's vocabulary, spelled once: node roles, controllers, QP paths, viewer modes,
exit statuses.

The string enums compare equal to their values, so a role read off the wire or a key is
simply ``== Role.PLANT``; ``tests/test_names.py`` fails when one of these words turns up as
a bare literal anywhere else in the code.
"""

from __future__ import annotations

from enum import IntEnum, StrEnum


class Role(StrEnum):
    """Who a node (or a Zenoh user) is; the ``<role>`` of the stats and liveliness keys."""

    PLANT = "plant"
    AGENT = "agent"  # one per satellite
    CENTRAL = "central"  # the CentMPC ground station
    VIEWER = "viewer"  # the Rerun recorder, an observer
    ORCHESTRATOR = "orchestrator"  # not a node: a user of the secured router only
    OPERATOR = "operator"  # not a node: `ringmpc inject`'s user of the secured router


NODE_ROLES = (Role.AGENT, Role.PLANT, Role.CENTRAL, Role.VIEWER)  # the ones that report stats


class Controller(StrEnum):
    """The controllers a scenario can fly (``controller.kind``)."""

    CENTMPC = "centmpc"  # the paper's centralized MPC: one QP at a ground station
    FD_MPC = "fd-mpc"  # fully decentralized: the neighbors' current states only
    DMPC_IS = "dmpc-is"  # decentralized with information sharing: the neighbors' plans
    DMPC_COOP = "dmpc-coop"  # distributed: the neighbors solve the joint QP by ADMM


class Exchange(StrEnum):
    """What a controller tells its neighbors over the links, a step (its ControllerSpec)."""

    SENSING = "sensing"  # nothing: it senses them (FD-MPC; CentMPC's station senses all)
    PLANS = "plans"  # its plan, once a step (DMPC-IS)
    ROUNDS = "rounds"  # several exchanges within a step (dmpc-coop; a plugin's RoundsControl)


class QpPath(StrEnum):
    """How a controller's decision was made (trace column ``qp_path``)."""

    UNCONSTRAINED = "unconstrained"  # the box-free optimum was inside the box
    CLARABEL = "clarabel"  # the constrained QP, solved
    FALLBACK = "fallback"  # the solver failed: the clipped box-free optimum
    MISSING = "missing"  # no command reached the plant in time (zero thrust); traces only
    # dmpc-coop: the last answer's bounds, kept, gave the optimum (KKT checked; no Clarabel)
    BOUND_SET = "bound-set"


# what a command may say
QP_PATHS = (QpPath.UNCONSTRAINED, QpPath.CLARABEL, QpPath.FALLBACK, QpPath.BOUND_SET)
PATH_CODES = {path: code for code, path in enumerate(QpPath)}  # traces store the code
PATH_NAMES = {code: str(path) for path, code in PATH_CODES.items()}


class MessageKind(StrEnum):
    """The kinds of message on the wire (messages/schemas.py), each its own key space."""

    SENSE = "sense"  # plant -> agent: its own state and the neighbors it senses
    PLAN = "plan"  # agent -> neighbors: a DMPC-IS plan
    ROUND = "round"  # agent -> neighbors: a dmpc-coop exchange
    PLUGIN_ROUND = (
        "plugin-round"  # agent -> neighbors: a plugin's round (agents/api.py RoundsControl)
    )
    CMD = "cmd"  # agent -> plant: the command
    TRUTH = "truth"  # plant -> observers: the step's states
    CONTROL = "control"  # plant -> everyone: a deorbit, the end
    STATS = "stats"  # node -> orchestrator: its counters at the end
    INJECT = "inject"  # operator -> plant: a fault injected live (a query)
    INJECT_REPLY = "inject-reply"  # plant -> operator: accepted from a step, or refused


class ControlAction(StrEnum):
    """What a RunControl message says."""

    STOP = "stop"  # the run is over
    DEORBIT = "deorbit"  # its ``sats`` leave the ring now
    INJECTED = "injected"  # a fault injected live, accepted (its ``injection``)


class InjectAction(StrEnum):
    """What `ringmpc inject` does to a running swarm (messages/schemas.py Injection)."""

    CUT = "cut"  # sats (sender, receiver): that directed link cut
    RESTORE = "restore"  # sats (sender, receiver): its cut in force ended
    PARTITION = "partition"  # sats: cut off from the rest of the ring
    HEAL = "heal"  # every partition in force ended
    DROP = "drop"  # drop (and burst_steps, burst_loss): a drop model on every link
    DROP_STOP = "drop-stop"  # every drop model injected or scheduled (a window) in force ended
    CRASH = "crash"  # sats (one): its agent dies
    RESTART = "restart"  # sats (one): a crashed agent's successor answers
    DEORBIT = "deorbit"  # sats (one): it leaves the ring


class PlantPhase(StrEnum):
    """What the plant's protocol (plant/protocol.py) is waiting for."""

    READY = "ready"  # every controller's token, before step 0
    OBSERVERS = "observers"  # the viewer's token, for a grace period after the controllers'
    HOLD = "network-faults"  # the orchestrator, to carry out the network faults due now
    RESTART = "restart"  # a restarted agent's token, before the step it answers from
    COLLECT = "collect"  # the step's commands, until the deadline
    DONE = "done"  # the run is over: see its RunStatus


class RunStatus(StrEnum):
    """How a run ended (result.json ``messaging.status``, the plant's traces). A swarm can also
    end with a free-text status that names a failed process (``plant killed by SIGKILL``)."""

    COMPLETE = "complete"
    INTERRUPTED = "interrupted"  # SIGINT or SIGTERM
    NOT_READY = "not ready"  # a controller never came
    ORCHESTRATOR_GONE = "orchestrator gone"  # the plant's parent died
    FAILED = "failed"  # an exception


class ViewerMode(StrEnum):
    """``--viewer``: what becomes of the Rerun stream."""

    NONE = "none"
    SAVE = "save"  # a recording in the run folder
    SPAWN = "spawn"  # a native viewer process, and the recording
    SERVE = "serve"  # a web viewer on loopback, and the recording


class Exit(IntEnum):
    """Exit statuses of ``ringmpc`` and of every node (128 + n: ended by signal n)."""

    OK = 0
    FAILED = 1  # the run failed or did not complete
    USAGE = 2  # bad input, refused before anything started
    INCOMPLETE = 3  # a node ended before its run did (no satellite to claim, a stopped plant)
    INTERRUPTED = 130  # SIGINT
    TERMINATED = 143  # SIGTERM
