"""Network namespaces as stand-in hosts: each one a veth link to this host, lossy on request.

Rules:
1. ``NetnsLab`` is a context manager. It makes ``count`` namespaces, each with one veth pair
   (``<tag>h<k>`` here, ``<tag>n<k>`` inside) on its own /24 (``10.<b>.<k>.1`` here,
   ``10.<b>.<k>.2`` inside), and removes all of them on exit, even after a failure.
2. Loss is per direction: ``iptables -m statistic --mode random`` DROP rules on the namespace's
   INPUT and OUTPUT for its veth, so every packet either way is dropped with the probability.
   Where the kernel has netem, ``netem_available`` says so and ``shape_netem`` adds delay and
   loss on both ends of each veth instead (then no relay is needed).
3. ``unavailable()`` names what the machine lacks (root, ``ip``, namespaces, iptables' statistic
   match), so a test can skip with that reason instead of failing.
4. Knows nothing of Zenoh or of the swarm: it only makes links. ``ns_command`` prefixes a
   command with ``ip netns exec``, which execs it, so the pid is the command's own.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType


@dataclass(frozen=True)
class Link:
    """One namespace and its veth pair.

    Attributes:
        namespace: The namespace's name.
        host_if: The veth end on this host.
        ns_if: The veth end inside the namespace.
        host_ip: This host's address on the link (what the namespace dials).
        ns_ip: The namespace's address on the link.
    """

    namespace: str
    host_if: str
    ns_if: str
    host_ip: str
    ns_ip: str


def _run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(list(cmd), capture_output=True, text=True, check=False)
    if check and done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): "
                           f"{(done.stderr or done.stdout).strip()}")
    return done


def ns_command(link: Link, cmd: Sequence[str]) -> list[str]:
    """``cmd`` run inside the link's namespace."""
    return ["ip", "netns", "exec", link.namespace, *cmd]


class NetnsLab:
    """Namespaces linked to this host by veth pairs.

    Args:
        count: Number of namespaces (1..250).
        tag: Name prefix of the namespaces and interfaces, unique to the caller (<= 8 chars).
        octet: Second octet of the 10.x.k.0/24 subnets.
    """

    def __init__(self, count: int, tag: str, octet: int = 213) -> None:
        if not 1 <= count <= 250:
            raise ValueError(f"count must be in 1..250, got {count}")
        if not (tag.isalnum() and len(tag) <= 8):
            raise ValueError(f"tag must be alphanumeric and at most 8 characters, got {tag!r}")
        self.links = [Link(f"{tag}ns{k}", f"{tag}h{k}", f"{tag}n{k}",
                           f"10.{octet}.{k}.1", f"10.{octet}.{k}.2") for k in range(count)]
        self._made: list[Link] = []

    def __enter__(self) -> NetnsLab:
        try:
            for link in self.links:
                self._make(link)
        except BaseException:
            self.close()
            raise
        return self

    def _make(self, link: Link) -> None:
        _run("ip", "netns", "add", link.namespace)
        self._made.append(link)
        _run("ip", "link", "add", link.host_if, "type", "veth", "peer", "name", link.ns_if,
             "netns", link.namespace)
        _run("ip", "addr", "add", f"{link.host_ip}/24", "dev", link.host_if)
        _run("ip", "link", "set", link.host_if, "up")
        inside = ("ip", "netns", "exec", link.namespace)
        _run(*inside, "ip", "addr", "add", f"{link.ns_ip}/24", "dev", link.ns_if)
        _run(*inside, "ip", "link", "set", link.ns_if, "up")
        _run(*inside, "ip", "link", "set", "lo", "up")

    def drop(self, probability: float) -> None:
        """Drops each packet, in each direction of every link, with ``probability``."""
        p = f"{probability:.6f}"
        for link in self.links:
            inside = ("ip", "netns", "exec", link.namespace, "iptables")
            stat = ("-m", "statistic", "--mode", "random", "--probability", p, "-j", "DROP")
            _run(*inside, "-A", "INPUT", "-i", link.ns_if, *stat)
            _run(*inside, "-A", "OUTPUT", "-o", link.ns_if, *stat)

    def shape_netem(self, delay: float, loss: float) -> None:
        """netem delay (s, one way) and loss on both ends of every link (needs netem)."""
        args = ("netem", "delay", f"{delay * 1000:.3f}ms", "loss", f"{loss * 100:.4f}%")
        for link in self.links:
            _run("tc", "qdisc", "add", "dev", link.host_if, "root", *args)
            _run("ip", "netns", "exec", link.namespace, "tc", "qdisc", "add", "dev",
                 link.ns_if, "root", *args)

    def close(self) -> None:
        """Deletes every namespace made (their veth pairs and rules go with them)."""
        while self._made:
            link = self._made.pop()
            _run("ip", "netns", "del", link.namespace, check=False)
            _run("ip", "link", "del", link.host_if, check=False)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def unavailable(octet: int = 214, need_loss: bool = True) -> str | None:
    """Why namespaces with lossy links cannot be made here, or None when they can.

    Args:
        octet: Second octet of the probe link's subnet (see ``NetnsLab``).
        need_loss: Also check that packet loss can be added (netem, or iptables' statistic).
    """
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    probe = NetnsLab(1, f"p{os.getpid() % 100000}", octet=octet)
    try:
        with probe:
            if need_loss and not netem_available(probe.links[0]):
                if shutil.which("iptables") is None:
                    return ("this kernel has no netem and iptables is not installed "
                            "(apt-get install iptables)")
                probe.drop(0.05)
    except RuntimeError as err:
        return f"cannot make a lossy network namespace here: {err}"
    return None


def netem_available(link: Link) -> bool:
    """Whether ``tc qdisc ... netem`` works on ``link`` (the probe qdisc is removed again)."""
    if shutil.which("tc") is None:
        return False
    inside = ("ip", "netns", "exec", link.namespace, "tc", "qdisc")
    added = _run(*inside, "add", "dev", link.ns_if, "root", "netem", "delay", "1ms", check=False)
    if added.returncode != 0:
        return False
    _run(*inside, "del", "dev", link.ns_if, "root", check=False)
    return True
