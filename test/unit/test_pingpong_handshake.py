"""The floor's round trips begin only once an answer has come back: pings sent before the two ends have matched
are lost for good, so the first one is sent again until answered (``first_answer``)."""

from __future__ import annotations

import itertools

import pytest

from dcreact_ros.ros.pingpong import first_answer

RESEND_S = 0.125  # a binary fraction, so that the fake clock's sums are exact


class _Link:
    """An echo over a link that loses the first ``lost`` pings; time moves only when the measuring end spins."""

    def __init__(self, lost: int) -> None:
        self.lost = lost
        self.now = 0.0
        self.sent: list[tuple[float, int]] = []
        self.newest = 0

    def send(self, stamp: int) -> None:
        self.sent.append((self.now, stamp))
        if len(self.sent) > self.lost:
            self.newest = max(self.newest, stamp)

    def spin(self, timeout_s: float) -> None:
        self.now += timeout_s / 4  # a spin that returns early (another event) must not send more often


@pytest.mark.parametrize("lost", [0, 1, 3])
def test_pings_again_every_resend_period_until_answered(lost: int) -> None:
    link = _Link(lost)
    last = first_answer(link.send, link.spin, lambda: link.newest, 60.0, clock=lambda: link.now, resend_s=RESEND_S)
    assert [stamp for _, stamp in link.sent] == list(range(1, lost + 2))
    assert last == lost + 1 == link.newest
    times = [t for t, _ in link.sent]
    assert all(later - earlier == RESEND_S for earlier, later in itertools.pairwise(times))


def test_no_answer_by_the_deadline_raises() -> None:
    link = _Link(lost=10**6)
    with pytest.raises(RuntimeError, match="did not answer any of 17 pings"):  # at 0, 1/8, ..., 2 s
        first_answer(link.send, link.spin, lambda: link.newest, 2.0, clock=lambda: link.now, resend_s=RESEND_S)
