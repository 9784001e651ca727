"""The arm's contacts: MuJoCo's collision detection, replayed at given joint positions.

An *arm contact* is a MuJoCo contact with at least one robot geom: the arm against
the table, the floor (body ``world``), an obstacle or itself. The pairs the scene
excludes (parent and child, the maker's SRDF matrix) never count.

Contacts depend on the positions only, so ``ContactCounter`` finds them by running
``mj_kinematics`` + ``mj_collision`` at a ``q`` on a scratch ``MjData`` of a
simulation's model: what the simulation itself holds after a step that ended at
that ``q`` (``Simulation.step`` ends with the new state's collision pass), without
touching its state. ``rrc.loop.closed_loop.run_reach`` uses it after the loop for
the ``arm_contacts`` of every run (see ``replay``), and the random-reach generator
for collision-free starts and goals.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from rrc.scenes.scene import PREFIX
from rrc.scenes.simulation import Simulation


class ArmContacts(NamedTuple):
    """The arm's contacts over a run.

    Attributes:
        steps: Control steps after which the arm touched something (the state
            each step ended in; the start is not a step).
        at_start: The start state already had an arm contact.
        first_step: Index of the first control step that ended in contact, or None.
        pairs: Body-name pairs seen in contact, the start's too, sorted (e.g. ``("table",
            "robot/upper_arm_link")``, ``("robot/panda_leftfinger",
            "robot/panda_link2")``; the floor is ``world``).
        deepest: Largest penetration depth seen [m], the start's too (0 when none).
    """

    steps: int
    at_start: bool
    first_step: int | None
    pairs: tuple[tuple[str, str], ...]
    deepest: float

    @staticmethod
    def joined(parts: Sequence[ArmContacts], offsets: Sequence[int]) -> ArmContacts:
        """Consecutive runs' contacts as one run's (``offsets``: each run's first step)."""
        firsts = [part.first_step + offset for part, offset in zip(parts, offsets, strict=True)
                  if part.first_step is not None]
        return ArmContacts(
            steps=sum(part.steps for part in parts),
            at_start=bool(parts) and parts[0].at_start,
            first_step=min(firsts) if firsts else None,
            pairs=tuple(sorted({pair for part in parts for pair in part.pairs})),
            deepest=max((part.deepest for part in parts), default=0.0))


#: A run without any arm contact.
NO_CONTACTS = ArmContacts(steps=0, at_start=False, first_step=None, pairs=(), deepest=0.0)


class ContactCounter:
    """Finds the arm's contacts at given joint positions, on a simulation's model.

    Args:
        simulation: The world (its model: table, floor, obstacles); its state is
            neither read nor changed.
    """

    def __init__(self, simulation: Simulation):
        model = simulation.model
        self.model = model
        self.data = mujoco.MjData(model)
        joints = [model.joint(PREFIX + name).id for name in simulation.robot.joint_names]
        self._qpos_index = np.array(model.jnt_qposadr[joints])
        self._robot_geom = np.array([model.body(b).name.startswith(PREFIX)
                                     for b in model.geom_bodyid])

    def _collide(self, q: np.ndarray) -> np.ndarray:
        """The contacts at ``q`` [rad]: a mask over ``data.contact`` of the arm's ones."""
        model, data = self.model, self.data
        data.qpos[self._qpos_index] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        return self._robot_geom[data.contact.geom[:data.ncon]].any(axis=1)

    def touching(self, q: np.ndarray) -> bool:
        """True when the arm touches anything at ``q`` [rad]."""
        return bool(self._collide(np.asarray(q, dtype=float)).any())

    def contacts_at(self, q: np.ndarray) -> tuple[list[tuple[str, str]], float]:
        """Body-name pairs of the arm contacts at ``q`` [rad], and the deepest penetration [m]."""
        arm = self._collide(np.asarray(q, dtype=float))
        if not arm.any():
            return [], 0.0
        model, contact = self.model, self.data.contact
        bodies = model.geom_bodyid[contact.geom[:arm.shape[0]][arm]]
        depth = float(max(0.0, -contact.dist[:arm.shape[0]][arm].min()))
        return [(model.body(b1).name, model.body(b2).name) for b1, b2 in bodies], depth

    def replay(self, start: np.ndarray, after_steps: np.ndarray) -> ArmContacts:
        """``ArmContacts`` of a run: ``start`` [rad], then the state after each step.

        Args:
            start: (n,) joint positions at the start [rad].
            after_steps: (steps, n) joint positions each control step ended at [rad].
        """
        found, deepest = self.contacts_at(start)
        at_start, steps, first = bool(found), 0, None
        pairs: set[tuple[str, str]] = set(found)
        for i, q in enumerate(np.asarray(after_steps, dtype=float)):
            found, depth = self.contacts_at(q)
            if found:
                steps += 1
                first = i if first is None else first
                pairs.update(found)
                deepest = max(deepest, depth)
        return ArmContacts(steps, at_start, first, tuple(sorted(pairs)), deepest)
