"""Where an arm's TCP can go, computed on its kinematics alone (no controller, no simulation).

- `descend`: damped least squares from a configuration towards a TCP position (and
  optionally a rotation), clipped to the joint limits: the plain local method a
  target "reachable from this start" must satisfy (the demo target's test uses the
  same). It is not any controller of this project, so a reach it validates says
  nothing in favour of one.
- `closest_reachable`: the distance from a point to the arm's reachable set (its
  TCP over the joint limits), by seeded multi-start bounded least squares (the
  residual of an ``expect = "closest"`` reach on any arm).
- `crossing_direction`: at a singular configuration, the joint direction across the
  singular set (the signed normal of the smallest singular value's zero set).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from rrc.models.blas import single_threaded
from rrc.models.kinematics import Kinematics
from rrc.models.singularities import MASK_ROWS

#: Damping of `descend`'s least-squares steps [m or rad].
DAMPING = 1e-3
#: Largest joint step of one `descend` iteration [rad or m].
MAX_STEP = 0.05
#: `closest_reachable`: starts besides the given ones (uniform within the limits).
CLOSEST_STARTS = 24
#: Step of the Jacobian's central differences in `crossing_direction` [rad or m].
DIFFERENCE_STEP = 1e-6


@dataclass(frozen=True)
class Descent:
    """Where `descend` ended.

    Attributes:
        q: The last configuration, within the limits [rad, m].
        position_error: TCP distance to the target position there [m].
        orientation_error: Angle to the target rotation [rad] (0 without one).
        path: Every iterate, start first, shape (k, n).
    """

    q: np.ndarray
    position_error: float
    orientation_error: float
    path: np.ndarray


def descend(kinematics: Kinematics, start: np.ndarray, position: np.ndarray,
            rotation: np.ndarray | None = None, *, planar: bool = False,
            iterations: int = 300, tolerance: float = 1e-9) -> Descent:
    """Damped least squares from `start` to the target, the joints clipped to their limits.

    Args:
        kinematics: The arm's kinematics.
        start: Initial configuration [rad, m].
        position: Target TCP position [m] (x, y only when `planar`).
        rotation: Target TCP rotation, or None for the position alone.
        planar: The task is x, y only.
        iterations: Most iterations.
        tolerance: Stop when the task error's norm is below this.
    """
    robot = kinematics.robot
    rows = list(MASK_ROWS["planar_xy" if planar else ("pose" if rotation is not None
                                                       else "position")])
    q = np.clip(np.array(start, dtype=float), robot.lower, robot.upper)
    path = [q.copy()]
    for _ in range(iterations):
        error = _error(kinematics, q, position, rotation)[rows]
        if np.linalg.norm(error) < tolerance:
            break
        jacobian = kinematics.tcp_jacobian(q)[rows]
        step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T
                                            + DAMPING**2 * np.eye(len(rows)), error)
        largest = float(np.abs(step).max())
        if largest > MAX_STEP:
            step *= MAX_STEP / largest
        q = np.clip(q + step, robot.lower, robot.upper)
        path.append(q.copy())
    error = _error(kinematics, q, position, rotation)
    linear = error[:2] if planar else error[:3]
    return Descent(q=q, position_error=float(np.linalg.norm(linear)),
                   orientation_error=0.0 if rotation is None else float(np.linalg.norm(error[3:])),
                   path=np.array(path))


def track_line(kinematics: Kinematics, start: np.ndarray, position: np.ndarray,
               rotation: np.ndarray | None = None, *, planar: bool = False,
               step: float = 0.01, angle_step: float = 0.05) -> Descent | None:
    """`descend` along the straight line from the start's TCP pose to the target, or None.

    The path a resolved-rate law asks of the arm: the TCP position moves on the
    segment, the rotation turns about one axis (slerp). Waypoints every `step` [m]
    and `angle_step` [rad]; each is tracked from the last solution, clipped to the
    limits. None when a waypoint is missed (by 1e-4 m or 1e-3 rad: the line leaves
    the reachable set, e.g. through a hole around the base, or through poses a
    5-joint arm cannot take); else the final `descend`, its ``path`` every iterate.
    """
    start_position, start_rotation = kinematics.tcp_pose(start)
    position = np.asarray(position, dtype=float)
    turn = np.zeros(3) if rotation is None else pin.log3(rotation @ start_rotation.T)
    distance = float(np.linalg.norm((position - start_position)[:2 if planar else 3]))
    count = max(1, math.ceil(distance / step), math.ceil(float(np.linalg.norm(turn))
                                                        / angle_step))
    q, path = np.array(start, dtype=float), [np.array(start, dtype=float)]
    for i in range(1, count + 1):
        s = i / count
        waypoint = start_position + s * (position - start_position)
        waypoint_rotation = None if rotation is None else pin.exp3(s * turn) @ start_rotation
        last = i == count
        descent = descend(kinematics, q, waypoint, waypoint_rotation, planar=planar,
                          iterations=600 if last else 100, tolerance=1e-10 if last else 1e-6)
        if not last and (descent.position_error > 1e-4 or descent.orientation_error > 1e-3):
            return None
        q = descent.q
        path.extend(descent.path[1:])
    return Descent(q=q, position_error=descent.position_error,
                   orientation_error=descent.orientation_error, path=np.array(path))


def _error(kinematics: Kinematics, q: np.ndarray, position: np.ndarray,
           rotation: np.ndarray | None) -> np.ndarray:
    """The task error [position; orientation] at `q`, world axes (LOCAL_WORLD_ALIGNED)."""
    tcp, tcp_rotation = kinematics.tcp_pose(q)
    angular = np.zeros(3) if rotation is None else pin.log3(rotation @ tcp_rotation.T)
    return np.concatenate([np.asarray(position, dtype=float) - tcp, angular])


@single_threaded
def closest_reachable(kinematics: Kinematics, point: np.ndarray, *, starts: int = CLOSEST_STARTS,
                      seed: int = 0, extra_starts: tuple[np.ndarray, ...] = ()
                      ) -> tuple[float, np.ndarray]:
    """The distance [m] from `point` to the TCP's reachable set, and a configuration there.

    Bounded L-BFGS-B on the squared distance over the joint limits from the
    `extra_starts` and `starts` seeded uniform ones; the smallest minimum wins.
    """
    robot = kinematics.robot
    point = np.asarray(point, dtype=float)
    bounds = list(zip(robot.lower, robot.upper, strict=True))

    def objective(q: np.ndarray) -> tuple[float, np.ndarray]:
        tcp = kinematics.tcp_pose(q)[0]
        difference = tcp - point
        gradient = 2.0 * kinematics.tcp_jacobian(q)[:3].T @ difference
        return float(difference @ difference), gradient

    rng = np.random.default_rng(seed)
    best, best_q = math.inf, robot.home.copy()
    for start in [*extra_starts, *rng.uniform(robot.lower, robot.upper, (starts, robot.nq))]:
        result = minimize(objective, np.clip(start, robot.lower, robot.upper), jac=True,
                          method="L-BFGS-B", bounds=bounds,
                          options={"ftol": 1e-14, "gtol": 1e-10, "maxiter": 300})
        value = math.sqrt(max(float(result.fun), 0.0))
        if value < best:
            best, best_q = value, np.clip(result.x, robot.lower, robot.upper)
    return best, best_q


def crossing_direction(kinematics: Kinematics, q: np.ndarray, mask: str) -> np.ndarray:
    """The unit joint direction across the singular set at the singular `q`.

    With ``(u, v)`` the singular vectors of the smallest singular value ``sigma_k`` of
    the masked Jacobian, ``d sigma_k / d q_i = u^T (dJ/dq_i) v`` (central differences of
    J): its sign is consistent along the set's normal, unlike the slopes of ``sigma_k``
    itself, which has a kink (``|.|``) there.
    """
    robot = kinematics.robot
    rows = list(MASK_ROWS[mask])
    k = min(len(rows), robot.nq)
    u, _, vt = np.linalg.svd(kinematics.tcp_jacobian(q)[rows])
    left, right = u[:, k - 1], vt[k - 1]
    normal = np.zeros(robot.nq)
    for i in range(robot.nq):
        step = np.zeros(robot.nq)
        step[i] = DIFFERENCE_STEP
        derivative = (kinematics.tcp_jacobian(q + step)[rows]
                      - kinematics.tcp_jacobian(q - step)[rows]) / (2.0 * DIFFERENCE_STEP)
        normal[i] = left @ derivative @ right
    norm = float(np.linalg.norm(normal))
    if norm == 0.0:
        return normal
    normal /= norm
    return normal if normal[np.argmax(np.abs(normal))] >= 0.0 else -normal
