"""Obstacles and scripted pushes of a simulated scenario, parsed from YAML.

ROS-free (numpy and PyYAML only). The simulator node takes them from its string
parameters ``obstacles`` and ``push_schedule`` (each a YAML list) and from a
scenario file (``scenario_file``: a YAML mapping with the optional keys
``obstacles`` and ``push_schedule``; other top-level keys are left to other
tools and ignored here).

Obstacle entries (world frame = ``lwr_link_0``, metres, radians, kilograms)::

    - {type: box, size: [0.2, 0.3, 0.2], position: [-0.85, 0.07, 0.46], mass: 0.3, friction: 0.5}
    - {type: box, size: [0.1, 0.4, 0.4], position: [-0.8, 0.0, 0.5], rpy: [0, 0, 0.3]}   # fixed (no mass)
    - {type: table, size: [0.6, 0.8], height: 0.3, position: [-0.7, 0.0]}
    - {type: floor, height: 0.0}

* ``box``: ``size`` = full extents [m], ``position`` = centre [m], ``rpy`` = roll, pitch,
  yaw [rad] (default 0), ``mass`` [kg] (omitted or 0 = fixed in the world),
  ``friction`` = Coulomb coefficient μ of its contacts with the robot (default 0.5),
  ``stiffness`` [N/m] and ``damping`` [N·s/m] of a compliant contact (default 0 = rigid).
* ``table``: a fixed block standing on z = 0 whose top is at ``height`` [m];
  ``size`` = top extents [x, y], ``position`` = centre of the top in x, y.
* ``floor``: a fixed plane z = ``height`` [m] (something for movable boxes to rest on).

Push entries (a wrench in world axes at the origin of a robot link, for
``start_s`` ≤ t < ``end_s`` of simulated time)::

    - {start_s: 0.5, end_s: 0.7, link: lwr_link_7, force: [0, 0, -20], torque: [0, 0, 0]}
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "ObstacleSpec",
    "PushSpec",
    "Scenario",
    "ScenarioError",
    "check_wrench",
    "load_scenario",
    "parse_obstacles",
    "parse_push_schedule",
]

Vec3 = tuple[float, float, float]

#: Pushes beyond these are refused: they only make the light wrist spin at PyBullet's speed clamp.
MAX_PUSH_FORCE_N = 1000.0
MAX_PUSH_TORQUE_NM = 200.0

_OBSTACLE_KEYS = {
    "box": {"type", "name", "size", "position", "rpy", "mass", "friction", "stiffness", "damping"},
    "table": {"type", "name", "size", "height", "position", "friction"},
    "floor": {"type", "name", "height", "friction"},
}
_PUSH_KEYS = {"start_s", "end_s", "link", "force", "torque"}


class ScenarioError(ValueError):
    """An obstacle, push or scenario file is malformed; the message says which entry and field."""


@dataclass(frozen=True)
class ObstacleSpec:
    """One obstacle, normalised to a box or a plane in the world frame.

    Attributes
    ----------
    kind : {"box", "table", "floor"}
        What was declared (a table is stored as the equivalent fixed box).
    name : str
        Label for logs.
    size : (3,) tuple of float
        Full box extents [m] (unused for a floor).
    position : (3,) tuple of float
        Box centre [m]; for a floor (0, 0, height).
    rpy : (3,) tuple of float
        Box orientation, roll-pitch-yaw about fixed world axes [rad].
    mass : float
        [kg]; 0 = fixed in the world.
    friction : float
        Coulomb coefficient μ of contacts with the robot.
    stiffness, damping : float
        Contact stiffness [N/m] and damping [N·s/m] of a compliant box (a cardboard box
        gives way by millimetres); 0 = PyBullet's rigid contact.
    """

    kind: str
    name: str = ""
    size: Vec3 = (0.1, 0.1, 0.1)
    position: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    mass: float = 0.0
    friction: float = 0.5
    stiffness: float = 0.0
    damping: float = 0.0

    @property
    def fixed(self) -> bool:
        return self.mass == 0.0


@dataclass(frozen=True)
class PushSpec:
    """A wrench applied at the origin of ``link`` for ``start_s`` ≤ t < ``end_s``.

    Attributes
    ----------
    start_s, end_s : float
        Simulated time window [s].
    link : str
        Robot link (URDF name) whose frame origin receives the wrench.
    force : (3,) tuple of float
        Force in world axes [N].
    torque : (3,) tuple of float
        Moment in world axes [Nm].
    """

    start_s: float
    end_s: float
    link: str
    force: Vec3 = (0.0, 0.0, 0.0)
    torque: Vec3 = (0.0, 0.0, 0.0)

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


@dataclass(frozen=True)
class Scenario:
    """Obstacles and pushes of one scenario file."""

    obstacles: tuple[ObstacleSpec, ...] = field(default_factory=tuple)
    push_schedule: tuple[PushSpec, ...] = field(default_factory=tuple)


# ---------------------------------------------------------------------------------------------- helpers
def _load_list(value: str | Sequence[Any] | None, what: str) -> list[Any]:
    """A YAML list from text (empty text = empty list) or an already parsed list."""
    if value is None:
        return []
    if isinstance(value, str):
        if not value.strip():
            return []
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ScenarioError(f"{what}: not valid YAML: {exc}") from exc
        if value is None:
            return []
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)):
        raise ScenarioError(f"{what}: expected a YAML list, got {type(value).__name__}")
    return list(value)


def _number(entry: Mapping[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in entry:
        if default is None:
            raise ScenarioError(f"{where}: missing '{key}'")
        return default
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ScenarioError(f"{where}: '{key}' must be a finite number, got {value!r}")
    return float(value)


def _vector(
    entry: Mapping[str, Any], key: str, where: str, length: int, default: Sequence[float] | None = None
) -> tuple[float, ...]:
    if key not in entry:
        if default is None:
            raise ScenarioError(f"{where}: missing '{key}'")
        return tuple(float(v) for v in default)
    value = entry[key]
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) != length:
        raise ScenarioError(f"{where}: '{key}' must be a list of {length} numbers, got {value!r}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ScenarioError(f"{where}: '{key}' must hold finite numbers, got {value!r}")
        out.append(float(v))
    return tuple(out)


def _check_keys(entry: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")


# ---------------------------------------------------------------------------------------------- obstacles
def parse_obstacles(value: str | Sequence[Any] | None, what: str = "obstacles") -> tuple[ObstacleSpec, ...]:
    """Parse obstacle entries (YAML text or a list of mappings); see the module docstring.

    Raises
    ------
    ScenarioError
        Naming ``what``, the entry index and the bad field.
    """
    out = []
    for i, entry in enumerate(_load_list(value, what)):
        where = f"{what}[{i}]"
        if not isinstance(entry, Mapping):
            raise ScenarioError(f"{where}: expected a mapping, got {entry!r}")
        kind = entry.get("type", "box")
        if kind not in _OBSTACLE_KEYS:
            raise ScenarioError(f"{where}: 'type' must be one of {sorted(_OBSTACLE_KEYS)}, got {kind!r}")
        _check_keys(entry, _OBSTACLE_KEYS[kind], where)
        name = str(entry.get("name", f"{kind}_{i}"))
        friction = _number(entry, "friction", where, 0.5)
        if friction < 0.0:
            raise ScenarioError(f"{where}: 'friction' must be >= 0, got {friction:g}")
        if kind == "floor":
            height = _number(entry, "height", where, 0.0)
            out.append(ObstacleSpec("floor", name, position=(0.0, 0.0, height), friction=friction))
            continue
        if kind == "table":
            sx, sy = _vector(entry, "size", where, 2)
            height = _number(entry, "height", where)
            x, y = _vector(entry, "position", where, 2)
            if min(sx, sy) <= 0.0 or height <= 0.0:
                raise ScenarioError(f"{where}: 'size' and 'height' must be > 0")
            out.append(ObstacleSpec("table", name, (sx, sy, height), (x, y, height / 2.0), friction=friction))
            continue
        size = _vector(entry, "size", where, 3)
        if min(size) <= 0.0:
            raise ScenarioError(f"{where}: 'size' must be > 0 in every axis, got {list(size)}")
        position = _vector(entry, "position", where, 3)
        rpy = _vector(entry, "rpy", where, 3, (0.0, 0.0, 0.0))
        mass = _number(entry, "mass", where, 0.0)
        if mass < 0.0:
            raise ScenarioError(f"{where}: 'mass' must be >= 0 (0 = fixed), got {mass:g}")
        stiffness = _number(entry, "stiffness", where, 0.0)
        damping = _number(entry, "damping", where, 0.0)
        if stiffness < 0.0 or damping < 0.0 or (damping > 0.0 and stiffness == 0.0):
            raise ScenarioError(f"{where}: 'stiffness' and 'damping' must be >= 0, and a damping needs a stiffness")
        out.append(ObstacleSpec("box", name, size, position, rpy, mass, friction, stiffness, damping))
    return tuple(out)


# ---------------------------------------------------------------------------------------------- pushes
def parse_push_schedule(
    value: str | Sequence[Any] | None,
    links: Sequence[str] | None = None,
    what: str = "push_schedule",
) -> tuple[PushSpec, ...]:
    """Parse push entries (YAML text or a list of mappings); see the module docstring.

    Parameters
    ----------
    value : str or list
        The entries.
    links : sequence of str, optional
        Link names that may be pushed; checked when given.
    what : str
        Name used in error messages.

    Raises
    ------
    ScenarioError
        Naming ``what``, the entry index and the bad field.
    """
    out = []
    for i, entry in enumerate(_load_list(value, what)):
        where = f"{what}[{i}]"
        if not isinstance(entry, Mapping):
            raise ScenarioError(f"{where}: expected a mapping, got {entry!r}")
        _check_keys(entry, _PUSH_KEYS, where)
        start = _number(entry, "start_s", where)
        end = _number(entry, "end_s", where)
        if start < 0.0 or end <= start:
            raise ScenarioError(f"{where}: need 0 <= start_s < end_s, got start_s={start:g}, end_s={end:g}")
        link = entry.get("link")
        if not isinstance(link, str) or not link:
            raise ScenarioError(f"{where}: 'link' must name a robot link, got {link!r}")
        if links is not None and link not in links:
            raise ScenarioError(f"{where}: unknown link {link!r}; pushable links are {list(links)}")
        force = _vector(entry, "force", where, 3, (0.0, 0.0, 0.0))
        torque = _vector(entry, "torque", where, 3, (0.0, 0.0, 0.0))
        check_wrench(force, torque, where)
        out.append(PushSpec(start, end, link, force, torque))
    return tuple(out)


def check_wrench(force: Sequence[float], torque: Sequence[float], where: str = "wrench") -> None:
    """Raise :class:`ScenarioError` unless the wrench is finite and within the push limits."""
    if not all(math.isfinite(float(v)) for v in (*force, *torque)):
        raise ScenarioError(f"{where}: force and torque must be finite")
    if math.hypot(*force) > MAX_PUSH_FORCE_N:
        raise ScenarioError(f"{where}: |force| must be <= {MAX_PUSH_FORCE_N:g} N")
    if math.hypot(*torque) > MAX_PUSH_TORQUE_NM:
        raise ScenarioError(f"{where}: |torque| must be <= {MAX_PUSH_TORQUE_NM:g} Nm")


# ---------------------------------------------------------------------------------------------- files
def load_scenario(path: str | Path, links: Sequence[str] | None = None) -> Scenario:
    """Read a scenario file: a YAML mapping with optional ``obstacles`` and ``push_schedule`` lists.

    Raises
    ------
    ScenarioError
        If the file is missing, not YAML, not a mapping, or holds a bad entry.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {str(path)!r}: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} is not valid YAML: {exc}") from exc
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ScenarioError(f"scenario file {str(path)!r} must hold a YAML mapping")
    return Scenario(
        obstacles=parse_obstacles(data.get("obstacles"), f"{path.name}: obstacles"),
        push_schedule=parse_push_schedule(data.get("push_schedule"), links, f"{path.name}: push_schedule"),
    )
