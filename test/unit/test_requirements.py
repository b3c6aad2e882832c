"""The lock that `make venv` installs (requirements.lock) pins what requirements.txt asks for, and nothing twice."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==([^\s;#]+)$")


def _pins(path: Path) -> dict[str, str]:
    """``name`` (PEP 503-normalised) -> version, of every requirement line; a line that is no exact pin fails."""
    pins: dict[str, str] = {}
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = PIN.match(line)
        assert match, f"{path.name}:{number}: not an exact pin: {raw!r}"
        name = re.sub(r"[-_.]+", "-", match.group(1)).lower()
        assert name not in pins, f"{path.name}:{number}: {name} pinned twice"
        pins[name] = match.group(3)
    return pins


def test_the_lock_pins_every_requirement_at_its_version() -> None:
    wanted = _pins(ROOT / "requirements.txt")
    locked = _pins(ROOT / "requirements.lock")
    assert {name: locked.get(name) for name in wanted} == wanted, "run `make lock` after editing requirements.txt"
    assert len(locked) > len(wanted)  # the dependencies of the dependencies too
