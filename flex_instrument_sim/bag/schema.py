"""Message definitions and type hashes for MCAP schemas and channels.

Definitions are built from the installed `.msg` files as rosbag2 does: the root definition, then
every type it uses (depth first, each once) under a line of 80 `=` and `MSG: pkg/Type`. Where ROS
is not installed (`pip install .` without the ros extra), the same text without comments comes
from rosbags' ROS 2 Jazzy typestore, and so do type hashes."""

from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

SEPARATOR = "=" * 80
PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring",
})
_FIELD = re.compile(r"^\s*([A-Za-z0-9_/]+)(?:<=\d+)?(?:\[[^\]]*\])?\s+[A-Za-z0-9_]+")


class SchemaError(LookupError):
    """A message type whose definition is not installed; the message names it and where it looked."""


def split_type(type_name: str) -> tuple[str, str]:
    """'geometry_msgs/msg/Pose' or 'geometry_msgs/Pose' -> ('geometry_msgs', 'Pose')."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise SchemaError(f"{type_name!r} is not a message type name (pkg/msg/Type)")


def share_dirs() -> list[Path]:
    dirs = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return dirs + [Path(sys.prefix) / "share"]


@lru_cache(maxsize=None)
def message_text(package: str, name: str) -> str:
    """The text of the installed pkg/msg/Name.msg."""
    searched = [d / package / "msg" / f"{name}.msg" for d in share_dirs()]
    for path in searched:
        if path.is_file():
            return path.read_text()
    raise SchemaError(f"no definition of {package}/msg/{name}: looked in {', '.join(map(str, searched))}")


def _dependencies(package: str, text: str) -> list[tuple[str, str]]:
    """The non-primitive field types of a definition, in order of appearance."""
    found = []
    for line in text.splitlines():
        line = line.split("#", 1)[0]
        match = _FIELD.match(line)
        if not match or match.group(1) in PRIMITIVES:  # constants (TYPE NAME=value) are primitive too
            continue
        base = match.group(1)
        found.append(split_type(base) if "/" in base else (package, base))
    return found


@lru_cache(maxsize=None)
def jazzy_typestore():
    """rosbags' ROS 2 Jazzy typestore (built once)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _typestore_name(type_name: str) -> str:
    package, name = split_type(type_name)
    full = f"{package}/msg/{name}"
    if full not in jazzy_typestore().fielddefs:
        raise SchemaError(f"no definition of {full}: not installed and not a ROS 2 Jazzy standard type")
    return full


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The full ros2msg schema text of type_name ('pkg/msg/Type')."""
    package, name = split_type(type_name)
    try:
        root = message_text(package, name)
    except SchemaError:
        return jazzy_typestore().generate_msgdef(_typestore_name(type_name), ros_version=2)[0]
    parts = [root.rstrip("\n")]
    seen = {(package, name)}

    def visit(pkg: str, text: str) -> None:
        for dependency in _dependencies(pkg, text):
            if dependency in seen:
                continue
            seen.add(dependency)
            dep_text = message_text(*dependency)
            parts.append(f"{SEPARATOR}\nMSG: {dependency[0]}/{dependency[1]}\n{dep_text.rstrip(chr(10))}")
            visit(dependency[0], dep_text)

    visit(package, root)
    return "\n".join(parts) + "\n"


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of a message type: from its installed .json type description, else
    from rosbags' Jazzy typestore."""
    package, name = split_type(type_name)
    for share in share_dirs():
        path = share / package / "msg" / f"{name}.json"
        if path.is_file():
            for entry in json.loads(path.read_text())["type_hashes"]:
                if entry["type_name"] == f"{package}/msg/{name}":
                    return entry["hash_string"]
    return jazzy_typestore().hash_rihs01(_typestore_name(type_name))
