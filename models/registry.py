"""The robots: built-in names (robot files shipped in ``models/robots/``) or the user's files.

A robot is named by one of `ROBOT_NAMES`, by a robot file (``*.toml``, see
`rrc.models.robot_file`), or by a URDF (``*.urdf``) / MJCF (``*.xml``) path with its
TCP frame. Each is loaded once per process and shared (read-only): the same name,
file or (file, TCP) gives the same `Robot` object, which is what caches and checks
compare (two robots are the same robot when they are the same object).
"""

from __future__ import annotations

from pathlib import Path

from rrc.common.errors import RobotFileError, UnknownName
from rrc.models.names import ROBOT_NAMES, is_robot_path
from rrc.models.robot import Robot

#: A file under example-robot-data's ``robots/`` folder: ``example-robot-data:<path>``.
EXAMPLE_ROBOT_DATA = "example-robot-data:"
#: Where the built-in robot files are.
ROBOTS_DIR = Path(__file__).with_name("robots")
ROBOT_FILE_SUFFIX = ".toml"


def robot_file_path(name: str) -> Path:
    """The shipped robot file of the built-in robot `name`."""
    return ROBOTS_DIR / f"{name}{ROBOT_FILE_SUFFIX}"


def load_robot(name: str | Path, tcp: str | None = None, *, tcp_key: str = "tcp") -> Robot:
    """The robot `name` names (one shared, read-only instance per name or file).

    Args:
        name: One of `ROBOT_NAMES`, a robot file (``.toml``), or a URDF/MJCF path; a
            path may be ``example-robot-data:<path in its robots/ folder>``.
        tcp: The TCP frame, for a URDF/MJCF path only.
        tcp_key: How `tcp` is named in errors (``--tcp`` on the command line).

    Raises:
        UnknownName: `name` is neither a built-in nor a file name.
        RobotFileError: The file is bad (one line naming the file and the key), or a
            TCP was given for a built-in or a robot file.
        ModelError: A built-in robot's description files are missing.
    """
    from rrc.models.robot_file import cached_bare, cached_robot_file

    label = str(name)
    if label in ROBOT_NAMES:
        if tcp is not None:
            raise RobotFileError(label, None, tcp_key,
                                 "a built-in robot has its TCP; leave it out")
        return cached_robot_file(robot_file_path(label))
    if not is_robot_path(label):
        raise UnknownName("robot", label, (*ROBOT_NAMES, "a .toml robot file",
                                           "a .urdf/.xml file with its TCP"))
    if label.startswith(EXAMPLE_ROBOT_DATA):  # a file of example-robot-data's robots/ folder
        from rrc.common.errors import ModelError
        from rrc.models import example_robot_data

        try:
            path = example_robot_data.robot_file(label.removeprefix(EXAMPLE_ROBOT_DATA))
        except ModelError as error:
            raise RobotFileError(label, None, "source", str(error)) from None
    else:
        path = Path(label).expanduser()
    if path.suffix.lower() == ROBOT_FILE_SUFFIX:
        if tcp is not None:
            raise RobotFileError(label, None, tcp_key,
                                 "a robot file names its TCP (key tcp); leave it out")
        if not path.is_file():
            raise RobotFileError(label, None, "file", _not_a_file(path))
        return cached_robot_file(path.resolve())
    if not path.is_file():
        raise RobotFileError(label, None, "source", _not_a_file(path))
    return cached_bare(path.resolve(), tcp or "", tcp_key)


def _not_a_file(path: Path) -> str:
    """Why `path`, which is not a regular file, cannot be read as a robot."""
    if path.exists():
        from rrc.models.robot_file import not_a_regular_file

        return not_a_regular_file(path)
    return f"no such file ({path})"
