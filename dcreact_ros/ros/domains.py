"""A ROS domain of one's own: isolation of runs (and tests) that share a machine.

A domain id is claimed with an exclusive file lock, so that concurrent runs on one
machine never share a domain, and is exported as ``ROS_DOMAIN_ID`` for the processes
started while it is held. Discovery is kept on this host, and, unless the user has a Fast DDS
profile file of their own, announced with the package's profile (:func:`use_discovery_profile`).
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from dcreact_ros.resources import discovery_profile_path

__all__ = ["DOMAIN_IDS", "PROFILE_FILE_VARIABLES", "SUITE_CONTROL_VARIABLE", "claim_domain", "use_discovery_profile"]

_LOCK_DIR = Path(tempfile.gettempdir()) / "dcreact_ros_domains"
#: The environment variables through which Fast DDS 2.14 loads a profile file (either name).
PROFILE_FILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: Set by ``dcreact run`` for the processes of a suite it reuses across a study's runs: the file descriptor
#: on which a process answers the runner's commands from stdin (``node_runner._SuiteControl``).
SUITE_CONTROL_VARIABLE = "DCREACT_SUITE_CONTROL_FD"
#: Usable ids: Fast DDS maps a domain to UDP ports 7400 + 250·id (+ offsets); ids above 232 overflow.
DOMAIN_IDS = range(1, 233)


def use_discovery_profile() -> None:
    """Export the package's Fast DDS profile (``config/fastdds_discovery.xml``) unless a profile file is set.

    Fast DDS reads the file once per process, when its first participant is made, so this must run before
    ``rclpy.init`` for this process's own participants; the processes started afterwards inherit it.
    """
    if any(os.environ.get(name) for name in PROFILE_FILE_VARIABLES):
        return
    path = discovery_profile_path()
    if path.is_file():
        os.environ[PROFILE_FILE_VARIABLES[0]] = str(path)


@contextmanager
def claim_domain(localhost_only: bool = True) -> Iterator[int]:
    """Hold an unused ROS domain id and export it (and localhost discovery) in ``os.environ``.

    Yields
    ------
    int
        The domain id, exclusively this process's until the context exits.
    """
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    saved = {
        key: os.environ.get(key) for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", *PROFILE_FILE_VARIABLES)
    }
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
        use_discovery_profile()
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
