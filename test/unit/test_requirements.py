"""The lock that `make venv` installs (requirements.lock) pins what requirements.txt asks for, and nothing twice."""

from __future__ import annotations

from pathlib import Path

from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[2]


def _pins(path: Path) -> dict[str, str]:
    """``name`` (PEP 503-normalised) -> version, of every requirement line; a line that is no exact pin fails."""
    pins: dict[str, str] = {}
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            requirement = Requirement(line)
        except InvalidRequirement as exc:
            raise AssertionError(f"{path.name}:{number}: {exc}") from exc
        specifiers = list(requirement.specifier)
        assert [s.operator for s in specifiers] == ["=="], f"{path.name}:{number}: not an exact pin: {raw!r}"
        name = canonicalize_name(requirement.name)
        assert name not in pins, f"{path.name}:{number}: {name} pinned twice"
        pins[name] = specifiers[0].version
    return pins


def test_the_lock_pins_every_requirement_at_its_version() -> None:
    wanted = _pins(ROOT / "requirements.txt")
    locked = _pins(ROOT / "requirements.lock")
    assert {name: locked.get(name) for name in wanted} == wanted, "run `make lock` after editing requirements.txt"
    assert len(locked) > len(wanted)  # the dependencies of the dependencies too
