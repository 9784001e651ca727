"""The built-in robots' names (plain data, read by the command line too)."""

ROBOT_NAMES = ("planar2", "panda", "ur5")
