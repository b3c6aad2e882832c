"""Hypothesis settings and value strategies shared by the fuzz tests (ROS-free).

``test/unit/test_fuzz_core.py`` fuzzes the core laws, ``test/integration/test_fuzz.py`` the nodes'
message handlers; both draw from the same values and run with the same settings: derandomised in the
default run (the same examples every time, for CI), ten times the examples and randomised under
``pytest -m soak``.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

__all__ = ["EXAMPLES", "FAST", "SOAK", "WILD", "N", "plausible", "wild"]

#: Joints of the arm.
N = 7
EXAMPLES = 150
FAST = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
SOAK = settings(max_examples=10 * EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))

#: Values that break naive code: non-finite, huge (their squares overflow), subnormal.
WILD = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 1e200, -1e150]
plausible = st.floats(-3.0, 3.0, allow_nan=False)
wild = st.one_of(st.sampled_from(WILD), st.floats(allow_nan=True, allow_infinity=True))
