"""ROS 2 message schemas as rosbag2 stores them in MCAP files (``ros2msg`` encoding).

A schema is the type's own ``.msg`` text followed by the text of every type it
uses, directly or through other types, each once, after a delimiter of 80
``=`` and a line ``MSG: package/Type``.  That is the "complete message
definition" of rosbag2's docs/message_definition_encoding.md, in the order
rosbag2_storage_mcap's message definition cache writes it (depth first, each
type's dependencies sorted by name).  The ``.msg`` files are read from the
installed interface packages' ``share/<package>/msg/`` folders (the ROS 2
wheels of the ``ros2`` extra put them under the Python prefix; a sourced ROS
install lists its prefixes in ``AMENT_PREFIX_PATH``), never copied here.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

from ..errors import ConfigError

__all__ = ["DELIMITER", "PRIMITIVES", "full_definition", "msg_dependencies", "msg_file"]

#: the line between one definition and the next (then ``MSG: pkg/Type``)
DELIMITER = "=" * 80

#: field types that are not messages (the .msg format's built-in types)
PRIMITIVES = frozenset(
    {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
     "int32", "uint32", "int64", "uint64", "string", "wstring"}
)

_TYPE_NAME = re.compile(r"^([A-Za-z0-9_]+)/(?:msg/)?([A-Za-z0-9_]+)$")


def _split(type_name: str) -> tuple[str, str]:
    """("sensor_msgs", "Imu") for ``sensor_msgs/msg/Imu`` or ``sensor_msgs/Imu``."""
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise ConfigError(f"{type_name!r} is not a ROS 2 message type name; write it as package/msg/Type")
    return m.group(1), m.group(2)


def _prefixes(package: str) -> list[Path]:
    """Install prefixes that may hold ``share/<package>``: AMENT_PREFIX_PATH, then the
    prefix of the package's Python module (a wheel install), then this Python's."""
    out = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    try:
        mod = importlib.import_module(package)
        f = getattr(mod, "__file__", None)
        if f:
            # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py
            out.append(Path(f).resolve().parents[4])
    except (ImportError, IndexError):
        pass
    out.append(Path(sys.prefix))
    return out


@lru_cache(maxsize=None)
def msg_file(type_name: str) -> Path:
    """The installed ``.msg`` file of ``type_name`` (``pkg/msg/Type``); ConfigError if none."""
    package, name = _split(type_name)
    tried = []
    for prefix in _prefixes(package):
        p = prefix / "share" / package / "msg" / f"{name}.msg"
        if p.is_file():
            return p
        tried.append(str(p.parent))
    raise ConfigError(
        f"no .msg definition of {type_name} (looked in {', '.join(dict.fromkeys(tried))}); "
        "install the ros2 extra: pip install -e '.[ros2]'"
    )


def msg_dependencies(text: str, package: str) -> list[str]:
    """The message types a ``.msg`` text's fields use, as ``pkg/Type``, sorted, each once.

    A field line starts with its type (``geometry_msgs/Quaternion orientation``,
    ``float64[9] covariance``, ``string<=8 name``); a type without a package
    is in ``package``.  Comments, constants of built-in types and blank lines
    add nothing.
    """
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = line.split()[0]
        base = re.split(r"[\[<]", token, maxsplit=1)[0]  # drop [N], [], [<=N] and <=N bounds
        if base in PRIMITIVES:
            continue
        if "/" in base:
            pkg, name = _split(base)
        else:
            pkg, name = package, base
        deps.add(f"{pkg}/{name}")
    return sorted(deps)


@lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` (``pkg/msg/Type``), as rosbag2 writes it."""
    seen: set[str] = set()

    def text_of(pkg_type: str) -> str:
        package, _ = _split(pkg_type)
        text = msg_file(pkg_type).read_text(encoding="utf-8")
        out = text
        for dep in msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            out += f"\n{DELIMITER}\nMSG: {dep}\n" + text_of(dep)
        return out

    return text_of(type_name)
