"""A real local Redis Cluster for tests: six ``redis-server --cluster-enabled yes`` nodes on free
loopback ports, made three masters with one replica each by ``redis-cli --cluster create``, each
stopped by its PID (:mod:`curve_client.processes`).

Each node keeps an append-only file fsynced at every write and its ``nodes.conf`` in a directory
of its own, so a node killed and started again on its port rejoins the cluster as it left it (a
master whose replica was promoted meanwhile comes back as that replica's replica). The cluster
bus gets a port of its own (``cluster-port``), so no node needs its port + 10000 free.
``cluster-require-full-coverage no``: while one master fails over, the others keep serving.
"""

from __future__ import annotations

import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import redis
from redis.crc import key_slot

from curve_client import processes
from tests.debian import ensure_tool

NODE_TIMEOUT_MS = 1000  # a master unreachable this long is failed over (the test's pace)


def ensure_redis_cli() -> str:
    return ensure_tool("redis-cli", "redis-tools")


@dataclass
class Node:
    """One cluster node: its ports, its directory and, while it runs, its process."""

    port: int
    bus_port: int
    directory: Path
    process: subprocess.Popen[bytes] | None = field(default=None, repr=False)

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def client(self) -> redis.Redis:
        return redis.Redis(host="127.0.0.1", port=self.port, socket_timeout=5)


