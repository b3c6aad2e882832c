"""Message definitions and type hashes for rosbag2 MCAP schemas, without ROS.

rosbag2 stores, per message type, the *complete* definition: the type's own ``.msg``
text followed by every type it depends on (recursively, each once), each preceded by a
line of 80 ``=`` and a ``MSG: pkg/Type`` line (``rosbag2_cpp``'s
``LocalMessageDefinitionSource``; encoding ``ros2msg``). When a ``.msg`` file is
missing it falls back to the ``.idl`` files (encoding ``ros2idl``, ``IDL: pkg/msg/Type``
headers). This module does the same from the interface files installed under
``<prefix>/share/<pkg>/msg/`` and, as a last resort, generates the text with the Jazzy
typestore of ``rosbags``.

The type hash (``RIHS01_...``, metadata ``type_description_hash``) comes from the
``<Type>.json`` type description installed next to the ``.msg`` file, or from rosbags.
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

__all__ = [
    "MessageDefinition",
    "UnknownMessageTypeError",
    "message_definition",
    "normalize_type_name",
    "share_search_paths",
    "type_description_hash",
]

DELIMITER = "=" * 80 + "\n"

# Field types of a .msg file ("foo_msgs/Bar" in "foo_msgs/Bar[] bar"); the same expression as rosbag2's.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
# Included types of an .idl file (#include "foo_msgs/msg/Bar.idl").
_IDL_INCLUDE = re.compile(r"(?:^|\n)#include\s+(?:\"|<)([a-zA-Z0-9_/]+)\.idl(?:\"|>)")
# rosbag2's list plus wstring, which it forgets (it would then give up on .msg for the whole type).
_PRIMITIVES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


class UnknownMessageTypeError(LookupError):
    """No definition of a message type could be found (neither interface files nor rosbags)."""


@dataclass(frozen=True)
class MessageDefinition:
    """The complete definition of one message type, as stored in an MCAP schema record.

    Attributes
    ----------
    name : str
        Full type name, e.g. ``sensor_msgs/msg/JointState`` (the schema name).
    encoding : str
        ``ros2msg``, ``ros2idl``, or ``""`` when no definition is known.
    text : str
        The concatenated definitions.
    """

    name: str
    encoding: str
    text: str


def normalize_type_name(name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` → ``pkg/msg/Type``.

    Raises
    ------
    ValueError
        If ``name`` is not a ROS interface type name.
    """
    match = _TYPE_NAME.match(name.strip())
    if match is None:
        raise ValueError(f"not a ROS message type name: {name!r} (expected pkg/msg/Type)")
    package, namespace, type_name = match.groups()
    return f"{package}/{namespace or 'msg'}/{type_name}"


def share_search_paths() -> list[Path]:
    """``share`` directories that may hold interface files, in search order.

    ``$AMENT_PREFIX_PATH`` (a sourced ROS install or colcon workspace), then the
    Python environment's own prefix, where the PyPI ROS wheels install them.
    """
    paths: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            paths.append(Path(prefix) / "share")
    paths.append(Path(sys.prefix) / "share")
    if sys.base_prefix != sys.prefix:
        paths.append(Path(sys.base_prefix) / "share")
    unique: list[Path] = []
    for path in paths:
        if path not in unique:
            unique.append(path)
    return unique


def _interface_file(package: str, namespace: str, type_name: str, extension: str) -> Path | None:
    for share in share_search_paths():
        candidate = share / package / namespace / f"{type_name}{extension}"
        if candidate.is_file():
            return candidate
    return None


def _split(name: str) -> tuple[str, str, str]:
    match = _TYPE_NAME.match(name)
    if match is None:
        raise ValueError(f"not a ROS message type name: {name!r}")
    package, namespace, type_name = match.groups()
    return package, namespace or "msg", type_name


class _DefinitionNotFoundError(LookupError):
    pass


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    # rosbag2 keeps them in a std::set: sorted byte-wise.
    return sorted(deps)


def _idl_dependencies(text: str) -> list[str]:
    return sorted({match.group(1) for match in _IDL_INCLUDE.finditer(text)})


def _load(name: str, extension: str) -> tuple[str, list[str]]:
    package, namespace, type_name = _split(name)
    path = _interface_file(package, namespace, type_name, extension)
    if path is None:
        raise _DefinitionNotFoundError(name)
    text = path.read_text(encoding="utf-8")
    deps = _msg_dependencies(text, package) if extension == ".msg" else _idl_dependencies(text)
    return text, deps


def _full_text(root: str, extension: str, header: str) -> str:
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {root} nests too deep")
        text, deps = _load(name, extension)
        parts = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append(f"\n{DELIMITER}{header}: {dep}\n")
                parts.append(append(dep, depth - 1))
        return "".join(parts)

    return append(root, 50)


def _rosbags_typestore():  # type: ignore[no-untyped-def]
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@lru_cache(maxsize=256)
def message_definition(type_name: str) -> MessageDefinition:
    """The complete definition of ``type_name``, formatted as rosbag2 stores it.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``).

    Returns
    -------
    MessageDefinition
        With ``encoding`` ``ros2msg`` (from ``.msg`` files, or generated by rosbags' Jazzy
        typestore when they are not installed) or ``ros2idl`` (from ``.idl`` files).

    Raises
    ------
    UnknownMessageTypeError
        If no interface file and no typestore entry describes the type.
    """
    name = normalize_type_name(type_name)
    package, namespace, short = _split(name)
    try:
        # The root keeps the spelling rosbag2 uses for the topic type (pkg/msg/Type).
        return MessageDefinition(name, "ros2msg", _full_text(name, ".msg", "MSG"))
    except _DefinitionNotFoundError:
        pass
    try:
        text = f"{DELIMITER}IDL: {name}\n" + _full_text(name, ".idl", "IDL")
        return MessageDefinition(name, "ros2idl", text)
    except _DefinitionNotFoundError:
        pass
    try:
        text, _ = _rosbags_typestore().generate_msgdef(name, ros_version=2)
    except (ImportError, KeyError) as exc:
        raise UnknownMessageTypeError(
            f"no definition of {name}: no {package}/{namespace}/{short}.msg or .idl under "
            f"{[str(p) for p in share_search_paths()]} and not in the rosbags Jazzy typestore"
        ) from exc
    return MessageDefinition(name, "ros2msg", text)


def _json_hashes(name: str) -> Iterator[tuple[str, str]]:
    package, namespace, short = _split(name)
    path = _interface_file(package, namespace, short, ".json")
    if path is None:
        return
    try:
        description = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    for entry in description.get("type_hashes", []):
        if isinstance(entry, dict) and "type_name" in entry and "hash_string" in entry:
            yield str(entry["type_name"]), str(entry["hash_string"])


@lru_cache(maxsize=256)
def type_description_hash(type_name: str) -> str:
    """The REP-2011 type hash (``RIHS01_<sha256>``) of ``type_name``, or ``""`` if unknown.

    Read from the ``<Type>.json`` type description that rosidl installs next to the
    ``.msg`` file; rosbags computes it when that file is missing.
    """
    name = normalize_type_name(type_name)
    for listed, hash_string in _json_hashes(name):
        if listed == name:
            return hash_string
    try:
        return str(_rosbags_typestore().hash_rihs01(name))
    except (ImportError, KeyError):
        return ""
