"""Declared, described and validated ROS parameters, in one place per node.

Each node lists its parameters as :class:`Param` specs (type from the default,
description with units, range, array length, choices, read-only) and may add
one cross-field rule. :class:`ParameterSet` declares them with descriptors,
validates the start-up values (a bad one raises :class:`ParameterError` naming
it) and validates every run-time change, refusing it with a
``SetParametersResult`` that gives the reason. rclpy never range-checks arrays,
so the checks here cover them.

Usage::

    SPECS = [Param("gains", [25.0] * 7, "observer gain K_o per joint [1/s]", min=0.0, exclusive_min=True,
                   length=7), ...]
    self.params = ParameterSet(self, SPECS, cross_check=_rules)
    k_o = self.params["gains"]          # validated value (numpy array for float arrays)
    self.params.on_change(callback)     # called with the dict of accepted changes
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from dcreact_ros.core.model import RobotModel
from dcreact_ros.resources import urdf_path

__all__ = [
    "REALTIME_PRIORITY",
    "Param",
    "ParameterError",
    "ParameterSet",
    "destroyed_if_init_fails",
    "model_from_parameter",
]


def destroyed_if_init_fails(init: Callable[..., None]) -> Callable[..., None]:
    """Decorate a Node's ``__init__``: if it raises (a bad parameter, say), destroy the half-built node.

    Otherwise the node stays in its context's graph until the context ends, publishing nothing; in a
    process that goes on (in-process tests, composition) others would see a second node of the name.
    """

    @functools.wraps(init)
    def wrapper(self: Node, *args: Any, **kwargs: Any) -> None:
        try:
            init(self, *args, **kwargs)
        except BaseException:
            if hasattr(self, "_type_description_service"):  # the last thing Node.__init__ creates
                self.destroy_node()
            raise

    return wrapper


class ParameterError(ValueError):
    """A parameter value is invalid; the message names the parameter."""


_KINDS = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
    "float[]": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "int[]": ParameterType.PARAMETER_INTEGER_ARRAY,
    "str[]": ParameterType.PARAMETER_STRING_ARRAY,
    "bool[]": ParameterType.PARAMETER_BOOL_ARRAY,
}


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
        What it is, with units.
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
    """

    name: str
    default: Any
    description: str
    min: float | None = None
    max: float | None = None
    exclusive_min: bool = False
    exclusive_max: bool = False
    length: int | None = None
    min_length: int | None = None
    choices: Sequence[str] | None = None
    read_only: bool = False

    @property
    def kind(self) -> Any:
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
                raise TypeError(f"parameter {self.name}: an empty default leaves the type unknown")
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
        return "; ".join(parts)

    def descriptor(self) -> ParameterDescriptor:
        kind = self.kind
        desc = ParameterDescriptor(
            name=self.name,
            type=_KINDS[kind],
            description=self.description,
            additional_constraints=self.constraint_text(),
            read_only=self.read_only,
        )
        lo = -math.inf if self.min is None else float(self.min)
        hi = math.inf if self.max is None else float(self.max)
        # rclpy checks scalar ranges itself; the open-ended sides are left to validate().
        if kind is float and self.min is not None and self.max is not None:
            desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        if kind is int and self.min is not None and self.max is not None:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        return desc

    def validate(self, value: Any) -> Any:
        """Return the value converted (float arrays as numpy arrays) or raise ParameterError."""
        kind = self.kind
        name = self.name
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"parameter '{name}' must be a number, got {value!r}")
            value = float(value)
            self._check_range(value, name)
            return value
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f"parameter '{name}' must be an integer, got {value!r}")
            self._check_range(value, name)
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
        return [bool(v) for v in values]

    def _check_range(self, value: float, label: str) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"parameter '{label}' must be finite, got {value}")
        if self.min is not None and (value <= self.min if self.exclusive_min else value < self.min):
            op = ">" if self.exclusive_min else ">="
            raise ParameterError(f"parameter '{label}' must be {op} {self.min:g}, got {value:g}")
        if self.max is not None and (value >= self.max if self.exclusive_max else value > self.max):
            op = "<" if self.exclusive_max else "<="
            raise ParameterError(f"parameter '{label}' must be {op} {self.max:g}, got {value:g}")


