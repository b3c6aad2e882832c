"""The torque command's two formats, ROS-free: what ``reaction_controller`` publishes and ``lwr_sim`` takes.

* ``joint_state``: sensor_msgs/JointState, the interface's ``/torque_command``: joint names and
  ``effort``, stamped with the state the command answers. A reader matches it by name, and lockstep
  by stamp; the LWR's (and lwr_sim's) watchdog holds the arm when commands stop.
* ``float64_multiarray``: std_msgs/Float64MultiArray, ``data`` = the torques in the order of
  ``command_joints``, no names, no stamp: the commands of ros2_control's effort
  ``forward_command_controller`` (``/<controller>/commands``). That controller applies the last
  command it got until the next one, for ever: a silent publisher does not stop the arm.

Both carry the torque on top of the hardware's gravity compensation. The order of a command is given
by ``command_joints``, a permutation of the URDF's actuated joints ([] = their URDF order).

Layout of a Float64MultiArray (XCDR1 little endian, alignment relative to the payload after the
4-byte encapsulation header, as in :mod:`dcreact_ros.joint_state`)::

    encapsulation       00 01 00 00
    layout.dim          uint32 count, then per dimension: string label, uint32 size, uint32 stride
    layout.data_offset  uint32
    data                uint32 count, then doubles (8-aligned)
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dcreact_ros.gate import Admitted
from dcreact_ros.joint_state import (
    _ENCAPSULATION,
    _U32,
    CdrError,
    JointStateCodec,
    RejectCounter,
    _align,
    _cdr_payload,
    _read_doubles,
    _read_string,
    _read_u32,
)
from dcreact_ros.schema import Param, ParameterError

__all__ = [
    "COMMAND_FORMATS",
    "ArrayCommandGate",
    "CommandEncoder",
    "check_command_joints",
    "command_order",
    "command_params",
    "decode_float64_array",
    "encode_float64_array",
]

#: ``joint_state`` (the interface's stamped JointState) or ``float64_multiarray`` (ros2_control's).
COMMAND_FORMATS = ("joint_state", "float64_multiarray")

_MAX_DIMS = 64


def command_order(joint_names: Sequence[str], command_joints: Sequence[str]) -> np.ndarray:
    """Where each entry of a command comes from: ``command = tau[order]`` for ``tau`` in ``joint_names`` order.

    Parameters
    ----------
    joint_names : sequence of str
        The robot's actuated joints, in model (URDF) order.
    command_joints : sequence of str
        The command's order: a permutation of ``joint_names``; empty = ``joint_names`` itself.

    Raises
    ------
    ValueError
        Unless ``command_joints`` is empty or a permutation of ``joint_names``, saying what is wrong.
    """
    joint_names = list(joint_names)
    if not command_joints:
        return np.arange(len(joint_names))
    command_joints = list(command_joints)
    counts = Counter(command_joints)
    problems = []
    missing = [name for name in joint_names if name not in counts]
    unknown = [name for name in command_joints if name not in joint_names]
    twice = sorted(name for name, count in counts.items() if count > 1)
    for label, names in (("missing", missing), ("not a joint of the URDF", unknown), ("given twice", twice)):
        if names:
            problems.append(f"{label}: {names}")
    if problems:
        raise ValueError(
            f"must be a permutation of the URDF's actuated joints {joint_names} ([] = that order); "
            + "; ".join(problems)
        )
    return np.array([joint_names.index(name) for name in command_joints], dtype=np.intp)


def command_params(format_description: str, joints_description: str) -> list[Param]:
    """The read-only ``command_format``, ``command_topic`` and ``command_joints`` of a node.

    Read-only: they fix the publisher's or the subscription's type and topic.
    """
    return [
        Param("command_format", COMMAND_FORMATS[0], format_description, choices=COMMAND_FORMATS, read_only=True),
        Param(
            "command_topic",
            "torque_command",
            "topic of the torque command, e.g. /effort_controller/commands (a relative name is resolved in the "
            "node's namespace)",
            read_only=True,
        ),
        Param("command_joints", [], joints_description, item=str, read_only=True),
    ]


def check_command_joints(values: Mapping[str, Any], model: Any) -> None:
    """The cross-field rule of ``command_joints``: a permutation of the model's joints (once the model is known).

    Raises
    ------
    ParameterError
        Naming ``command_joints``.
    """
    if model is None:
        return
    try:
        command_order(model.joint_names, values["command_joints"])
    except ValueError as exc:
        raise ParameterError(f"parameter 'command_joints' {exc}") from exc


# ---------------------------------------------------------------------------------------------- Float64MultiArray
def encode_float64_array(values: np.ndarray) -> bytes:
    """A serialized std_msgs/Float64MultiArray with an empty layout and ``data`` = ``values``."""
    # Payload: dim count (0), data_offset (0), data count at 8; the doubles 8-aligned after it.
    count = len(values)
    header = _ENCAPSULATION + _U32.pack(0) + _U32.pack(0) + _U32.pack(count)
    pad = b"\x00" * (_align(12, 8) - 12) if count else b""
    return header + pad + np.ascontiguousarray(values, dtype="<f8").tobytes()


def decode_float64_array(data: bytes | memoryview) -> np.ndarray:
    """``data`` of a serialized std_msgs/Float64MultiArray (its layout is read past, not used); raises
    :class:`~dcreact_ros.joint_state.CdrError` unless the bytes are one, in little-endian CDR."""
    buf = _cdr_payload(data, 16)
    base = 4
    dims = _read_u32(buf, base)
    if dims > _MAX_DIMS:
        raise CdrError("bad dimension count")
    pos = base + 4
    for _ in range(dims):
        _, pos = _read_string(buf, pos, base)  # label
        pos = base + _align(pos - base, 4) + 8  # size, stride
    pos = base + _align(pos - base, 4)
    _read_u32(buf, pos)  # data_offset
    values, _ = _read_doubles(buf, pos + 4, base)
    return values


class CommandEncoder:
    """Serializes torque commands, given in model joint order, in one of :data:`COMMAND_FORMATS`.

    Parameters
    ----------
    command_format : str
        ``joint_state`` or ``float64_multiarray``.
    joint_names : sequence of str
        The robot's joints in model order (the order of the torques given to :meth:`encode`).
    command_joints : sequence of str
        The order of the command (see :func:`command_order`); empty = ``joint_names``.
    """

    def __init__(self, command_format: str, joint_names: Sequence[str], command_joints: Sequence[str] = ()) -> None:
        if command_format not in COMMAND_FORMATS:
            raise ValueError(f"unknown command format {command_format!r}; choose one of {', '.join(COMMAND_FORMATS)}")
        self.command_format = command_format
        self.order = command_order(joint_names, command_joints)
        # The URDF's order needs no reindexing: no copy of the torque at 1 kHz then.
        self._reorder = not np.array_equal(self.order, np.arange(len(self.order)))
        self.names = tuple(joint_names[i] for i in self.order)
        self._codec = JointStateCodec(self.names) if self.stamped else None

    @property
    def stamped(self) -> bool:
        """Whether the command carries names and the stamp of the state it answers (``joint_state``)."""
        return self.command_format == "joint_state"

    def encode(self, stamp_ns: int, tau: np.ndarray) -> bytes:
        """The serialized command for ``tau`` [Nm, model order], answering the state stamped ``stamp_ns``
        (``float64_multiarray`` has no stamp)."""
        values = np.asarray(tau, dtype=float)
        if self._reorder:
            values = values[self.order]
        if self._codec is not None:
            return self._codec.encode(stamp_ns, effort=values)
        return encode_float64_array(values)


class ArrayCommandGate:
    """Decodes and validates Float64MultiArray torque commands, in model joint order (lwr_sim's input).

    Like :class:`~dcreact_ros.gate.StateGate` for a JointState command: :meth:`admit` returns the torque
    as the ``effort`` field, or ``None`` with the reason counted in :attr:`rejects` (``malformed``,
    ``data_length``: not one value per joint, ``data_not_finite``). The command has no stamp
    (``stamp_ns`` is None) and no repeats.

    Parameters
    ----------
    joint_names : sequence of str
        The robot's joints in model order.
    command_joints : sequence of str
        The joint of each entry of ``data`` (see :func:`command_order`); empty = ``joint_names``.
    """

    def __init__(self, joint_names: Sequence[str], command_joints: Sequence[str] = ()) -> None:
        self.joint_names = tuple(joint_names)
        self.order = command_order(self.joint_names, command_joints)
        #: The joint of each entry of ``data``.
        self.last_names = tuple(self.joint_names[i] for i in self.order)
        self.rejects = RejectCounter()
        self.last_reason = ""

    def admit(self, data: bytes, now_s: float | None = None) -> Admitted | None:
        """Gate one serialized Float64MultiArray; ``None`` when it is rejected (counted)."""
        del now_s  # no staleness judged here: lwr_sim keeps the last command
        try:
            values = decode_float64_array(data)
        except CdrError:
            return self._reject("malformed")
        if len(values) != len(self.joint_names):
            return self._reject("data_length")
        # One dot product is non-finite iff an entry is (or beyond 1e154, which no torque is).
        if not math.isfinite(float(values @ values)):
            return self._reject("data_not_finite")
        tau = np.empty(len(values))
        tau[self.order] = values
        return Admitted(None, {"effort": tau}, False)

    def _reject(self, reason: str) -> None:
        self.rejects[reason] += 1
        self.last_reason = reason
        return None
