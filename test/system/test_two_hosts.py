"""Reliability matrix, two hosts (issue 9): the controller PC and the robot PC, joined by a network.

Host a (the controller PC) runs momentum_observer, collision_monitor, reaction_controller and a probe;
host b (the robot PC) runs lwr_sim. They are network namespaces joined by a veth pair (``ip netns``,
from Debian's iproute2), made by the test and deleted after it. DDS discovery is the default SUBNET
(multicast over the veth) and Fast DDS is restricted to UDP (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``) so
that nothing can pass through shared memory: everything crosses the veth, as between two machines.
The run is the paper's Sec. IV reaction (``sim_sec4``'s projected_exact run: at rest at q0_sim, triggered
at t = 0.1 s along x of the flange), with the same pass criteria as the single-host test
(test_suite.py): HOLD → REACTION → POST_REACTION, the switch at 0.1 s along the flange's x axis taken
at the switch, travel ≥ 0.15 m, off-axis drift < 1 mm. Also: the robot PC sent over the veth at least
the bytes of the /joint_states stream to its three readers.

Skipped, with the reason, only where network namespaces cannot be created.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.reliability import (
    PEER_SCRIPT,
    NetnsLab,
    node_command,
    peer_command,
    read_json_when_done,
)
from helpers.ros import CONFIG, claim_domain
from helpers.suite import ros_args_for, sec4_projected_exact

from dcreact_ros.core.model import RobotModel

# Readers of /joint_states, all across the network: the observer, the controller and the probe.
PAPER = sec4_projected_exact(3)
#: Serialized size of one /joint_states sample (7 names, 3 × 7 doubles, header) is ~330 bytes.
STATE_BYTES = 250


def test_sim_sec4_reaction_with_controller_and_robot_on_two_hosts(
    lab: NetnsLab, tmp_path: Path, model: RobotModel
) -> None:
    script = tmp_path / "peer.py"
    script.write_text(PEER_SCRIPT)
    out = tmp_path / "probe.json"
    with claim_domain() as domain:
        env = {
            "ROS_DOMAIN_ID": str(domain),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
        }
        suite = ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller")
        options = ("--until-post-reaction", "--name", "probe", "--expect-nodes", *suite)
        probe = lab.start("a", peer_command(script, out, 240.0, *options), env, "probe")
        for name in suite[1:]:
            lab.start("a", node_command(name, ros_args_for(PAPER.get(name, {}), CONFIG)), env, name)
        sent_before = lab.bytes_sent("b")
        lab.start("b", node_command("lwr_sim", ros_args_for(PAPER["lwr_sim"], CONFIG)), env, "lwr_sim")
        seen = read_json_when_done(probe, out, 300.0)
        sent = lab.bytes_sent("b") - sent_before
        codes = {p.log_path.stem: p.stop() for p in lab.processes[1:]}
    states = seen["states"]
    print(
        f"two hosts: {len(states)} states in {seen['wall_s']:.1f} s, controller {seen['controller_states']}, "
        f"robot PC sent {sent / 1e6:.2f} MB over the veth; nodes {seen['nodes']}; exit codes {codes}"
    )
    assert set(suite) <= set(seen["nodes"])
    # The reaction's evidence is its latched /reaction/active record. The peer can match the controller's
    # depth-1 /controller/state writer only after the reaction has ended (seen once: it got POST_REACTION
    # alone), so the states it saw are the end of HOLD, REACTION, POST_REACTION, not always all of them.
    sequence = ["HOLD", "REACTION", "POST_REACTION"]
    controller_states = seen["controller_states"]
    assert controller_states and controller_states == sequence[-len(controller_states) :], controller_states
    assert len(seen["active"]) == 1, seen["active"]
    info = seen["active"][0]
    assert info["strategy"] == "projected_exact" and info["cause"] == "scheduled"
    assert info["time_s"] == pytest.approx(0.1, abs=1e-9)
    by_stamp = {s: (np.array(q), np.array(dq)) for s, q, dq in states}
    t_switch = round(info["time_s"] * 1e9)
    basis = np.array(info["basis_base"])
    flange_x = model.frame_pose(by_stamp[t_switch][0])[0][:, 0]
    np.testing.assert_allclose(basis[0], flange_x, atol=1e-9)
    stamps = sorted(by_stamp)
    positions = np.array([model.frame_pose(by_stamp[s][0])[1] for s in stamps])
    origin = positions[stamps.index(t_switch)]
    after = np.array(stamps) >= t_switch
    displacement = (positions[after] - origin) @ basis.T
    travel, drift = float(displacement[:, 0].max()), np.abs(displacement[:, 1:]).max(axis=0)
    print(f"two hosts: travel {travel:.4f} m, off-axis {drift * 1e3} mm")
    assert travel >= 0.15
    assert drift.max() < 1e-3
    assert sent >= len(states) * 3 * STATE_BYTES, f"only {sent} bytes crossed the veth"
