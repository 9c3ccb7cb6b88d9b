"""The ``rosbags`` typestore the bag tools decode and encode with.

ROS 2 Jazzy's standard types come with rosbags; our cctm_msgs types, and any other installed
type rosbags lacks, are registered from their .msg files, found through the ament index
(``<prefix>/share/<pkg>/msg/<Name>.msg`` for the prefixes on AMENT_PREFIX_PATH, which
sourcing env.sh or a colcon install's setup script provides).
"""

from __future__ import annotations

from pathlib import Path

from ..topics import CCTM_TYPES
from .errors import BagError

__all__ = ["make_typestore", "ensure_type", "find_msg_file", "register_definition"]


def find_msg_file(msgtype: str) -> Path | None:
    """The installed .msg file of 'pkg/msg/Name' (None when not found)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_path

    try:
        pkg, kind, name = msgtype.split("/")
    except ValueError:
        return None
    if kind != "msg":
        return None
    try:
        share = get_package_share_path(pkg, print_warning=False)
    except (PackageNotFoundError, ValueError, OSError):  # OSError: AMENT_PREFIX_PATH not set
        return None
    path = share / "msg" / f"{name}.msg"
    return path if path.is_file() else None


def _referenced_types(fielddefs, name: str) -> set[str]:
    """The message types the fields of ``name`` use (one level deep)."""
    from rosbags.interfaces import Nodetype

    out: set[str] = set()

    def walk(spec):
        kind, arg = spec
        if kind == Nodetype.NAME:
            out.add(arg)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            walk(arg[0])

    for _, spec in fielddefs.get(name, ((), ()))[1]:
        walk(spec)
    return out


def ensure_type(typestore, msgtype: str) -> bool:
    """Make ``msgtype`` and the types it uses known to ``typestore``, from the installed
    .msg files when needed. False when some definition cannot be found."""
    from rosbags.typesys import get_types_from_msg

    pending, seen = [msgtype], set()
    while pending:
        name = pending.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in typestore.fielddefs:
            path = find_msg_file(name)
            if path is None:
                return False
            typestore.register(get_types_from_msg(path.read_text(), name))
        pending.extend(_referenced_types(typestore.fielddefs, name))
    return True


def make_typestore(*, with_cctm: bool = True):
    """A fresh ``rosbags`` typestore: ROS 2 Jazzy's standard types plus our cctm_msgs
    types from their installed .msg files (``BagError`` when those cannot be found)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if with_cctm:
        missing = [t for t in CCTM_TYPES if not ensure_type(store, t)]
        if missing:
            raise BagError(
                f"cannot find the message definitions of {', '.join(missing)} "
                "(share/cctm_msgs/msg/*.msg): build the workspace (make build) and source env.sh"
            )
    return store


def register_definition(typestore, msgtype: str, msgdef: str, encoding: str) -> None:
    """Register a type from a definition embedded in a bag (ros2msg or ros2idl text)."""
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if encoding in ("ros2idl", "omgidl"):
        typestore.register(get_types_from_idl(msgdef))
    else:
        typestore.register(get_types_from_msg(msgdef, msgtype))
