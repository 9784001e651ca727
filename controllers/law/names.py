"""The law's names: inverse policies and task masks (plain data, read by the command line too).

Twists are ordered ``[v_x, v_y, v_z, w_x, w_y, w_z]`` in the world frame; a task mask
names the rows of it that are controlled.
"""

#: Inverse policies, by name. See ``inverse_policies.py``.
POLICY_NAMES = ("pinv", "dls", "adaptive", "filtered")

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
