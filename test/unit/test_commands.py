"""The torque command's formats (dcreact_ros.commands): the Float64MultiArray codec, the command's joint order,
its parameters' checks at both nodes, and the core's one zero torque on entering FAULT."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.model import JOINTS, Q0_SIM
from numpy.testing import assert_array_equal
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dcreact_ros.commands import (
    ArrayCommandGate,
    CommandEncoder,
    command_order,
    decode_float64_array,
    encode_float64_array,
)
from dcreact_ros.core.controller import ControllerConfig, ControllerState, SwitchingController
from dcreact_ros.gate import StateGate
from dcreact_ros.joint_state import JointStateCodec
from dcreact_ros.nodes.reaction_controller_params import SCHEMA as CONTROLLER_SCHEMA
from dcreact_ros.nodes.reaction_controller_params import controller_config
from dcreact_ros.schema import Param, ParameterError
from sim_bridge.params import SCHEMA as SIM_SCHEMA
from sim_bridge.params import stepper_config

REVERSED = list(JOINTS[::-1])
TAU = np.arange(1.0, 8.0)  # 1 Nm on joint 1 … 7 Nm on joint 7


# ---------------------------------------------------------------------------------------------- codec
@pytest.mark.parametrize("n", [7, 1, 0, 12])
def test_encode_is_read_back_by_rclpy(n: int) -> None:
    values = np.random.default_rng(n).normal(size=n)
    msg = deserialize_message(encode_float64_array(values), Float64MultiArray)
    assert list(msg.layout.dim) == [] and msg.layout.data_offset == 0
    assert_array_equal(np.array(msg.data), values)
    if n:  # byte for byte but the alignment padding before the doubles, which rclpy leaves uninitialised
        ours, theirs = encode_float64_array(values), serialize_message(Float64MultiArray(data=list(values)))
        assert len(ours) == len(theirs) and ours[:16] == theirs[:16] and ours[20:] == theirs[20:]


@pytest.mark.parametrize("labels", [[], ["joints"], ["a", "bcd", "efghi"]])
def test_decode_reads_rclpy_serialization_with_any_layout(labels: list[str]) -> None:
    msg = Float64MultiArray(data=list(TAU))
    msg.layout.dim = [MultiArrayDimension(label=label, size=7, stride=7) for label in labels]
    msg.layout.data_offset = 3
    assert_array_equal(decode_float64_array(serialize_message(msg)), TAU)


def test_the_gate_refuses_and_counts_malformed_short_and_non_finite_commands() -> None:
    gate = ArrayCommandGate(JOINTS)
    nan = TAU.copy()
    nan[2] = np.nan
    bad = [
        (b"\x00\x01\x00\x00garbage", "malformed"),
        (b"\x00\x00\x00\x00" + encode_float64_array(TAU)[4:], "malformed"),  # big endian
        (encode_float64_array(TAU)[:-8], "malformed"),  # truncated
        (encode_float64_array(TAU[:6]), "data_length"),
        (encode_float64_array(np.r_[TAU, 0.0]), "data_length"),
        (encode_float64_array(nan), "data_not_finite"),
        (encode_float64_array(np.r_[TAU[:6], np.inf]), "data_not_finite"),
    ]
    for data, reason in bad:
        assert gate.admit(data) is None and gate.last_reason == reason
    assert dict(gate.rejects) == {"malformed": 3, "data_length": 2, "data_not_finite": 2}
    sample = gate.admit(encode_float64_array(TAU))
    assert sample.stamp_ns is None and not sample.repeat
    assert_array_equal(sample.fields["effort"], TAU)


# ---------------------------------------------------------------------------------------------- joint order
def test_a_reversed_order_is_honoured_both_ways() -> None:
    """The controller writes data in command_joints order; lwr_sim reads it back into model order."""
    encoder = CommandEncoder("float64_multiarray", JOINTS, REVERSED)
    data = encoder.encode(123, TAU)
    assert_array_equal(np.array(deserialize_message(data, Float64MultiArray).data), TAU[::-1])
    assert_array_equal(ArrayCommandGate(JOINTS, REVERSED).admit(data).fields["effort"], TAU)
    # Read with the URDF's order instead, the torques land on the wrong joints: the order matters.
    assert_array_equal(ArrayCommandGate(JOINTS).admit(data).fields["effort"], TAU[::-1])


def test_a_joint_state_command_carries_the_order_in_its_names() -> None:
    encoder = CommandEncoder("joint_state", JOINTS, REVERSED)
    assert encoder.stamped and encoder.names == tuple(REVERSED)
    sample = StateGate(JOINTS, ("effort",), allow_extra=False, ordered=False).admit(encoder.encode(5_000_000, TAU))
    assert sample.stamp_ns == 5_000_000
    assert_array_equal(sample.fields["effort"], TAU)  # read by name: the model's order again
    # The default (no command_joints) is today's command, byte for byte.
    assert CommandEncoder("joint_state", JOINTS).encode(7, TAU) == JointStateCodec(JOINTS).encode(7, effort=TAU)


@pytest.mark.parametrize(
    ("joints", "problem"),
    [
        (list(JOINTS[:6]), r"missing: \['lwr_joint_7'\]"),
        ([*JOINTS[:6], "lwr_joint_8"], r"not a joint of the URDF: \['lwr_joint_8'\]"),
        ([*JOINTS[:6], JOINTS[0]], r"given twice: \['lwr_joint_1'\]"),
        ([*JOINTS, "gripper"], "not a joint of the URDF"),
    ],
)
def test_command_joints_must_be_a_permutation(model, joints: list[str], problem: str) -> None:
    """At both nodes, with the model (at start-up: ParameterSet.attach_model), naming the parameter."""
    with pytest.raises(ValueError, match=problem):
        command_order(JOINTS, joints)
    for schema, extra in ((CONTROLLER_SCHEMA, {}), (SIM_SCHEMA, {"mode": "realtime"})):
        values = {"command_joints": joints, "command_format": "float64_multiarray", **extra}
        schema.validate(values)  # without the model nothing can tell
        with pytest.raises(ParameterError, match=rf"parameter 'command_joints' must be a permutation.*{problem}"):
            schema.validate(values, model)
        assert schema.validate({**values, "command_joints": REVERSED}, model)["command_joints"] == REVERSED
        assert schema.validate({}, model)["command_joints"] == []


def test_an_empty_array_default_needs_its_item_type() -> None:
    with pytest.raises(TypeError, match="item type"):
        _ = Param("names", [], "names").kind
    spec = Param("names", [], "names", item=str)
    assert spec.kind == "str[]" and spec.validate([]) == [] and spec.validate(["a"]) == ["a"]
    with pytest.raises(ParameterError, match="array of strings"):
        spec.validate([1])


# ---------------------------------------------------------------------------------------------- lwr_sim
def test_lwr_sim_refuses_lockstep_with_float64_multiarray() -> None:
    with pytest.raises(ParameterError, match=r"parameter 'command_format'.*needs mode 'realtime'"):
        SIM_SCHEMA.validate({"command_format": "float64_multiarray"})  # lockstep is the default mode
    config = stepper_config(SIM_SCHEMA.validate({"command_format": "float64_multiarray", "mode": "realtime"}))
    assert config.keep_last_command and not config.stamped_commands and not config.lockstep
    default = stepper_config(SIM_SCHEMA.validate({}))
    assert not default.keep_last_command and default.stamped_commands and default.lockstep


# ---------------------------------------------------------------------------------------------- the core on FAULT
def _controller(model, zero: bool) -> SwitchingController:
    controller = SwitchingController(model, ControllerConfig(zero_torque_on_fault=zero))
    q = Q0_SIM.copy()
    for k in range(5):
        q[0] += 0.01  # away from the held start: the hold commands a torque
        assert controller.update(k * 1e-3, q, np.zeros(7)) is not None
    assert np.abs(controller.last_torque).max() > 1.0
    return controller


def test_one_zero_torque_per_fault_when_the_hardware_keeps_the_last_command(model) -> None:
    controller = _controller(model, zero=True)
    assert controller.take_fault_command() is None  # no FAULT, nothing to send
    controller.fault("states lost", 0.005)
    assert_array_equal(controller.take_fault_command(), np.zeros(7))
    assert controller.take_fault_command() is None and controller.safe_commands == 1
    controller.fault("still lost", 0.006)  # already in FAULT: no second one
    assert controller.take_fault_command() is None
    controller.reset(0.006)
    assert controller.update(0.007, Q0_SIM, np.zeros(7)) is not None
    # The law failing (a state it cannot handle) is a FAULT too: once more one zero torque.
    with np.errstate(over="ignore", invalid="ignore"):  # finite, but D q̇ overflows
        assert controller.update(0.008, Q0_SIM, np.full(7, 1.7e308), check=False) is None
    assert controller.state is ControllerState.FAULT and "control law failed" in controller.fault_reason
    assert_array_equal(controller.take_fault_command(), np.zeros(7))
    assert controller.take_fault_command() is None and controller.safe_commands == 2


def test_no_fault_command_for_hardware_with_a_watchdog(model) -> None:
    controller = _controller(model, zero=False)
    controller.fault("states lost", 0.005)
    assert controller.take_fault_command() is None and controller.safe_commands == 0


def test_the_command_format_sets_the_zero_torque_on_fault() -> None:
    assert controller_config(CONTROLLER_SCHEMA.validate({"command_format": "float64_multiarray"})).zero_torque_on_fault
    assert not controller_config(CONTROLLER_SCHEMA.validate({})).zero_torque_on_fault
