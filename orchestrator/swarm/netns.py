"""Several hosts on one machine: Linux network namespaces joined by veth pairs and a bridge
(`ringmpc swarm --netns-hosts H`, docs/DEPLOY.md, "Hosts as network namespaces").

Each host is a namespace with its own network stack: a loopback, and ``eth0``, one end of a
veth pair whose other end is on a bridge made for the run, at its own address of the run's
/24 in 198.18.0.0/15 (RFC 2544's network for testing network equipment: never routed, never a
real host's). The bridge has the subnet's first address, so the orchestrator (in the
machine's own namespace) reaches every host. A node enters its host's namespace before it
opens any socket (:func:`enter`): the network is all it changes, the file system and the
processes stay the machine's.

What fails at the network level is the host's link: ``eth0`` down and up again, or its veth
removed for good. Everything is made by ``ip`` (iproute2), named after the run, and removed by
:meth:`Cluster.down`; a keeper process (``python -m ringmpc.orchestrator.swarm.netns --keep``)
removes it too once the orchestrator is gone, SIGKILLed or not.
"""

from __future__ import annotations

import argparse
import ctypes
import ipaddress
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

NETWORK = ipaddress.ip_network("198.18.0.0/15")  # RFC 2544: benchmarking, never routed
ROUTER_PORT = 7447  # each host's router, on its own address
NETNS_DIR = Path("/run/netns")  # where `ip netns` keeps its namespaces
CLONE_NEWNET = 0x40000000
ENV_NETNS = "RINGMPC_NETNS"  # a node's namespace: its path under NETNS_DIR
PREFIX = "rmpc"  # every name made here starts so: the leftovers a check looks for
IP_TIMEOUT_S = 10.0


class NetnsError(RuntimeError):
    """A namespace, link or address could not be made (one line)."""


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """``ip ARGS``; NetnsError naming the command and ip's own message when it fails."""
    try:
        proc = subprocess.run(["ip", *args], capture_output=True, text=True,
                              timeout=IP_TIMEOUT_S)  # fmt: skip
    except FileNotFoundError:
        raise NetnsError("the ip command (iproute2) is not installed") from None
    if check and proc.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {proc.stderr.strip() or proc.returncode}")
    return proc


def tc(netns: str, *args: str) -> None:
    """``tc ARGS`` in a namespace; NetnsError when it fails."""
    proc = ip("netns", "exec", netns, "tc", *args, check=False)
    if proc.returncode != 0:
        raise NetnsError(f"tc {' '.join(args)}: {proc.stderr.strip() or proc.returncode}")


def available() -> str | None:
    """Why namespaces cannot be made here (one line), or None."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    return None


def netem_available() -> bool:
    """Can tc's netem (delay, loss on a link) be used here? It is missing on these machines."""
    probe = f"{PREFIX}probe{os.getpid() % 100000}"
    try:
        ip("link", "add", probe, "type", "dummy")
    except NetnsError:
        return False
    try:
        proc = subprocess.run(["tc", "qdisc", "add", "dev", probe, "root", "netem", "delay",
                               "1ms"], capture_output=True, timeout=IP_TIMEOUT_S)  # fmt: skip
        return proc.returncode == 0
    except (FileNotFoundError, subprocess.TimeoutExpired):
        return False
    finally:
        ip("link", "del", probe, check=False)


@dataclass(frozen=True)
class Host:
    index: int
    netns: str  # its namespace's name
    address: str  # eth0's address

    @property
    def path(self) -> str:
        return str(NETNS_DIR / self.netns)

    @property
    def router(self) -> str:
        return f"tcp/{self.address}:{ROUTER_PORT}"


TAG_CHARS = 6  # a cluster's tag: interface names (at most 15 characters) are built from it


