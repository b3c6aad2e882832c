"""Changed parameter values for the live-reconfiguration tests (one source for the unit and the node tests)."""

from __future__ import annotations

from typing import Any

from dcreact_ros.schema import Param

__all__ = ["changed_value"]


def changed_value(spec: Param) -> Any:
    """A valid value different from the default.

    A time is moved far into the future (nothing is asked for by the change itself), a direction is
    set to base z, a frame to the base; choices and booleans take the other value; numbers are scaled
    (×1.5, else ×0.6, else 0.5 for a zero) within their range.
    """
    if spec.name in ("trigger_at_s", "fault_stall_at_s", "pause_at_s"):
        return 1000.0
    if spec.name == "direction":
        return [0.0, 0.0, 1.0]
    if spec.name == "direction_frame":
        return "lwr_link_0"
    if spec.choices:
        return next(c for c in spec.choices if c != spec.default)
    if spec.kind is bool:
        return not spec.default
    if spec.kind is int:
        return spec.default + 1
    if spec.kind is float:
        return _scaled(spec, spec.default)
    if spec.kind == "float[]":
        return [_scaled(spec, v) for v in spec.default]
    raise AssertionError(f"no changed value for {spec.name}")


def _scaled(spec: Param, value: float) -> float:
    for candidate in (value * 1.5, value * 0.6, 0.5 if value == 0 else value):
        try:
            spec.validate([candidate] * len(spec.default) if spec.kind == "float[]" else candidate)
        except ValueError:
            continue
        if candidate != value:
            return candidate
    raise AssertionError(f"no valid change of {spec.name}")