CrossCheck = Callable[[Mapping[str, Any]], None]


class ParameterSet:
    """The validated parameters of one node.

    Parameters
    ----------
    node : rclpy.node.Node
        Node to declare on.
    specs : sequence of Param
        Its parameters.
    cross_check : callable, optional
        Rule over the whole validated set (a mapping of name → value); raises
        :class:`ParameterError` when the combination is invalid.

    Raises
    ------
    ParameterError
        At construction, if a start-up value (default, ``-p`` or params file) is invalid.
    """

    def __init__(self, node: Node, specs: Sequence[Param], cross_check: CrossCheck | None = None) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._cross_check = cross_check
        self._listeners: list[Callable[[dict[str, Any]], None]] = []
        # Run-time changes of these parameters asked for and accepted: rclpy itself refuses some
        # (read-only, scalar ranges, types) before our callback runs, so refusals are counted as the
        # difference, from its pre- and post-set hooks.
        self._changes_asked = 0
        self._changes_accepted = 0
        values: dict[str, Any] = {}
        for spec in specs:
            # Numbers are declared with dynamic typing so that `1000` in YAML is accepted for a
            # double; validate() enforces the type instead (with the parameter's name in the error).
            descriptor = spec.descriptor()
            if spec.kind in (float, "float[]"):
                descriptor.dynamic_typing = True
            try:
                param = node.declare_parameter(spec.name, spec.default, descriptor)
            except Exception as exc:  # rclpy's own type/range errors at declaration
                raise ParameterError(f"parameter '{spec.name}': {exc}") from exc
            values[spec.name] = spec.validate(param.value)
        if cross_check is not None:
            cross_check(values)
        self._values = values
        node.add_pre_set_parameters_callback(self._count_asked)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._count_accepted)

    @property
    def refused(self) -> int:
        """Run-time changes refused, by rclpy or by our checks (the reason is in the SetParametersResult)."""
        return self._changes_asked - self._changes_accepted

    def _count_asked(self, params: list[Parameter]) -> list[Parameter]:
        if any(p.name in self._specs for p in params):
            self._changes_asked += 1
        return params

    def _count_accepted(self, params: list[Parameter]) -> None:
        if any(p.name in self._specs for p in params):
            self._changes_accepted += 1

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)

    def spec(self, name: str) -> Param:
        return self._specs[name]

    def on_change(self, callback: Callable[[dict[str, Any]], None]) -> None:
        """Call ``callback(changes)`` after run-time changes have been accepted."""
        self._listeners.append(callback)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        candidate = dict(self._values)
        changes: dict[str, Any] = {}
        try:
            for param in params:
                spec = self._specs.get(param.name)
                if spec is None:
                    continue  # e.g. use_sim_time, handled by rclpy
                if spec.read_only:
                    raise ParameterError(f"parameter '{param.name}' is read-only")
                value = spec.validate(param.value)
                candidate[param.name] = value
                changes[param.name] = value
            if changes and self._cross_check is not None:
                self._cross_check(candidate)
        except ParameterError as exc:
            self._node.get_logger().warning(f"refused parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self._values = candidate
        for listener in self._listeners:
            listener(changes)
        return SetParametersResult(successful=True)


#: The nodes of the 1 kHz loop (lwr_sim, reaction_controller) can run their threads under SCHED_FIFO.
REALTIME_PRIORITY = Param(
    "realtime_priority",
    0,
    "SCHED_FIFO priority of the node's threads (1-99; needs root or an rtprio limit), so that the 1 kHz "
    "loop pre-empts everything else on the machine; 0 = default scheduling",
    min=0,
    max=99,
    read_only=True,
)


def model_from_parameter(path: str) -> RobotModel:
    """The robot model of a node's ``urdf_path`` parameter ('' = the package's URDF).

    Raises
    ------
    ParameterError
        Naming the parameter, if the URDF cannot be loaded as a 7-joint arm.
    """
    try:
        return RobotModel.from_urdf(path or urdf_path())
    except ValueError as exc:
        raise ParameterError(f"parameter 'urdf_path': {exc}") from exc