class Cluster:
    """H hosts on a bridge, for one run: ``tag`` (TAG_CHARS letters and digits) names it all."""

    def __init__(self, tag: str, hosts: int, subnet: int | None = None):
        if not (tag.isalnum() and len(tag) <= TAG_CHARS and 0 < hosts < 100):
            raise ValueError(f"a cluster is tagged by at most {TAG_CHARS} letters and digits "
                             f"and has 1..99 hosts, got {tag!r} and {hosts}")  # fmt: skip
        self.tag, self.count = tag, hosts
        self.subnet = subnet  # the third octet (and the /15's second): chosen at up()
        self.hosts: list[Host] = []
        self.made = False

    @property
    def bridge(self) -> str:
        return f"{PREFIX}b{self.tag}"

    def veth(self, i: int) -> str:
        """Host i's veth end on the bridge (its other end, in the host, is ``eth0``)."""
        return f"{PREFIX}v{self.tag}{i}"

    def netns_name(self, i: int) -> str:
        return f"{PREFIX}-{self.tag}-h{i}"

    def _net(self) -> ipaddress.IPv4Network:
        assert self.subnet is not None
        return list(NETWORK.subnets(new_prefix=24))[self.subnet]

    def gateway(self) -> str:
        return str(self._net()[1])

    def up(self) -> Cluster:
        """Make the bridge, then each host: its namespace, its veth pair, its addresses."""
        if self.subnet is None:
            self.subnet = free_subnet()
        net = self._net()
        self.made = True  # from here on down() has something to remove
        ip("link", "add", self.bridge, "type", "bridge")
        ip("addr", "add", f"{self.gateway()}/24", "dev", self.bridge)
        ip("link", "set", self.bridge, "up")
        for i in range(self.count):
            host = Host(i, self.netns_name(i), str(net[10 + i]))
            ip("netns", "add", host.netns)
            peer = f"{PREFIX}p{self.tag}{i}"  # renamed eth0 once in the namespace
            ip("link", "add", self.veth(i), "type", "veth", "peer", "name", peer)
            ip("link", "set", peer, "netns", host.netns)
            ns = ("-n", host.netns)
            ip(*ns, "link", "set", peer, "name", "eth0")
            ip(*ns, "addr", "add", f"{host.address}/24", "dev", "eth0")
            ip(*ns, "link", "set", "eth0", "up")
            ip(*ns, "link", "set", "lo", "up")
            ip("link", "set", self.veth(i), "master", self.bridge)
            ip("link", "set", self.veth(i), "up")
            self.hosts.append(host)
        return self

    # Faults at the network level ------------------------------------------------------
    def link_down(self, i: int) -> None:
        """Host i's interface down: it reaches nobody, nobody reaches it."""
        ip("-n", self.netns_name(i), "link", "set", "eth0", "down")

    def link_up(self, i: int) -> None:
        ip("-n", self.netns_name(i), "link", "set", "eth0", "up")

    def delay(self, i: int, delay_ms: float) -> None:
        """tc netem: every packet host i sends waits ``delay_ms`` (netem_available() first)."""
        tc(self.netns_name(i), "qdisc", "add", "dev", "eth0", "root", "netem", "delay",
           f"{delay_ms:g}ms")  # fmt: skip

    def undelay(self, i: int) -> None:
        tc(self.netns_name(i), "qdisc", "del", "dev", "eth0", "root")

    def unplug(self, i: int) -> None:
        """Host i's link to the bridge removed for good (its veth pair deleted)."""
        ip("link", "del", self.veth(i))

    # The end ---------------------------------------------------------------------------
    def down(self) -> None:
        """Remove what up() made: every process left in a namespace (SIGKILL), the namespaces
        (their veth ends go with them), the bridge. Harmless to repeat."""
        if not self.made:
            return
        for i in range(self.count):
            name = self.netns_name(i)
            pids = ip("netns", "pids", name, check=False).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            ip("netns", "del", name, check=False)
        for i in range(self.count):
            ip("link", "del", self.veth(i), check=False)
        ip("link", "del", self.bridge, check=False)
        self.made = False


def free_subnet() -> int:
    """The first /24 of NETWORK no interface of this machine uses."""
    used = ip("-o", "-4", "addr", "show").stdout
    for k, net in enumerate(NETWORK.subnets(new_prefix=24)):
        if f" {net[1]}/" not in used:
            return k
    raise NetnsError(f"every /24 of {NETWORK} is in use on this machine")


def leftovers() -> dict[str, list[str]]:
    """Every namespace and interface this module could have made that exists now."""
    spaces = [n.split()[0] for n in ip("netns", "list").stdout.splitlines() if n.startswith(PREFIX)]
    links = [
        line.split(":")[1].strip().split("@")[0]
        for line in ip("-o", "link", "show").stdout.splitlines()
        if line.split(":")[1].strip().startswith(PREFIX)
    ]
    return {"netns": spaces, "links": links}


def enter(path: str) -> None:
    """Move this process (before it opens any socket) into the namespace at ``path``."""
    libc = ctypes.CDLL(None, use_errno=True)
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    try:
        if libc.setns(fd, CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"setns {path}: {os.strerror(err)}")
    finally:
        os.close(fd)


# The keeper: removes a cluster once its orchestrator is gone --------------------------------


def keeper_args(cluster: Cluster, watch_pid: int) -> list[str]:
    return [sys.executable, "-m", "ringmpc.orchestrator.swarm.netns", "--keep", cluster.tag,
            "--hosts", str(cluster.count), "--watch", str(watch_pid)]  # fmt: skip


def start_keeper(cluster: Cluster, log: Path) -> subprocess.Popen:
    """A process of its own session that outlives the orchestrator by as long as it takes to
    remove ``cluster`` (the nodes stop by themselves when the orchestrator dies)."""
    with open(log, "wb") as out:
        return subprocess.Popen(keeper_args(cluster, os.getpid()), stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)  # fmt: skip


KEEPER_GRACE_S = 3.0  # the nodes stop within their parent poll (0.25 s) and grace: then remove


def keep(tag: str, hosts: int, watch_pid: int) -> int:
    """Wait for ``watch_pid`` to end (SIGTERM also ends the wait), then remove the cluster."""
    try:
        pidfd = os.pidfd_open(watch_pid)
    except ProcessLookupError:
        pidfd = None
    if pidfd is not None:
        try:
            select.select([pidfd], [], [])
        except KeyboardInterrupt:
            pass
        finally:
            os.close(pidfd)
        time.sleep(KEEPER_GRACE_S)
    cluster = Cluster(tag, hosts)
    cluster.made = True
    cluster.down()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ringmpc.orchestrator.swarm.netns",
                                 description=__doc__.split("\n\n")[0])  # fmt: skip
    ap.add_argument("--keep", required=True, metavar="TAG", help="the cluster's tag")
    ap.add_argument("--hosts", type=int, required=True)
    ap.add_argument("--watch", type=int, required=True, metavar="PID")
    args = ap.parse_args(argv)
    return keep(args.keep, args.hosts, args.watch)


if __name__ == "__main__":
    sys.exit(main())
