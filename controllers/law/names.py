"""The law's names: inverse policies and task masks (plain data, read by the command line too).

Twists are ordered ``[v_x, v_y, v_z, w_x, w_y, w_z]`` in the world frame; a task mask
names the rows of it that are controlled.
"""

#: Inverse policies, by name. See ``inverse_policies.py``.
POLICY_NAMES = ("pinv", "dls", "adaptive", "filtered")

#: Paths a pose task's twist follows, by name: ``straight`` the TCP point on the straight
#: line while the frame turns about its own origin; ``screw`` the SE(3) geodesic (the
#: frame turns about one fixed screw axis: the body twist ``log6(T^-1 T_target)`` of
#: mink's and pink's frame tasks, ``task.screw_position_error``).
POSE_PATHS = ("straight", "screw")

#: Task masks by name: the twist rows each one controls.
TASK_ROWS: dict[str, tuple[int, ...]] = {
    "planar_xy": (0, 1),
    "position": (0, 1, 2),
    "pose": (0, 1, 2, 3, 4, 5),
}

#: The same rows as slices (each mask is a run of rows from the first): views, not copies.
TASK_SLICES: dict[str, slice] = {
    name: slice(rows[0], rows[-1] + 1) for name, rows in TASK_ROWS.items()
}
assert all(rows == tuple(range(len(rows))) for rows in TASK_ROWS.values())