class RedisCluster:
    """Six nodes, three masters and three replicas; :meth:`start` creates the cluster once.

    Args:
        server (str): the ``redis-server`` executable.
        cli (str): the ``redis-cli`` executable.
        directory (Path): where each node keeps its files (one folder a node).
    """

    def __init__(self, server: str, cli: str, directory: Path) -> None:
        self.server, self.cli = server, cli
        self.nodes = [
            Node(processes.free_port(), processes.free_port(), directory / f"node-{k}")
            for k in range(6)
        ]
        self.url = f"redis+cluster://{self.nodes[0].address}"

    # ------------------------------------------------------------------ processes
    def start_node(self, node: Node) -> None:
        node.directory.mkdir(parents=True, exist_ok=True)
        node.process = subprocess.Popen(
            [self.server, "--bind", "127.0.0.1", "--port", str(node.port),
             "--cluster-enabled", "yes", "--cluster-port", str(node.bus_port),
             "--cluster-config-file", "nodes.conf", "--cluster-node-timeout", str(NODE_TIMEOUT_MS),
             "--cluster-require-full-coverage", "no", "--dir", str(node.directory),
             "--appendonly", "yes", "--appendfsync", "always", "--save", "",
             "--maxmemory-policy", "volatile-lru", "--daemonize", "no"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        client = node.client()
        try:
            processes.wait_ready(
                node.process, lambda: _pings(client), what="redis-server", timeout_s=10
            )
        finally:
            client.close()

    def stop_node(self, node: Node, sig: signal.Signals = signal.SIGTERM) -> None:
        """Stop it by its PID (only the process this object started); ``SIGKILL``: a crash."""
        if node.process is not None:
            processes.stop(node.process, sig, grace_s=10)
        node.process = None

    def start(self) -> None:
        for node in self.nodes:
            self.start_node(node)
        created = subprocess.run(
            [self.cli, "--cluster", "create", *(n.address for n in self.nodes),
             "--cluster-replicas", "1", "--cluster-yes"],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        if created.returncode != 0:
            raise processes.ProcessFailed(f"redis-cli --cluster create: {created.stdout[-2000:]}")
        self.wait_healthy()

    def stop(self) -> None:
        for node in self.nodes:
            self.stop_node(node)

    # ------------------------------------------------------------------ topology
    def masters(self) -> list[Node]:
        """The running nodes that are masters owning slots now, as a running node sees it."""
        view = self._view()
        return [n for n in self.nodes if n.process is not None and n.port in view]

    def _view(self) -> set[int]:
        """Ports of the masters with slots and no ``fail`` flag (``CLUSTER NODES``)."""
        for node in self.nodes:
            if node.process is None:
                continue
            client = node.client()
            try:
                nodes = client.cluster("nodes")  # redis-py parses it: address -> fields
            except redis.RedisError:
                continue
            finally:
                client.close()
            return {
                int(address.split("@")[0].rsplit(":", 1)[1])
                for address, fields in nodes.items()
                if "master" in fields["flags"].split(",")
                and "fail" not in fields["flags"].split(",")
                and fields["slots"]
            }
        return set()

    def master_of(self, tag: str) -> Node:
        """The master serving the slot of hash tag ``tag`` now."""
        slot = key_slot(tag.encode())
        for node in self.nodes:
            if node.process is None:
                continue
            client = node.client()
            try:
                nodes = client.cluster("nodes")
            except redis.RedisError:
                continue
            finally:
                client.close()
            for address, fields in nodes.items():
                flags = fields["flags"].split(",")
                owned = any(int(r[0]) <= slot <= int(r[-1]) for r in fields["slots"])
                if "master" in flags and "fail" not in flags and owned:
                    port = int(address.split("@")[0].rsplit(":", 1)[1])
                    return next(n for n in self.nodes if n.port == port)
        raise LookupError(f"no master serves slot {slot}")

    def lowest_slots(self, master: Node, count: int) -> set[int]:
        """The ``count`` lowest slots of ``master`` (what ``redis-cli --cluster reshard`` moves
        first from a source)."""
        client = master.client()
        try:
            me = next(f for f in client.cluster("nodes").values() if "myself" in f["flags"])
        finally:
            client.close()
        owned = sorted(k for r in me["slots"] for k in range(int(r[0]), int(r[-1]) + 1))
        return set(owned[:count])

    def replica_of(self, master: Node) -> Node:
        client = master.client()
        try:
            info = client.info("replication")
        finally:
            client.close()
        port = int(info["slave0"]["port"])
        return next(n for n in self.nodes if n.port == port)

    def node_id(self, node: Node) -> str:
        client = node.client()
        try:
            return client.execute_command("CLUSTER", "MYID").decode()
        finally:
            client.close()

    def wait_healthy(self, timeout_s: float = 30.0) -> None:
        """Until every running node says ``cluster_state:ok`` with all 16384 slots served, every
        replica's link to its master is up, and three masters hold the slots."""
        deadline = time.monotonic() + timeout_s
        while not self._healthy():
            if time.monotonic() > deadline:
                raise processes.ProcessFailed(f"the cluster was not healthy in {timeout_s:g} s")
            time.sleep(0.1)

    def _healthy(self) -> bool:
        for node in self.nodes:
            if node.process is None:
                continue
            client = node.client()
            try:
                info = client.cluster("info")
                replication = client.info("replication")
            except redis.RedisError:
                return False
            finally:
                client.close()
            if info.get("cluster_state") != "ok" or int(info["cluster_slots_ok"]) != 16384:
                return False
            if replication["role"] == "slave" and replication["master_link_status"] != "up":
                return False
        return len(self.masters()) == 3

    def keys_by_master(self, match: str) -> dict[int, int]:
        """Keys matching ``match`` on each master, by port."""
        counts = {}
        for master in self.masters():
            client = master.client()
            try:
                counts[master.port] = sum(1 for _ in client.scan_iter(match=match, count=1000))
            finally:
                client.close()
        return counts

    def reshard(self, source: Node, target: Node, slots: int) -> subprocess.CompletedProcess[str]:
        """Move ``slots`` slots (and their keys) from ``source`` to ``target`` while serving."""
        return subprocess.run(
            [self.cli, "--cluster", "reshard", source.address,
             "--cluster-from", self.node_id(source), "--cluster-to", self.node_id(target),
             "--cluster-slots", str(slots), "--cluster-yes"],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip


def _pings(client: redis.Redis) -> bool:
    try:
        return bool(client.ping())
    except redis.ConnectionError:
        return False
