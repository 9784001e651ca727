"""The built-in robots' names, and how a robot file is told apart (plain data, for the CLI)."""

from pathlib import PurePath

#: The built-in robots: each is a robot file shipped in ``models/robots/<name>.toml``.
ROBOT_NAMES = ("planar2", "panda", "ur5", "ur10", "z1", "so100")
#: File name endings of a robot file, a URDF and an MJCF.
ROBOT_FILE_SUFFIXES = (".toml",)
URDF_SUFFIXES = (".urdf",)
MJCF_SUFFIXES = (".xml", ".mjcf")
#: What ``--robot`` / ``robot =`` accept, for help texts.
ROBOT_HELP = (f"one of {', '.join(ROBOT_NAMES)}, a robot file (.toml), or a URDF/MJCF "
              f"file (.urdf, .xml) with its TCP frame")


def is_robot_path(value: str) -> bool:
    """Whether `value` names a file (robot file, URDF or MJCF) rather than a built-in."""
    return PurePath(value).suffix.lower() in (*ROBOT_FILE_SUFFIXES, *URDF_SUFFIXES,
                                              *MJCF_SUFFIXES)
