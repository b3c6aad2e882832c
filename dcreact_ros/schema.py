"""Parameter schemas, ROS-free: one per node, the single source of its parameters and their defaults.

A :class:`Param` is one parameter: name, default (which fixes its type), unit, description,
range, array length, choices and whether it is read-only. A :class:`Schema` is a node's list of
them plus the node's cross-field rule, which may need the robot model (a frame must exist in the
URDF, say). ``dcreact_ros.ros.params.ParameterSet`` declares a schema on a node and enforces it at
start-up and at run time; ``config/dcreact.yaml`` is generated from the schemas
(:func:`defaults_yaml`, ``dcreact info --write-config``) and a test keeps the two identical.

Usage::

    SCHEMA = Schema("momentum_observer", [
        Param("gains", [50.0] * 7, "observer gain K_o per joint", unit="1/s", min=0.0, exclusive_min=True, length=7),
    ], check=_rules)
    values = SCHEMA.validate({"gains": [40.0] * 7})   # every parameter, validated (defaults filled in)
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dcreact_ros.core.model import DEFAULT_EE_FRAME
from dcreact_ros.cpu_latency import NO_LIMIT_US

__all__ = [
    "Param",
    "ParameterError",
    "Schema",
    "base_frame_param",
    "cpu_latency_param",
    "defaults_yaml",
    "ee_frame_param",
    "idle_poll_param",
    "realtime_priority_param",
    "robot_description_params",
    "robot_model_params",
    "urdf_path_param",
]


#: The kind of an array of each item type.
_ARRAY_KINDS = {bool: "bool[]", float: "float[]", int: "int[]", str: "str[]"}


class ParameterError(ValueError):
    """A parameter value is invalid; the message names the parameter."""


@dataclass(frozen=True)
class Param:
    """Specification of one parameter.

    Parameters
    ----------
    name : str
        Parameter name.
    default : bool, int, float, str or a list of one of these
        Default value; fixes the type (a float list is a ``double[]``).
    description : str
        What it is (without the unit).
    unit : str
        SI unit of the value ('' for none, '1' for a ratio).
    min, max : float, optional
        Bounds, inclusive unless ``exclusive_min``/``exclusive_max``; for arrays they
        apply to every element.
    length : int, optional
        Required array length.
    min_length : int, optional
        Smallest array length (for variable-length arrays).
    choices : sequence of str, optional
        Allowed values of a string (or of every element of a string array).
    read_only : bool
        Fixed after start-up.
    item : type, optional
        Element type (``str``, ``float``, ``int`` or ``bool``) of an array whose default is empty, which
        leaves the type unknown otherwise.
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    exclusive_min: bool = False
    exclusive_max: bool = False
    length: int | None = None
    min_length: int | None = None
    choices: Sequence[str] | None = None
    read_only: bool = False
    item: type | None = None

    @property
    def kind(self) -> Any:
        """The type: ``bool``, ``int``, ``float``, ``str``, or ``"float[]"``, ``"int[]"``, ``"str[]"``, ``"bool[]"``."""
        d = self.default
        if isinstance(d, bool):
            return bool
        if isinstance(d, int):
            return int
        if isinstance(d, float):
            return float
        if isinstance(d, str):
            return str
        if isinstance(d, (list, tuple)):
            if not d:
                if self.item not in _ARRAY_KINDS:
                    raise TypeError(f"parameter {self.name}: an empty default needs its item type")
                return _ARRAY_KINDS[self.item]
            first = d[0]
            if isinstance(first, bool):
                return "bool[]"
            if isinstance(first, float):
                return "float[]"
            if isinstance(first, int):
                return "int[]"
            if isinstance(first, str):
                return "str[]"
        raise TypeError(f"parameter {self.name}: unsupported default {d!r}")

    @property
    def full_description(self) -> str:
        """The description with the unit, as ``ros2 param describe`` shows it."""
        return f"{self.description} [{self.unit}]" if self.unit else self.description

    def constraint_text(self) -> str:
        parts = []
        if self.length is not None:
            parts.append(f"exactly {self.length} values")
        if self.min_length is not None:
            parts.append(f"at least {self.min_length} values")
        if self.min is not None:
            parts.append(("> " if self.exclusive_min else ">= ") + f"{self.min:g}")
        if self.max is not None:
            parts.append(("< " if self.exclusive_max else "<= ") + f"{self.max:g}")
        if self.choices:
            parts.append("one of " + ", ".join(self.choices))
        if self.read_only:
            parts.append("read-only")
        return "; ".join(parts)

    def validate(self, value: Any) -> Any:
        """Return the value converted (float arrays as read-only numpy arrays) or raise ParameterError."""
        kind = self.kind
        name = self.name
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ParameterError(f"parameter '{name}' must be a number, got {value!r}")
            value = float(value)
            self._check_range(value, name)
            return value
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ParameterError(f"parameter '{name}' must be an integer, got {value!r}")
            self._check_range(int(value), name)
            return int(value)
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f"parameter '{name}' must be true or false, got {value!r}")
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ParameterError(f"parameter '{name}' must be a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ParameterError(f"parameter '{name}' must be one of {list(self.choices)}, got {value!r}")
            return value
        # Arrays.
        if isinstance(value, (str, bytes)):
            raise ParameterError(f"parameter '{name}' must be an array, got {value!r}")
        try:
            values = list(value)
        except TypeError:
            raise ParameterError(f"parameter '{name}' must be an array, got {value!r}") from None
        if self.length is not None and len(values) != self.length:
            raise ParameterError(f"parameter '{name}' must have {self.length} values, got {len(values)}")
        if self.min_length is not None and len(values) < self.min_length:
            raise ParameterError(f"parameter '{name}' must have at least {self.min_length} values, got {len(values)}")
        if kind == "float[]":
            if any(isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) for v in values):
                raise ParameterError(f"parameter '{name}' must be an array of numbers, got {values!r}")
            arr = np.array(values, dtype=float)
            for i, v in enumerate(arr):
                self._check_range(float(v), f"{name}[{i}]")
            arr.setflags(write=False)
            return arr
        if kind == "str[]":
            if any(not isinstance(v, str) for v in values):
                raise ParameterError(f"parameter '{name}' must be an array of strings, got {values!r}")
            if self.choices:
                bad = [v for v in values if v not in self.choices]
                if bad:
                    raise ParameterError(f"parameter '{name}': {bad} not in {list(self.choices)}")
            return list(values)
        if kind == "int[]":
            if any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in values):
                raise ParameterError(f"parameter '{name}' must be an array of integers, got {values!r}")
            for i, v in enumerate(values):
                self._check_range(int(v), f"{name}[{i}]")
            return [int(v) for v in values]
        if any(not isinstance(v, bool) for v in values):
            raise ParameterError(f"parameter '{name}' must be an array of true/false, got {values!r}")
        return list(values)

    def _check_range(self, value: float, label: str) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"parameter '{label}' must be finite, got {value}")
        if self.min is not None and (value <= self.min if self.exclusive_min else value < self.min):
            op = ">" if self.exclusive_min else ">="
            raise ParameterError(f"parameter '{label}' must be {op} {self.min:g}, got {value:g}")
        if self.max is not None and (value >= self.max if self.exclusive_max else value > self.max):
            op = "<" if self.exclusive_max else "<="
            raise ParameterError(f"parameter '{label}' must be {op} {self.max:g}, got {value:g}")


