"""Reliability matrix, detection (issue 9): how fast a collision is seen, and that free motion is not one.

* A step of τ_ext of twice the threshold on one joint makes the residual r_j = 2 r_limit,j (1 − e^{−K_o t})
  cross its limit at t = ln(2)/K_o; with samples every cycle the monitor must name that joint, and only
  it, within ln(2)/K_o plus one cycle. The states come from the rigid-body model (``helpers.model.rollout``)
  with τ_ext applied in joint space, exactly on one joint (a push on a link would load several), and are
  fed to the observer and monitor nodes over DDS.
* Free motion under the Cartesian impedance at the paper's speeds, on lwr_sim's world with the
  hardware-like imperfections (5 % inertial model error, 5 % of the identified joint friction, sensor
  noise; ``HARDWARE_LIKE``), must give no detection with the paper's thresholds. Ten minutes over DDS in
  lockstep would take about an hour on this machine, so this test drives the same core objects the nodes
  wrap (``SwitchingController``, ``MomentumObserver``, ``CollisionDetector``) on the same PyBullet world
  (``sim_bridge.world.LwrWorld``) directly, at ~2500 steps/s: 25 s by default, the full 10 minutes under
  ``pytest -m soak``. The fault tests (test_reliability_faults.py) cover the DDS path with the same
  imperfections and motion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.model import JOINTS, Q0_SIM, rollout
from helpers.reliability import ReliabilityProbe, soak_test
from helpers.ros import RosHarness, call_service
from helpers.suite import start_inprocess
from sensor_msgs.msg import JointState

from dcreact_ros.core.controller import ControllerConfig, SwitchingController
from dcreact_ros.core.detection import PAPER_THRESHOLDS, CollisionDetector
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.resources import urdf_path
from dcreact_ros.ros.io import ns_to_stamp
from dcreact_ros.scenarios.catalog import HARDWARE_LIKE, Q0_EXP
from sim_bridge.world import LwrWorld, SimConfig

DT = 0.001
K_O = 50.0  # the observer's default gain [1/s]


def _hold_law(model: RobotModel, q_hold: np.ndarray, frequency_hz: float = 5.0):
    """The controller's PD+ hold (inertia-scaled gains), as a function for the rollout."""
    M = model.mass_matrix(q_hold)
    omega = 2.0 * math.pi * frequency_hz
    K, D = omega**2 * M, 2.0 * omega * M
    return lambda t, q, dq: -K @ (q - q_hold) - D @ dq


def test_step_of_twice_the_threshold_is_detected_on_each_joint(ros: RosHarness, model: RobotModel) -> None:
    """τ_ext,j = 2 r_limit,j from t_s = 50 ms on, one joint at a time, the arm held by the PD+ hold.

    Pass, for every joint: exactly one /collision/event, stamped no later than t_s + ln(2)/K_o + one
    cycle (13.9 + 1 ms), and not before t_s + ln(2)/K_o − one cycle (a detection that early would not
    be this step's); it names that joint alone.
    """
    nodes = start_inprocess(ros, {}, ["momentum_observer", "collision_monitor"])
    probe = ReliabilityProbe(ros.node("probe"))
    ros.spin_until(lambda: probe.states_pub.get_subscription_count() >= 1, 10.0, "the observer's subscription")
    bound = math.log(2.0) / K_O + DT
    step_index = 50
    delays = {}
    for j in range(model.n):
        threshold = PAPER_THRESHOLDS[j]

        def tau_ext(t, q, dq, j=j, threshold=threshold):
            out = np.zeros(model.n)
            if t >= step_index * DT - 1e-12:
                out[j] = 2.0 * threshold
            return out

        run = rollout(model, Q0_SIM, _hold_law(model, Q0_SIM), duration=0.080, dt=DT, tau_ext=tau_ext)
        offset_ns = (j + 1) * 1_000_000_000  # each joint's run 1 s after the last: the observer re-seeds
        t_step_ns = offset_ns + step_index * 1_000_000
        events_before = len(probe.events)
        for k in range(1, len(run["t"])):
            # Sample k: the state at t_k and the torque applied over the step that ended there (k − 1).
            msg = JointState(
                name=list(JOINTS),
                position=run["q"][k].tolist(),
                velocity=run["dq"][k].tolist(),
                effort=run["tau_applied"][k - 1].tolist(),
            )
            stamp = offset_ns + k * 1_000_000
            ns_to_stamp(stamp, msg.header.stamp)
            probe.states_pub.publish(msg)
            ros.spin_until(lambda s=stamp: s in probe.residuals, 10.0, f"the residual at {stamp} ns")
        ros.spin_for(0.05)
        events = probe.events[events_before:]
        assert len(events) == 1, (JOINTS[j], events)
        stamp_ns, names, values = events[0]
        delay = (stamp_ns - t_step_ns) * 1e-9
        delays[JOINTS[j]] = delay
        print(f"{JOINTS[j]}: step {2 * threshold:.1f} Nm detected after {delay * 1e3:.1f} ms, named {names}")
        assert names == [JOINTS[j]], names
        assert math.log(2.0) / K_O - DT <= delay <= bound + 1e-9
        assert abs(values[0]) > threshold
        assert call_service(ros, "collision_monitor", "reset").success
    assert nodes["collision_monitor"].events == model.n
    print(f"bound ln(2)/K_o + dt = {bound * 1e3:.2f} ms; delays {delays}")


