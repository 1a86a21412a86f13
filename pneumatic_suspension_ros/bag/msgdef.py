"""Message definitions ("ros2msg" schema text) and RIHS01 type hashes.

The MCAP schema of a channel carries the full definition: the type's own .msg
text followed by every dependency, each introduced by a line of 80 "=" and
"MSG: pkg/Name". rosbag2's MCAP plugin builds it from the installed .msg files
(depth first, dependencies in sorted order, each once); we do the same so a
bag of ours and one of `ros2 bag record -s mcap` carry the same text. Where no
.msg file is installed we fall back to rosbags' built-in Jazzy type store,
which produces the same layout without comments.
"""

from __future__ import annotations

import os
import re
import sys
from functools import lru_cache
from pathlib import Path

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

SEPARATOR = "=" * 80 + "\n"

_TYPENAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
# same field-type pattern as rosbag2_storage_mcap's message_definition_cache.cpp
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8",
                         "int16", "uint16", "int32", "uint32", "int64", "uint64", "string"})


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """rosbags' store of the Jazzy core types (shared, read-only use)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in dict.fromkeys(prefixes)]


def _find_msg_file(typename: str) -> tuple[str, Path] | None:
    m = _TYPENAME.match(typename)
    if not m:
        return None
    package, namespace, name = m.group(1), (m.group(2) or "msg/").rstrip("/"), m.group(3)
    for share in _share_dirs():
        candidate = share / package / namespace / f"{name}.msg"
        if candidate.is_file():
            return package, candidate
    return None


def _dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for match in _FIELD_TYPE.finditer(text):
        typ = match.group(1)
        if typ in _PRIMITIVES:
            continue
        deps.add(typ if "/" in typ else f"{package}/{typ}")
    return sorted(deps)


def _from_msg_files(typename: str) -> str | None:
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {typename} nests too deep")
        found = _find_msg_file(name)
        if found is None:
            raise FileNotFoundError(name)
        package, path = found
        text = path.read_text(encoding="utf-8")
        out = text
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + SEPARATOR + f"MSG: {dep}\n" + expand(dep, depth - 1)
        return out

    try:
        return expand(typename, 50)
    except (FileNotFoundError, RecursionError, OSError):
        return None


@lru_cache(maxsize=256)
def message_definition(typename: str) -> tuple[str, str]:
    """(schema encoding, full definition text) for a ROS 2 type like sensor_msgs/msg/Imu.

    Returns ("ros2msg", "") when the type is unknown everywhere, as rosbag2
    leaves the definition empty rather than refuse to record.
    """
    text = _from_msg_files(typename)
    if text is not None:
        return "ros2msg", text
    store = jazzy_typestore()
    if typename in store.fielddefs:
        text, _ = store.generate_msgdef(typename, ros_version=2)
        return "ros2msg", text
    return "ros2msg", ""


@lru_cache(maxsize=256)
def type_hash(typename: str) -> str:
    """RIHS01 hash when rosbags knows the type, else "" (rosbag2's value when unknown)."""
    store = jazzy_typestore()
    if typename in store.fielddefs:
        try:
            return store.hash_rihs01(typename)
        except Exception:  # noqa: BLE001 - an unhashable type just stays unknown
            return ""
    return ""


def starts_with_header(typename: str) -> bool:
    """True when the first field is a std_msgs/Header, so its stamp sits at CDR offset 4."""
    fields = jazzy_typestore().fielddefs.get(typename)
    if fields is not None:
        fdefs = fields[1]
        if not fdefs:
            return False
        desc = fdefs[0][1]
        return desc[0] == Nodetype.NAME and desc[1] == "std_msgs/msg/Header"
    _, text = message_definition(typename)
    first = next((ln.split() for ln in text.splitlines()
                  if ln.strip() and not ln.lstrip().startswith("#")), [])
    return bool(first) and first[0] in ("std_msgs/Header", "Header", "std_msgs/msg/Header")
