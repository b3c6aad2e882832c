"""The stand-ins of the message graph's floor (:mod:`dcreact_ros.ros.graph_floor`) use the suite's own graph."""

from __future__ import annotations

from dcreact_ros.nodes.bag_recorder_params import SUITE_TOPICS
from dcreact_ros.ros import graph_floor
from dcreact_ros.scenarios.runner import RESIDUAL_READER_NODES, STATE_READER_NODES


def test_the_graph_is_the_suites() -> None:
    """Each stream the stand-ins use is a suite topic of the same type, read by as many processes as in the suite:
    the states by the observer, the controller and the recorder, the command by lwr_sim and the recorder, the
    residuals by the monitor, the controller and the recorder, the rest by the recorder alone."""
    types = graph_floor._types()
    for topic in graph_floor.READERS:
        name = topic if topic.startswith("/") else "/" + topic
        package, _, message = SUITE_TOPICS[name].partition("/msg/")
        assert (types[topic].__module__.split(".")[0], types[topic].__name__) == (package, message), topic
    assert graph_floor.READERS[graph_floor.STATES] == len(STATE_READER_NODES)
    assert graph_floor.READERS[graph_floor.RESIDUALS] == len(RESIDUAL_READER_NODES)
    assert graph_floor.READERS[graph_floor.COMMANDS] == 2  # lwr_sim and the recorder (the runner's graph check)
    assert set(graph_floor.READERS) == {
        "joint_states",
        "torque_command",
        "observer/external_torque",
        "observer/external_wrench",
        "/clock",
        "sim/external_torque",
        "sim/contact_force",
    }
