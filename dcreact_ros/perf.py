"""Micro-benchmarks of the core: cost per call of each reaction law and of the observer.

``python -m dcreact_ros.perf`` prints them; ``dcreact bench`` includes them in its JSON.
Each figure is the median (and p99) over many timed calls at random states, next to the
*floor*: the bare Pinocchio calls that the law needs, timed the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from dcreact_ros.core.controller import ControllerConfig, ReactionConfig, SwitchingController
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.resources import urdf_path

__all__ = ["control_law_costs", "observer_cost", "time_calls"]

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def time_calls(call: Callable[[int], object], count: int, warmup: int = 200) -> np.ndarray:
    """Wall time of ``call(i)`` for i in range(count), each timed alone [µs], after ``warmup`` calls on the same
    indices (cycling when ``count`` is smaller)."""
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    for i in range(warmup):
        call(i % count)
    samples = np.empty(count)
    clock = time.perf_counter_ns
    for i in range(count):
        start = clock()
        call(i)
        samples[i] = clock() - start
    return samples * 1e-3


def _summary(samples: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(samples)), "p99": float(np.percentile(samples, 99))}


def _states(model: RobotModel, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(model.position_lower * 0.8, model.position_upper * 0.8, size=(count, model.n))
    dq = rng.uniform(-0.5, 0.5, size=(count, model.n)) * model.velocity_limit
    directions = rng.normal(size=(count, 3))
    return q, dq, directions


def _floor(model: RobotModel, strategy: str) -> Callable[[np.ndarray, np.ndarray], None]:
    """The Pinocchio calls a law cannot do without, and nothing else."""
    m, d, fid = model.pinocchio_model, model.pinocchio_model.createData(), model.ee_frame_id

    def kinematics(q: np.ndarray, dq: np.ndarray) -> None:
        pin.computeMinverse(m, d, q)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacement(m, d, fid)
        pin.getFrameJacobian(m, d, fid, _WORLD_ALIGNED)

    def with_velocity_terms(q: np.ndarray, dq: np.ndarray) -> None:
        pin.computeMinverse(m, d, q)
        pin.nonLinearEffects(m, d, q, dq)
        pin.computeGeneralizedGravity(m, d, q)
        pin.forwardKinematics(m, d, q, dq, np.zeros(model.n))
        pin.computeJointJacobians(m, d)
        pin.updateFramePlacement(m, d, fid)
        pin.getFrameJacobian(m, d, fid, _WORLD_ALIGNED)
        pin.getFrameClassicalAcceleration(m, d, fid, _WORLD_ALIGNED)

    return with_velocity_terms if strategy == "projected_exact" else kinematics


def control_law_costs(model: RobotModel | None = None, count: int = 5000) -> dict[str, dict[str, float]]:
    """Cost of one control cycle of each task law in REACTION, with its dynamics terms [µs].

    The timed call is :meth:`SwitchingController.update` in REACTION at a fresh random state:
    validation, all dynamics terms, the law, the profile and the torque limiter.
    """
    model = model or RobotModel.from_urdf(urdf_path())
    q, dq, directions = _states(model, count)
    results: dict[str, dict[str, float]] = {}
    for strategy in ("projected", "unprojected", "projected_exact"):
        config = ControllerConfig(reaction=ReactionConfig(strategy=strategy, reaction_timeout_s=1e9), rate_limit=np.inf)
        controller = SwitchingController(model, config)
        controller.update(0.0, q[0], dq[0])
        controller.request_reaction(direction=directions[0])
        controller.update(1e-3, q[0], dq[0])
        law = time_calls(lambda i, c=controller: c.update(2e-3 + i * 1e-3, q[i], dq[i]), count)
        floor_call = _floor(model, strategy)
        floor = time_calls(lambda i, f=floor_call: f(q[i], dq[i]), count)
        entry = _summary(law)
        entry["floor_us"] = float(np.median(floor))
        entry["ratio"] = entry["median"] / entry["floor_us"]
        results[strategy] = entry
    return results


def observer_cost(model: RobotModel | None = None, count: int = 5000) -> dict[str, float]:
    """Cost of one :meth:`MomentumObserver.update` [µs]."""
    model = model or RobotModel.from_urdf(urdf_path())
    q, dq, _ = _states(model, count + 1, seed=1)
    tau = np.array([model.gravity(qi) for qi in q])
    observer = MomentumObserver(model, np.full(model.n, 25.0), 1e-3)
    observer.update(q[0], dq[0], tau[0])
    return _summary(time_calls(lambda i: observer.update(q[i + 1], dq[i + 1], tau[i + 1]), count))


def main() -> None:
    model = RobotModel.from_urdf(urdf_path())
    for strategy, entry in control_law_costs(model).items():
        print(
            f"{strategy:16s} median {entry['median']:6.1f} µs  p99 {entry['p99']:6.1f} µs  "
            f"floor {entry['floor_us']:5.1f} µs  ratio {entry['ratio']:.2f}"
        )
    obs = observer_cost(model)
    print(f"{'observer':16s} median {obs['median']:6.1f} µs  p99 {obs['p99']:6.1f} µs")


if __name__ == "__main__":
    main()
