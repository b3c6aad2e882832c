"""Fault injection on the simulator's published states (ROS-free, seeded).

The node hands every state it is about to publish on ``/joint_states`` to
:meth:`FaultInjector.process`, which returns what to publish instead (nothing,
the same sample, an older one, a corrupted copy, or two samples in swapped
order), and asks :meth:`FaultInjector.stall_seconds` after every step whether
the simulator should freeze. Ground-truth topics and ``/clock`` are not faulted.

Faults (all off by default):

* **drop**: each state is lost with probability ``drop_probability``;
* **delay**: the state published at step k is the one of step k − ``delay_steps``
  (the oldest available at the start);
* **stall**: once, when simulated time reaches ``stall_at_s``, the simulator
  freezes for ``stall_ms`` of wall time;
* **corrupt**: with probability ``corrupt_probability`` a burst of
  ``corrupt_burst_steps`` corrupted states starts: ``nan`` sets one random
  joint's position, velocity and effort to NaN; ``noise`` adds Gaussian noise of
  std ``corrupt_std`` (in rad, rad/s and Nm) to every value;
* **reorder**: with probability ``reorder_probability`` a state is held back and
  published right after the next one, so stamps arrive out of order.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["CORRUPT_KINDS", "FaultConfig", "FaultInjector", "Sample"]

CORRUPT_KINDS = ("nan", "noise")


@dataclass
class FaultConfig:
    """Fault settings; see the module docstring. All zero = no faults."""

    drop_probability: float = 0.0
    delay_steps: int = 0
    stall_at_s: float = -1.0
    stall_ms: float = 0.0
    corrupt_probability: float = 0.0
    corrupt_kind: str = "nan"
    corrupt_std: float = 0.1
    corrupt_burst_steps: int = 1
    reorder_probability: float = 0.0
    seed: int = 0

    def check(self) -> None:
        """Raise ValueError, naming the field, on a value out of range."""
        for name in ("drop_probability", "corrupt_probability", "reorder_probability"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name}: must be within [0, 1], got {value!r}")
        if self.delay_steps < 0:
            raise ValueError(f"delay_steps: must be >= 0, got {self.delay_steps}")
        if not (math.isfinite(self.stall_ms) and self.stall_ms >= 0.0):
            raise ValueError(f"stall_ms: must be >= 0, got {self.stall_ms!r}")
        if not math.isfinite(self.stall_at_s):
            raise ValueError(f"stall_at_s: must be finite, got {self.stall_at_s!r}")
        if self.corrupt_kind not in CORRUPT_KINDS:
            raise ValueError(f"corrupt_kind: must be one of {list(CORRUPT_KINDS)}, got {self.corrupt_kind!r}")
        if not (math.isfinite(self.corrupt_std) and self.corrupt_std >= 0.0):
            raise ValueError(f"corrupt_std: must be >= 0, got {self.corrupt_std!r}")
        if self.corrupt_burst_steps < 1:
            raise ValueError(f"corrupt_burst_steps: must be >= 1, got {self.corrupt_burst_steps}")

    @property
    def enabled(self) -> bool:
        """True when any fault can happen."""
        return (
            self.drop_probability > 0.0
            or self.delay_steps > 0
            or (self.stall_at_s >= 0.0 and self.stall_ms > 0.0)
            or self.corrupt_probability > 0.0
            or self.reorder_probability > 0.0
        )


@dataclass(frozen=True)
class Sample:
    """One state as published: stamp [ns] and the measured q [rad], q̇ [rad/s], τ [Nm]."""

    t_ns: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class FaultInjector:
    """Decides, state by state, what the node publishes; counts what it did in :attr:`counts`.

    Parameters
    ----------
    config : FaultConfig
        May be replaced later with :meth:`configure` (the random stream continues).
    """

    def __init__(self, config: FaultConfig) -> None:
        config.check()
        self.config = config
        # A stream of its own, so that faults do not change the simulator's noise draws.
        self._rng = np.random.default_rng([int(config.seed), 3])
        self.counts: Counter[str] = Counter()
        self._history: deque[Sample] = deque(maxlen=config.delay_steps + 1)
        self._burst_left = 0
        self._held: Sample | None = None
        self._stalled = False

    def configure(self, config: FaultConfig) -> None:
        """Switch to new settings (a run-time parameter change)."""
        config.check()
        if config.delay_steps != self.config.delay_steps:
            self._history = deque(self._history, maxlen=config.delay_steps + 1)
        if config.stall_at_s != self.config.stall_at_s:
            self._stalled = False
        self.config = config

    @property
    def enabled(self) -> bool:
        return self.config.enabled or self._held is not None

    def stall_seconds(self, t_ns: int) -> float:
        """Wall time the simulator must freeze after reaching simulated time ``t_ns`` (once), else 0."""
        cfg = self.config
        if self._stalled or cfg.stall_at_s < 0.0 or cfg.stall_ms <= 0.0 or t_ns < round(cfg.stall_at_s * 1e9):
            return 0.0
        self._stalled = True
        self.counts["stalls"] += 1
        return cfg.stall_ms * 1e-3

    def process(self, sample: Sample) -> list[Sample]:
        """The samples to publish now, in order, for the state ``sample`` just produced."""
        cfg = self.config
        rng = self._rng
        self._history.append(sample)
        out = self._history[0]
        if out is not sample:
            self.counts["delayed"] += 1
        if cfg.drop_probability > 0.0 and rng.random() < cfg.drop_probability:
            self.counts["dropped"] += 1
            return []
        if self._burst_left == 0 and cfg.corrupt_probability > 0.0 and rng.random() < cfg.corrupt_probability:
            self._burst_left = cfg.corrupt_burst_steps
        if self._burst_left > 0:
            self._burst_left -= 1
            out = self._corrupt(out)
            self.counts["corrupted"] += 1
        if self._held is not None:
            held, self._held = self._held, None
            self.counts["reordered"] += 1
            return [out, held]
        if cfg.reorder_probability > 0.0 and rng.random() < cfg.reorder_probability:
            self._held = out
            return []
        return [out]

    def _corrupt(self, sample: Sample) -> Sample:
        position = np.array(sample.position, dtype=float)
        velocity = np.array(sample.velocity, dtype=float)
        effort = np.array(sample.effort, dtype=float)
        if self.config.corrupt_kind == "nan":
            j = int(self._rng.integers(len(position)))
            position[j] = velocity[j] = effort[j] = math.nan
        else:
            std = self.config.corrupt_std
            position += self._rng.normal(0.0, std, position.shape)
            velocity += self._rng.normal(0.0, std, velocity.shape)
            effort += self._rng.normal(0.0, std, effort.shape)
        return replace(sample, position=position, velocity=velocity, effort=effort)
