"""Where the package's data files (URDF, config) are, installed or in a source tree."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE = "dcreact_ros"
URDF_NAME = "lwr4plus.urdf"
CONFIG_NAME = "dcreact.yaml"
DISCOVERY_PROFILE_NAME = "fastdds_discovery.xml"


def share_dir() -> Path:
    """The package's share directory.

    Order: ``$DCREACT_SHARE``; the source tree this module lives in (pip editable
    install or a checkout); the ament index of a colcon install.
    """
    env = os.environ.get("DCREACT_SHARE")
    if env:
        return Path(env)
    source_root = Path(__file__).resolve().parent.parent
    if (source_root / "urdf" / URDF_NAME).is_file():
        return source_root
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, ValueError) as exc:
        raise FileNotFoundError(
            f"cannot find the {PACKAGE} share directory (set DCREACT_SHARE to the folder holding urdf/ and config/)"
        ) from exc


def urdf_path() -> Path:
    """The LWR IV+ URDF shipped with the package."""
    return share_dir() / "urdf" / URDF_NAME


def config_path() -> Path:
    """The default parameter file shipped with the package."""
    return share_dir() / "config" / CONFIG_NAME


def discovery_profile_path() -> Path:
    """The Fast DDS profile with the suite's participant announcements (``config/fastdds_discovery.xml``)."""
    return share_dir() / "config" / DISCOVERY_PROFILE_NAME