#: A node's cross-field rule: ``check(values, model)`` raises ParameterError when the combination is
#: invalid. ``model`` is the node's RobotModel once it is loaded, else None (rules that need it then wait).
CrossCheck = Callable[[Mapping[str, Any], Any], None]


class Schema:
    """The parameters of one node and its cross-field rule.

    Parameters
    ----------
    node_name : str
        The node's default name (its block in ``config/dcreact.yaml``).
    params : sequence of Param
        Its parameters, in the order they are documented.
    check : callable, optional
        Cross-field rule, see :data:`CrossCheck`.
    title : str
        One line about the node, the comment above its block in the generated YAML.
    """

    def __init__(
        self, node_name: str, params: Sequence[Param], check: CrossCheck | None = None, title: str = ""
    ) -> None:
        names = [p.name for p in params]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"schema {node_name}: parameters declared twice: {duplicates}")
        self.node_name = node_name
        self.params: tuple[Param, ...] = tuple(params)
        self.check = check
        self.title = title
        self._by_name = {p.name: p for p in params}

    def __getitem__(self, name: str) -> Param:
        return self._by_name[name]

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __iter__(self):
        return iter(self.params)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def settable(self) -> tuple[Param, ...]:
        """The parameters that can be changed while the node runs."""
        return tuple(p for p in self.params if not p.read_only)

    def defaults(self) -> dict[str, Any]:
        """Every parameter at its default (validated: float arrays as numpy arrays)."""
        return {p.name: p.validate(p.default) for p in self.params}

    def validate(self, values: Mapping[str, Any], model: Any = None, *, partial: bool = True) -> dict[str, Any]:
        """Validate ``values`` (with the defaults for the names not given) and the cross-field rule.

        Parameters
        ----------
        values : mapping
            Parameter name → value. Unknown names raise ParameterError.
        model : RobotModel, optional
            For the rules that need the robot (e.g. frame names).
        partial : bool
            Fill in the defaults of missing names; with False every parameter must be given.

        Returns
        -------
        dict
            Every parameter, validated.
        """
        unknown = sorted(set(values) - set(self._by_name))
        if unknown:
            raise ParameterError(f"{self.node_name} has no parameter {', '.join(map(repr, unknown))}")
        out: dict[str, Any] = {}
        for p in self.params:
            if p.name in values:
                out[p.name] = p.validate(values[p.name])
            elif partial:
                out[p.name] = p.validate(p.default)
            else:
                raise ParameterError(f"parameter '{p.name}' is missing")
        if self.check is not None:
            self.check(out, model)
        return out

    def yaml_block(self, width: int = 110) -> str:
        """This node's block of ``config/dcreact.yaml``: every default, with its description and unit."""
        lines = []
        if self.title:
            lines += [f"# {line}" for line in textwrap.wrap(self.title, width - 2)]
        lines += [f"{self.node_name}:", "  ros__parameters:"]
        for p in self.params:
            text = p.full_description + (" (read-only)" if p.read_only else "")
            lines += [f"    # {line}" for line in textwrap.wrap(text, width - 6)]
            lines.append(f"    {p.name}: {_yaml_value(p.default)}")
        return "\n".join(lines) + "\n"


