"""The controllers by name (what ``--controller`` and a suite's ``controller`` accept).

- ``guarded`` (default): adaptive damping, singularity guard, position-limit
  braking, velocity and acceleration caps, null-space posture.
- ``pinv``: the seed's truncated pseudo-inverse, no guards (shows the spikes).
- ``dls``: constant-damping least squares, no guards.
- ``mink``, ``pink``, ``servo``: peer controllers (mink's and pink's QPs, MoveIt
  Servo's law) on the same loop and measurements (``peers/``).

Plain data, so that the command line can list them without importing the law.
"""

#: The base parameters of each resolved-rate controller (before user overrides).
PRESETS: dict[str, dict[str, object]] = {
    "guarded": {"policy": "adaptive", "guarded": True},
    "pinv": {"policy": "pinv", "guarded": False},
    "dls": {"policy": "dls", "guarded": False},
}

#: The peer controllers, by name.
PEER_NAMES = ("mink", "pink", "servo")

CONTROLLER_NAMES = tuple(PRESETS) + PEER_NAMES