def _free_motion(duration_s: float, seed: int) -> dict[str, float]:
    """Free motion under impedance on the hardware-like world; returns the residual's peak per joint / limit."""
    model = RobotModel.from_urdf(urdf_path())
    world = LwrWorld(SimConfig(q0=Q0_EXP, **{**HARDWARE_LIKE, "seed": seed}))
    try:
        controller = SwitchingController(model, ControllerConfig(initial_mode="impedance"))
        observer = MomentumObserver(model, K_O, DT)
        detector = CollisionDetector(PAPER_THRESHOLDS)
        state = world.state
        rotation, p0 = model.frame_pose(state.q)
        peak = np.zeros(model.n)
        detections = 0
        over = 0
        steps = round(duration_s / DT)
        for k in range(steps):
            t = state.t
            # The paper's speeds: 0.2 m/s in x and −z (Exp. 3), reversing every second as its ramps start
            # and stop abruptly, and a 0.1 m/s sweep in y (Exp. 2's approach speed): the whole front workspace.
            phase = t % 2.0
            sign = 1.0 if phase < 1.0 else -1.0
            travel = 0.2 * (phase if phase < 1.0 else 2.0 - phase)
            position = p0 + np.array([travel, 0.1 * math.sin(t), -travel])
            twist = np.array([0.2 * sign, 0.1 * math.cos(t), -0.2 * sign, 0.0, 0.0, 0.0])
            if k:
                controller.set_impedance_target(position, rotation, twist)
            r = observer.update(state.q, state.dq, state.tau_measured)
            if detector.update(r, t) is not None:
                detections += 1
                detector.reset()
            over += int(np.any(np.abs(r) > PAPER_THRESHOLDS))
            np.maximum(peak, np.abs(r), out=peak)
            tau = controller.update(t, state.q, state.dq, r)
            assert tau is not None and np.isfinite(tau).all()
            state = world.step(tau)
        assert np.isfinite(state.q_true).all()
        return {"detections": detections, "samples_over": over, "peak_ratio": peak / PAPER_THRESHOLDS, "steps": steps}
    finally:
        world.close()


def _check_free_motion(duration_s: float, seed: int) -> None:
    result = _free_motion(duration_s, seed)
    ratio = result["peak_ratio"]
    print(
        f"free motion {duration_s:.0f} s (seed {seed}): {result['detections']} detections, "
        f"peak |r_j| / limit {np.round(ratio, 3).tolist()} (worst {ratio.max():.3f})"
    )
    assert result["steps"] == round(duration_s / DT)
    assert result["detections"] == 0 and result["samples_over"] == 0
    # Not a criterion of the issue, a guard on the test itself: the motion and the imperfections must
    # load the observer (a residual that stayed ~0 would mean the test exercised nothing).
    assert ratio.max() > 0.05


def test_free_motion_under_impedance_gives_no_false_detection() -> None:
    """25 s of free motion (the default run's shortened version of the 10-minute soak).

    Pass: no sample of the residual over the paper's thresholds (hence no detection), every command
    finite, the simulation finite.
    """
    _check_free_motion(25.0, seed=7)


@soak_test
@pytest.mark.parametrize("seed", [7, 11])
def test_free_motion_ten_minutes_gives_no_false_detection(seed: int) -> None:
    """The full 10 minutes of simulated free motion, for two noise and model-error seeds."""
    _check_free_motion(600.0, seed=seed)
