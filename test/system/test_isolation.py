"""Reliability matrix, isolation (issue 9): ROS domains, and discovery limited to localhost.

* Two whole suites run at once on two ROS_DOMAIN_IDs (one in the test process, one from the installed
  executables): neither sees the other's nodes, states or commands, and a trigger sent on one domain
  starts a reaction there only.
* A suite with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (what the test suite and ``dcreact run`` use) in one
  network namespace, and a peer in another, joined by a veth pair (a second host, with its own
  /dev/shm): the peer must neither see the suite nor reach it (its triggers and pushes must not act).
  A control on the same veth (SUBNET discovery, another domain) shows that discovery does cross it.

  Finding (documented ROS 2 behaviour, see the Jazzy tutorial "Improved Dynamic Discovery"): LOCALHOST
  limits whom the suite tries to discover; a peer that names the suite host's address in
  ROS_STATIC_PEERS still connects, and can trigger reactions: a test asserts that limit (so that it
  fails, and the promise can be widened, if ROS 2 changes). A Fast DDS profile that whitelists the
  loopback interface (:data:`LOOPBACK_ONLY_PROFILE`) closes it: tested.

Skipped, with the reason, only where network namespaces cannot be created.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from helpers.reliability import (
    PEER_SCRIPT,
    SUITE,
    NetnsLab,
    ReliabilityProbe,
    node_command,
    peer_command,
    read_json_when_done,
)
from helpers.ros import CONFIG, RosHarness, claim_domain
from helpers.suite import ros_args_for, start_inprocess, start_processes

#: Fast DDS profile shipped with the package: UDP on the loopback interface only (plus shared memory), nothing
#: on other interfaces.
LOOPBACK_ONLY_PROFILE = CONFIG.parent / "fastdds_loopback_only.xml"
SUITE_NODE_NAMES = {"lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller"}


#: Stale commands a suite's own controller can cause at start-up (see the test below).
STARTUP_STALE_MAX = 10


def test_two_domains_never_see_each_other(ros: RosHarness, tmp_path: Path) -> None:
    """Suite A in-process on this test's domain, suite B from the executables on another domain, at once.

    Pass: each domain's graph holds exactly one of each suite node; each side's states arrive at most once
    per stamp, in order (a second simulator, which counts from 0 at 1 ms too, would repeat them) and its
    lwr_sim rejected no command from the other controller (at most STARTUP_STALE_MAX stale answers of its
    own controller to the start-up re-publication, against hundreds from a foreign 1 kHz stream); a
    trigger published on domain B
    starts a reaction in suite B and not in suite A.
    """
    nodes_a = start_inprocess(ros, {"lwr_sim": {"min_subscribers": 3}}, SUITE)
    probe_a = ReliabilityProbe(ros.node("probe_a"))
    with claim_domain() as domain_b:
        assert domain_b != ros.domain_id
        processes = start_processes({"lwr_sim": {"min_subscribers": 3}}, SUITE, tmp_path, params_file=CONFIG)
        other = RosHarness(domain_b)
        try:
            probe_b = ReliabilityProbe(other.node("probe_b"))
            deadline = time.monotonic() + 120.0
            while probe_a.sim_time < 0.3 or probe_b.sim_time < 0.3:
                assert time.monotonic() < deadline, (probe_a.sim_time, probe_b.sim_time)
                ros.spin_for(0.02)
                other.spin_for(0.02)
            for _ in range(5):
                probe_b.trigger()
                other.spin_for(0.05)
                ros.spin_for(0.05)
            deadline = time.monotonic() + 60.0
            while not probe_b.active:  # latched: there even if the probe's reader matched after the reaction
                assert time.monotonic() < deadline, probe_b.controller_states
                other.spin_for(0.05)
                ros.spin_for(0.02)
            # Until lwr_sim B has told its count of rejects (a status from after its start: 1 Hz, and on every
            # change) and each probe's graph lists every node of its suite (the node names travel apart from
            # the data, and can come later than a fast run's end); then what else the graphs hold.
            deadline = time.monotonic() + 30.0
            while not (
                any(d.get("started") == "true" for d in probe_b.sim_diagnostics)
                and all(set(p.node.get_node_names()) >= SUITE_NODE_NAMES for p in (probe_a, probe_b))
            ):
                assert time.monotonic() < deadline, (probe_a.node.get_node_names(), probe_b.node.get_node_names())
                other.spin_for(0.05)
                ros.spin_for(0.02)
            ros.spin_for(0.5)
            graphs = {
                "a": sorted(probe_a.node.get_node_names()),
                "b": sorted(probe_b.node.get_node_names()),
            }
            diag_b = probe_b.sim_diagnostics[-1] if probe_b.sim_diagnostics else {}
        finally:
            other.shutdown()
            codes = {name: p.stop() for name, p in processes.items()}
    print(f"domain {ros.domain_id}: {graphs['a']}\ndomain {domain_b}: {graphs['b']}; exit codes {codes}")
    for side, probe_name in (("a", "probe_a"), ("b", "probe_b")):
        names = graphs[side]
        for suite_node in SUITE_NODE_NAMES:
            assert names.count(suite_node) == 1, (side, names)
        assert set(names) <= SUITE_NODE_NAMES | {probe_name}, (side, names)
    for probe in (probe_a, probe_b):
        stamps = [s.stamp_ns for s in probe.states if s.stamp_ns > 0]
        assert len(stamps) > 100
        assert stamps == sorted(set(stamps)), "a stamp arrived twice or out of order"
    print(f"lwr_sim rejects: a {dict(nodes_a['lwr_sim'].rejects)}, b {diag_b.get('rejected')}")
    # A foreign controller answering at 1 kHz would be rejected hundreds of times (stale stamps). The suite's
    # own controller answers each start-up re-publication of state 0 (one every REPUBLISH_S = 50 ms until the
    # readers match); the answers that arrive after the first step are stale: a few, more on a loaded machine
    # (up to 3 seen). STARTUP_STALE_MAX leaves room for that and none for a foreign stream.
    rejects_a = nodes_a["lwr_sim"].rejects
    assert rejects_a.total == rejects_a["stale"] <= STARTUP_STALE_MAX, dict(rejects_a)
    assert 0 <= int(diag_b.get("rejected", "-1")) <= STARTUP_STALE_MAX, diag_b
    assert probe_b.active[-1]["cause"] == "trigger", probe_b.active
    assert "REACTION" not in probe_a.controller_states and not probe_a.active


# ---------------------------------------------------------------------------------------------- namespaces
def _isolation_run(lab: NetnsLab, tmp_path: Path, attacker_static_peer: bool, loopback_profile: bool) -> dict:
    """Suite + witness on host a (LOCALHOST), attacker on host b, a SUBNET control pair on another domain."""
    script = tmp_path / "peer.py"
    script.write_text(PEER_SCRIPT)
    with claim_domain() as domain, claim_domain() as control_domain:
        suite_env = {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        if loopback_profile:
            suite_env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(LOOPBACK_ONLY_PROFILE)  # the shipped profile
        attacker_env = {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
        if attacker_static_peer:
            attacker_env["ROS_STATIC_PEERS"] = NetnsLab.ADDRESSES["a"]
        control_env = {"ROS_DOMAIN_ID": str(control_domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
        out = {k: tmp_path / f"{k}.json" for k in ("witness", "attacker", "talker", "listener")}
        witness = lab.start("a", peer_command(script, out["witness"], 16.0, "--name", "witness"), suite_env, "witness")
        for name in SUITE:
            args = ros_args_for({"min_subscribers": 3} if name == "lwr_sim" else {}, CONFIG)
            lab.start("a", node_command(name, args), suite_env, name)
        talker = lab.start(
            "a", peer_command(script, out["talker"], 12.0, "--talk", "--name", "talker"), control_env, "talker"
        )
        time.sleep(3.0)  # the suite is up and running
        attacker = lab.start(
            "b",
            peer_command(script, out["attacker"], 8.0, "--attack", "--name", "attacker"),
            attacker_env,
            "attacker",
            shm_private=True,
        )
        listener = lab.start(
            "b",
            peer_command(script, out["listener"], 8.0, "--name", "listener"),
            control_env,
            "listener",
            shm_private=True,
        )
        seen = {
            "attacker": read_json_when_done(attacker, out["attacker"], 60.0),
            "listener": read_json_when_done(listener, out["listener"], 60.0),
            "talker": read_json_when_done(talker, out["talker"], 60.0),
            "witness": read_json_when_done(witness, out["witness"], 60.0),
        }
    summary = {
        k: {
            "nodes": v["nodes"],
            "states": len(v["states"]),
            "controller": v["controller_states"],
            "events": v["events"],
            "reactions": v["active"],
        }
        for k, v in seen.items()
    }
    print(json.dumps(summary))
    return seen


def _check_isolated(seen: dict) -> None:
    witness, attacker, listener = seen["witness"], seen["attacker"], seen["listener"]
    # The suite ran, and its own host saw it (positive control of the suite side).
    assert set(witness["nodes"]) >= SUITE_NODE_NAMES, witness["nodes"]
    assert len(witness["states"]) > 100
    # Discovery crosses the veth (positive control of the network side): SUBNET finds the talker.
    assert "talker" in listener["nodes"] and len(listener["states"]) >= 5, listener
    # The attacker saw nothing of the suite and could not act on it.
    assert not SUITE_NODE_NAMES & set(attacker["nodes"]), attacker["nodes"]
    assert attacker["states"] == [] and attacker["commands"] == 0 and attacker["controller_states"] == []
    assert "REACTION" not in witness["controller_states"] and witness["events"] == [], witness["controller_states"]
    assert witness["active"] == [], witness["active"]  # latched: a witness that matched late would still see one


def test_localhost_suite_is_unreachable_from_another_network_namespace(lab: NetnsLab, tmp_path: Path) -> None:
    """LOCALHOST suite on host a; a peer on host b with automatic (multicast, SUBNET) discovery.

    Pass: the peer sees none of the suite's nodes, receives no state, command or controller state, and
    its triggers and pushes (every 0.1 s for 8 s) start no reaction and no detection; the witness on host a
    sees the suite running; the control pair on another domain discovers across the veth.
    """
    _check_isolated(_isolation_run(lab, tmp_path, attacker_static_peer=False, loopback_profile=False))


def test_a_static_peer_reaches_a_localhost_suite(lab: NetnsLab, tmp_path: Path) -> None:
    """The documented limit of LOCALHOST: a peer that names host a in ROS_STATIC_PEERS connects.

    This test asserts the limitation, so that the suite's promise is stated for what it is (and so that
    this test fails, and the promise can be widened, if ROS 2 ever changes it). Pass: the peer sees some
    of the suite's nodes, and its triggers start a reaction on host a (the danger made concrete).
    """
    seen = _isolation_run(lab, tmp_path, attacker_static_peer=True, loopback_profile=False)
    attacker, witness = seen["attacker"], seen["witness"]
    assert len(witness["states"]) > 100 and "talker" in seen["listener"]["nodes"]
    # (Fast DDS probes a static peer's ports for a few participant ids only: the peer reaches the nodes it
    # finds there and, through them, some others; not necessarily all.)
    assert SUITE_NODE_NAMES & set(attacker["nodes"]), attacker["nodes"]
    # Whether it also reads lwr_sim's states depends on which participants it found (seen both ways);
    # reaching the controller is the danger, and that it always does. The witness's evidence is the latched
    # /reaction/active: under load it has matched the controller only after the reaction had ended (it then
    # got the newest /controller/state alone, POST_REACTION), and a late joiner still gets that record.
    assert witness["active"], witness["controller_states"]
    assert witness["active"][-1]["cause"] in ("trigger", "collision"), witness["active"]
    assert witness["controller_states"][-1] in ("REACTION", "POST_REACTION"), witness["controller_states"]


def test_loopback_only_profile_blocks_a_static_peer(lab: NetnsLab, tmp_path: Path) -> None:
    """The suite with LOCALHOST and the loopback-only Fast DDS profile; the peer names host a as static peer.

    Pass: as for automatic discovery: the peer sees and reaches nothing, the suite runs on host a.
    """
    _check_isolated(_isolation_run(lab, tmp_path, attacker_static_peer=True, loopback_profile=True))


def test_environment_of_the_suite_is_localhost() -> None:
    """The test suite itself (helpers.ros) and ``dcreact run`` (claim_domain) keep discovery on localhost."""
    import helpers.ros  # noqa: F401 - sets the variable at import

    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    with claim_domain():
        assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_the_suite_announces_itself_with_the_package_profile_unless_the_user_has_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """claim_domain exports config/fastdds_discovery.xml for the processes it starts, and leaves a user's own
    profile file (either variable name) alone; the profile sets the announcements it documents."""
    from dcreact_ros.resources import discovery_profile_path
    from dcreact_ros.ros.domains import PROFILE_FILE_VARIABLES

    for name in PROFILE_FILE_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    with claim_domain():
        assert os.environ[PROFILE_FILE_VARIABLES[0]] == str(discovery_profile_path())
    assert PROFILE_FILE_VARIABLES[0] not in os.environ  # restored on leaving
    for name in PROFILE_FILE_VARIABLES:
        monkeypatch.setenv(name, "/users/own_profile.xml")
        with claim_domain():
            assert os.environ[name] == "/users/own_profile.xml"
            assert all(os.environ.get(other) in (None, "/users/own_profile.xml") for other in PROFILE_FILE_VARIABLES)
        monkeypatch.delenv(name)
    text = discovery_profile_path().read_text()
    for profile in (text, LOOPBACK_ONLY_PROFILE.read_text()):
        assert "<leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>" in profile
        assert "<count>10</count>" in profile
