"""A node's parameter schema, declared on the node and enforced at start-up and at run time.

:class:`ParameterSet` declares every :class:`~dcreact_ros.schema.Param` of a
:class:`~dcreact_ros.schema.Schema` with its descriptor (description with unit, range,
constraints, read-only), validates the start-up values (a bad one raises
:class:`~dcreact_ros.schema.ParameterError` naming it), and handles run-time changes the way
ros2/demos' ``set_parameters_callback.py`` does: the on-set callback only validates the whole
batch (rclpy calls on-set callbacks newest first, and a later one may still refuse it), and the
post-set callback, which rclpy calls only once the batch is accepted, applies it. rclpy never
range-checks arrays, so the checks in the schema cover them; checks that need the robot model
run once the node has given it (:meth:`ParameterSet.attach_model`).

Usage::

    self.params = ParameterSet(self, SCHEMA)
    self.model = model_from_parameters(self.params)  # urdf_path, ee_frame, base_frame
    self.params.attach_model(self.model)       # the model-dependent checks, at start-up too
    self.params.on_change(callback)            # callback(changes, values) after an accepted change
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from dcreact_ros.core.model import FrameError, RobotModel
from dcreact_ros.resources import urdf_path
from dcreact_ros.ros.description import wait_for_robot_description
from dcreact_ros.schema import Param, ParameterError, Schema

__all__ = [
    "ParameterError",
    "ParameterSet",
    "descriptor",
    "destroyed_if_init_fails",
    "model_from_parameters",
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


def descriptor(spec: Param) -> ParameterDescriptor:
    """The ROS descriptor of a parameter (what ``ros2 param describe`` shows)."""
    kind = spec.kind
    desc = ParameterDescriptor(
        name=spec.name,
        type=_KINDS[kind],
        description=spec.full_description,
        additional_constraints=spec.constraint_text(),
        read_only=spec.read_only,
    )
    lo = -math.inf if spec.min is None else float(spec.min)
    hi = math.inf if spec.max is None else float(spec.max)
    # rclpy checks scalar ranges itself; the open-ended sides are left to Param.validate().
    if kind is float and spec.min is not None and spec.max is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    if kind is int and spec.min is not None and spec.max is not None:
        desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return desc


Listener = Callable[[dict[str, Any], dict[str, Any]], None]


class ParameterSet:
    """The validated parameters of one node.

    Parameters
    ----------
    node : rclpy.node.Node
        Node to declare on.
    schema : Schema
        Its parameters and cross-field rule.

    Raises
    ------
    ParameterError
        At construction, if a start-up value (default, ``-p`` or params file) is invalid.
    """

    def __init__(self, node: Node, schema: Schema) -> None:
        self._node = node
        self.schema = schema
        self._model: RobotModel | None = None
        self._listeners: list[Listener] = []
        # Run-time changes of these parameters asked for and accepted: rclpy itself refuses some
        # (read-only, scalar ranges, types) before our callback runs, so refusals are counted as the
        # difference, from its pre- and post-set hooks.
        self._changes_asked = 0
        self._changes_accepted = 0
        values: dict[str, Any] = {}
        for spec in schema:
            # Numbers are declared with dynamic typing so that `1000` in YAML is accepted for a
            # double; validate() enforces the type instead (with the parameter's name in the error).
            desc = descriptor(spec)
            # An empty array has no type for rclpy (it infers a byte array from []; a params file's [] arrives
            # with no value at all): typing is left to validate() too, and "no value" means the empty default.
            empty = isinstance(spec.default, (list, tuple)) and not spec.default
            if spec.kind in (float, "float[]") or empty:
                desc.dynamic_typing = True
            try:
                param = node.declare_parameter(spec.name, spec.default, desc)
            except Exception as exc:  # rclpy's own type/range errors at declaration
                raise ParameterError(f"parameter '{spec.name}': {exc}") from exc
            values[spec.name] = [] if empty and param.value is None else param.value
        self._values = schema.validate(values, None, partial=False)
        node.add_pre_set_parameters_callback(self._count_asked)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def attach_model(self, model: RobotModel) -> None:
        """Give the robot model to the checks that need it, and run them on the start-up values.

        Raises
        ------
        ParameterError
            If a start-up value is invalid for this robot (e.g. an unknown frame).
        """
        self.schema.validate(self._values, model, partial=False)
        self._model = model

    @property
    def model(self) -> RobotModel | None:
        return self._model

    @property
    def refused(self) -> int:
        """Run-time changes refused, by rclpy or by our checks (the reason is in the SetParametersResult)."""
        return self._changes_asked - self._changes_accepted

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def get(self, name: str, default: Any = None) -> Any:
        """The value of ``name``, or ``default`` if the schema has no such parameter."""
        return self._values.get(name, default)

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)

    def spec(self, name: str) -> Param:
        return self.schema[name]

    def on_change(self, callback: Listener) -> None:
        """Call ``callback(changes, values)`` once a run-time change has been accepted (post-set).

        ``changes`` holds the changed parameters, ``values`` every parameter, both validated.
        """
        self._listeners.append(callback)

    # ------------------------------------------------------------------ rclpy callbacks
    def _count_asked(self, params: list[Parameter]) -> list[Parameter]:
        if any(p.name in self.schema for p in params):
            self._changes_asked += 1
        return params

    def _candidate(self, params: list[Parameter]) -> tuple[dict[str, Any], dict[str, Any]]:
        """(every value with the batch applied, the batch) for the schema's parameters; raises ParameterError."""
        changes: dict[str, Any] = {}
        for param in params:
            if param.name not in self.schema:
                continue  # e.g. use_sim_time, handled by rclpy
            if self.schema[param.name].read_only:
                raise ParameterError(f"parameter '{param.name}' is read-only")
            changes[param.name] = param.value
        if not changes:
            return self._values, {}
        candidate = self.schema.validate({**self._values, **changes}, self._model, partial=False)
        return candidate, {name: candidate[name] for name in changes}

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        # Validation only: nothing changes until the post-set callback.
        try:
            self._candidate(params)
        except ParameterError as exc:
            self._node.get_logger().warning(f"refused parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        if not any(p.name in self.schema for p in params):
            return
        self._changes_accepted += 1
        values, changes = self._candidate(params)  # validated in _on_set: cannot fail now
        if not changes:
            return
        self._values = values
        for listener in self._listeners:
            listener(changes, values)


def model_from_parameters(values: Mapping[str, Any] | ParameterSet, node: Node | None = None) -> RobotModel:
    """The robot model of a node's parameters: its URDF, ``ee_frame`` and ``base_frame``.

    The URDF is the text on ``robot_description_topic`` when the schema has that parameter and it is
    set (waited for with :func:`dcreact_ros.ros.description.wait_for_robot_description`, up to
    ``robot_description_timeout_s``), else the file ``urdf_path``.

    Parameters
    ----------
    values : mapping or ParameterSet
        The node's validated parameters (its schema declares them with
        :func:`dcreact_ros.schema.robot_model_params`, and optionally
        :func:`dcreact_ros.schema.robot_description_params`): ``urdf_path`` ('' = the package's URDF),
        ``ee_frame`` and ``base_frame`` ('' = the URDF's root link).
    node : rclpy.node.Node, optional
        The node, needed only to wait for a description topic.

    Returns
    -------
    RobotModel
        The model, with that end-effector and base frame.

    Raises
    ------
    ParameterError
        Naming the parameter: ``urdf_path`` (or ``robot_description_topic``) if the URDF cannot be
        had or loaded, ``ee_frame`` or ``base_frame`` (with the URDF's frames) if the frame is not usable.
    """
    ee_frame, base_frame = values["ee_frame"], values["base_frame"]
    topic = values.get("robot_description_topic", "")
    source = "robot_description_topic" if topic else "urdf_path"
    try:
        if topic:
            if node is None:
                raise ValueError("a node is needed to wait for the description")
            text = wait_for_robot_description(node, topic, values["robot_description_timeout_s"])
            return RobotModel.from_urdf_text(text, ee_frame=ee_frame, base_frame=base_frame, source=topic)
        path = values["urdf_path"] or urdf_path()
        return RobotModel.from_urdf(path, ee_frame=ee_frame, base_frame=base_frame)
    except FrameError as exc:
        raise ParameterError(f"parameter '{exc.role}': {exc}") from exc
    except ParameterError:
        raise
    except ValueError as exc:
        raise ParameterError(f"parameter '{source}': {exc}") from exc
