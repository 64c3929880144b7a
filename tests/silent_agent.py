"""A test-only agent that goes silent from step K: the real agent process, with its protocol
told to receive but never answer from K on (a fault injected from outside the production
agent). Run as ``python -m tests.silent_agent K <the agent's arguments>``."""

from __future__ import annotations

import sys

from ringmpc.agents import node
from ringmpc.agents.protocol import AgentProtocol


def silence_from(step: int) -> None:
    decide, resend = AgentProtocol.poll, AgentProtocol.resend

    def poll(self, now_s):
        if self.pending is not None and self.pending.step >= step:
            self.counts["silenced"] = self.counts.get("silenced", 0) + 1
            self.last_step, self.pending = self.pending.step, None
            return []
        return decide(self, now_s)

    def quiet_resend(self, now_s):
        return [] if self.last_step >= step else resend(self, now_s)

    AgentProtocol.poll, AgentProtocol.resend = poll, quiet_resend


if __name__ == "__main__":
    silence_from(int(sys.argv[1]))
    sys.exit(node.main(sys.argv[2:]))