def _yaml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return "''" if value == "" else "'" + value.replace("'", "''") + "'"
    return "[" + ", ".join(_yaml_value(v) for v in value) + "]"


def defaults_yaml(schemas: Iterable[Schema]) -> str:
    """The text of ``config/dcreact.yaml``, generated from the node schemas."""
    header = (
        "# Default parameters of the dcreact_ros nodes (standard ros__parameters form, one block per node).\n"
        "# Generated from the node schemas by `dcreact info --write-config`; do not edit by hand (a test\n"
        "# compares it with the schemas). Units in brackets.\n"
    )
    return header + "".join("\n" + schema.yaml_block() for schema in schemas)


def built_config_check(
    node_name: str, build: Callable[[Mapping[str, Any]], Any], with_model: Callable[[Any, Any], None] | None = None
) -> CrossCheck:
    """The usual cross-field rule: build the core's configuration from the values, so that the core's own
    checks name what is wrong, and with the model run ``with_model(model, config)`` too."""

    def check(values: Mapping[str, Any], model: Any) -> None:
        try:
            config = build(values)
            if model is not None and with_model is not None:
                with_model(model, config)
        except ValueError as exc:
            raise ParameterError(f"{node_name} parameters: {exc}") from exc

    return check


def diagnostics_rate_param(default: float) -> Param:
    """The read-only ``diagnostics_rate_hz`` of every node with a status on /diagnostics."""
    return Param(
        "diagnostics_rate_hz",
        default,
        "rate of the /diagnostics status (wall time)",
        unit="Hz",
        min=0.1,
        max=100.0,
        read_only=True,
    )


