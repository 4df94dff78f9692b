"""Private, loopback-only network namespaces for cross-process bus tests.

python-can's ``udp_multicast`` interface is a real bus between OS processes, but it is IP
multicast: on the host it could leave through a real interface. So every such test runs in a
fresh network namespace (``unshare --net``) whose only interface is ``lo``, set up as

    ip link set lo up multicast on
    ip route add 224.0.0.0/4 dev lo

Nothing in a fresh namespace can reach the host's interfaces. As root ``unshare --net`` is
enough; otherwise an unprivileged user namespace (``unshare --user --map-root-user --net``)
is tried, where the kernel allows it.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

# The commands run inside the namespace before the payload: bring lo up with multicast and
# route the whole multicast range to it (there is no other interface to route it to).
SETUP = "ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo"


@dataclass(frozen=True)
class NetnsSupport:
    usable: bool
    reason: str
    # The unshare prefix that works here, e.g. ["unshare", "--net"]; empty if not usable.
    prefix: tuple[str, ...] = ()


def _candidates() -> list[tuple[str, ...]]:
    # --fork --kill-child: unshare stays the parent and its child (the payload) gets SIGKILL
    # if unshare dies, so a test timeout cannot leave a namespace full of running nodes.
    base = ("unshare", "--fork", "--kill-child")
    plain = (*base, "--net")
    user = (*base, "--user", "--map-root-user", "--net")
    return [plain, user] if os.geteuid() == 0 else [user, plain]


@functools.lru_cache(maxsize=1)
def netns_support() -> NetnsSupport:
    """Whether a loopback-only netns with multicast on lo can be made here (probed once)."""
    if shutil.which("unshare") is None:
        return NetnsSupport(False, "util-linux 'unshare' is not installed")
    if shutil.which("ip") is None:
        return NetnsSupport(False, "iproute2 'ip' is not installed")
    errors: list[str] = []
    for prefix in _candidates():
        try:
            r = subprocess.run(
                [*prefix, "sh", "-c", SETUP + " && ip -o link show"],
                capture_output=True,
                text=True,
                timeout=20,
                check=False,
            )
        except (OSError, subprocess.TimeoutExpired) as e:
            errors.append(f"{' '.join(prefix)}: {e}")
            continue
        if r.returncode == 0:
            links = [ln for ln in r.stdout.splitlines() if ln.strip()]
            if len(links) != 1 or ": lo:" not in links[0]:
                errors.append(f"{' '.join(prefix)}: namespace is not loopback-only: {links}")
                continue
            return NetnsSupport(True, "ok", prefix)
        msg = (r.stderr.strip().splitlines() or [f"exit {r.returncode}"])[-1]
        errors.append(f"{' '.join(prefix)}: {msg}")
    return NetnsSupport(False, "cannot create a private network namespace: " + "; ".join(errors))


def netns_argv(cmd: Sequence[str]) -> list[str]:
    """argv that runs ``cmd`` in a fresh loopback-only namespace with multicast routed to lo."""
    sup = netns_support()
    if not sup.usable:
        raise RuntimeError(sup.reason)
    # "$@" keeps cmd's arguments intact (no shell quoting of the payload).
    return [*sup.prefix, "sh", "-c", SETUP + ' && exec "$@"', "netns-run", *cmd]


def run_in_netns(
    cmd: Sequence[str],
    *,
    timeout: float,
    cwd: str | None = None,
    env: Mapping[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` inside a fresh loopback-only namespace; output captured as text."""
    return subprocess.run(
        netns_argv(cmd),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=dict(env) if env is not None else None,
        stdin=subprocess.DEVNULL,
        check=False,
    )
