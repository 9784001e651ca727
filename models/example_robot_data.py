"""Where the example-robot-data package keeps its robot descriptions.

example-robot-data ships no Python module: its URDFs and meshes are data files
installed under ``<site-packages>/cmeel.prefix/share/example-robot-data/``. The
folder is found at run time: there, else from the installed distribution's file list.
"""

from __future__ import annotations

import functools
import sysconfig
from importlib import metadata
from pathlib import Path
from xml.etree import ElementTree

from rrc.common.errors import ModelError

DISTRIBUTION = "example-robot-data"
PACKAGE = "example-robot-data"


@functools.cache
def share_dir() -> Path:
    """The folder holding the ``example-robot-data`` package folder.

    ``package://example-robot-data/<rest>`` mesh URIs resolve to ``share_dir() /
    "example-robot-data" / <rest>``.

    Raises:
        ModelError: The distribution is not installed or holds no package folder.
    """
    # Where the wheel puts it (beside this environment's packages): no file list to read.
    usual = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share"
    if (usual / PACKAGE / "package.xml").is_file():
        return usual
    try:
        dist = metadata.distribution(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        raise ModelError(
            f"{DISTRIBUTION} is not installed; install it with `pip install {DISTRIBUTION}`"
        ) from None
    for file in dist.files or ():
        if file.name == "package.xml" and file.parent.name == PACKAGE:
            package = Path(str(dist.locate_file(file))).parent
            if package.is_dir():
                return package.parent
    raise ModelError(
        f"{DISTRIBUTION} {dist.version} is installed but its '{PACKAGE}/package.xml' data "
        f"folder was not found; reinstall it with `pip install --force-reinstall {DISTRIBUTION}`"
    )


def robot_file(relative: str) -> Path:
    """The path of one file under example-robot-data's ``robots/`` folder.

    Args:
        relative: Path below ``robots/``, e.g. ``"panda_description/urdf/panda.urdf"``.

    Raises:
        ModelError: The package or the file is missing.
    """
    path = share_dir() / PACKAGE / "robots" / relative
    if not path.is_file():
        raise ModelError(f"{path} not found in the installed {DISTRIBUTION}")
    return path


def disabled_collisions(relative: str) -> tuple[tuple[str, str], ...]:
    """The link pairs an SRDF's collision matrix disables (``<disable_collisions>``).

    These are the pairs MoveIt's setup assistant found adjacent, never in
    collision over its sampled configurations, or always overlapping ("Default").

    Args:
        relative: Path below ``robots/``, e.g. ``"panda_description/srdf/panda.srdf"``.

    Raises:
        ModelError: The file is missing or is not valid XML.
    """
    path = robot_file(relative)
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as error:
        raise ModelError(f"{path} is not valid SRDF: {error}") from error
    return tuple((element.get("link1", ""), element.get("link2", ""))
                 for element in root.iter("disable_collisions"))