def realtime_priority_param() -> Param:
    """The ``realtime_priority`` parameter of the nodes of the 1 kHz loop (lwr_sim, reaction_controller)."""
    return Param(
        "realtime_priority",
        0,
        "SCHED_FIFO priority of the node's spin loop and its DDS threads (1-99; needs root or an rtprio limit), "
        "so that the 1 kHz loop pre-empts everything else on the machine; the node is built and ended under "
        "the default scheduling; 0 = default scheduling",
        min=0,
        max=99,
        read_only=True,
    )


def cpu_latency_param() -> Param:
    """The ``cpu_latency_us`` parameter of the nodes of the 1 kHz loop (lwr_sim, reaction_controller)."""
    return Param(
        "cpu_latency_us",
        -1,
        "while the node spins, hold Linux's CPU latency limit (PM QoS, /dev/cpu_dma_latency) at this value: 0 "
        "keeps idle CPUs polling instead of halting, so that every wake-up of the loop runs on a warm CPU; "
        "machine-wide while held, released when the loop ends; costs power; needs write access to the device "
        "(root), else refused with a log line; -1 = leave the limit alone",
        unit="µs",
        min=-1,
        max=NO_LIMIT_US,
        read_only=True,
    )


def idle_poll_param() -> Param:
    """The ``idle_poll`` parameter of the nodes of the 1 kHz loop (lwr_sim, reaction_controller)."""
    return Param(
        "idle_poll",
        False,
        "while the node spins, keep a busy process under SCHED_IDLE on each CPU, so that idle CPUs never halt and "
        "every wake-up of the loop runs on a warm CPU, without root (what cpu_latency_us 0 does with it); a poller "
        "gets a CPU only when nothing else wants it (a share of weight 3 against 1024) and a waking process "
        "pre-empts it; every CPU shows 100 % busy and costs power while held; one node of a machine asking is enough",
        read_only=True,
    )


def urdf_path_param(what: str = "the robot") -> Param:
    """The read-only ``urdf_path`` parameter of the nodes that load the robot model."""
    return Param("urdf_path", "", f"URDF of {what}; '' = the package's urdf/lwr4plus.urdf", read_only=True)


def ee_frame_param() -> Param:
    """The read-only ``ee_frame`` parameter of the nodes that load the robot model."""
    return Param(
        "ee_frame",
        DEFAULT_EE_FRAME,
        "URDF frame of the end effector: the frame the reaction moves, the observer's wrench is at and the "
        "impedance targets; must be a frame of the URDF",
        read_only=True,
    )


def base_frame_param() -> Param:
    """The read-only ``base_frame`` parameter of the nodes that load the robot model."""
    return Param(
        "base_frame",
        "",
        "URDF frame whose axes poses, wrenches and directions are given in; '' = the URDF's root link. It must "
        "be the root link or a frame fixed to it with no offset",
        read_only=True,
    )


def robot_model_params(what: str = "the robot") -> list[Param]:
    """``urdf_path``, ``ee_frame`` and ``base_frame``: what every node that loads the robot model declares."""
    return [urdf_path_param(what), ee_frame_param(), base_frame_param()]


def robot_description_params() -> list[Param]:
    """``robot_description_topic`` and ``robot_description_timeout_s``: the model from a latched URDF topic."""
    return [
        Param(
            "robot_description_topic",
            "",
            "latched std_msgs/String topic to take the URDF from at start-up (robot_state_publisher's "
            "'/robot_description'); '' = load urdf_path",
            read_only=True,
        ),
        Param(
            "robot_description_timeout_s",
            10.0,
            "how long to wait at start-up for the URDF on robot_description_topic before giving up",
            unit="s",
            min=0.0,
            exclusive_min=True,
            max=3600.0,
            read_only=True,
        ),
    ]
