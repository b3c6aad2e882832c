"""A ROS domain of one's own: isolation of runs (and tests) that share a machine.

A domain id is claimed with an exclusive file lock, so that concurrent runs on one
machine never share a domain, and is exported as ``ROS_DOMAIN_ID`` for the processes
started while it is held. Discovery is kept on this host.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["DOMAIN_IDS", "claim_domain"]

_LOCK_DIR = Path(tempfile.gettempdir()) / "dcreact_ros_domains"
#: Usable ids: Fast DDS maps a domain to UDP ports 7400 + 250·id (+ offsets); ids above 232 overflow.
DOMAIN_IDS = range(1, 233)


@contextmanager
def claim_domain(localhost_only: bool = True) -> Iterator[int]:
    """Hold an unused ROS domain id and export it (and localhost discovery) in ``os.environ``.

    Yields
    ------
    int
        The domain id, exclusively this process's until the context exits.
    """
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    saved = {key: os.environ.get(key) for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    start = (os.getpid() * 37) % len(DOMAIN_IDS)
    for k in range(len(DOMAIN_IDS)):
        domain = DOMAIN_IDS[(start + k) % len(DOMAIN_IDS)]
        handle = open(_LOCK_DIR / f"{domain}.lock", "w")  # noqa: SIM115 - held for the context's duration
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        if localhost_only:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        try:
            yield domain
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise RuntimeError("no free ROS domain id on this machine")
