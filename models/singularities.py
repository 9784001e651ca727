"""Singular configurations of any arm, found by search rather than written down.

`find_singularities` minimises the smallest singular value of the masked TCP
Jacobian (``sigma_k``, k = min(task rows, joints)) from many seeded starts within
the joint limits (scipy's L-BFGS-B on ``sigma_k^2``, bounded by the limits), keeps
the minima below `SINGULAR_SIGMA`, and clusters them:

- the joints involved are those whose motion restores the rank to first order:
  ``|d sigma_k / d q_i|`` (one-sided differences, sigma_k being ~0 there) at least
  `INVOLVED_FRACTION` of the largest;
- two minima are one singular configuration when they involve the same joints and
  the involved joints' values differ by less than `CLUSTER_RADIUS` (revolute
  differences taken modulo 2 pi: q and q + 2 pi are the same pose).

Each cluster is reported by its member of smallest sigma_k, with the lost task
direction ``u_k`` (the left singular vector of sigma_k, in the task rows, world
axes, sign fixed so its largest entry is positive) and the joint motion that does
nothing there, ``v_k``. The same robot, mask, count and seed give the same list.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from rrc.models.blas import single_threaded
from rrc.models.kinematics import Kinematics
from rrc.models.robot import Robot

#: Task rows of each mask (the same as `controllers.task.TASK_ROWS`; a test checks).
MASK_ROWS = {"pose": (0, 1, 2, 3, 4, 5), "position": (0, 1, 2), "planar_xy": (0, 1)}
ROW_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz")
#: A minimum is singular below this smallest singular value [m/rad or 1].
SINGULAR_SIGMA = 1e-6
#: A joint is involved when its sigma derivative is at least this fraction of the largest.
INVOLVED_FRACTION = 0.1
#: Minima of the same joints closer than this in the involved joints are one [rad].
CLUSTER_RADIUS = 0.25
#: Step of the one-sided differences of sigma [rad or m].
DERIVATIVE_STEP = 1e-5
DEFAULT_STARTS = 64


@dataclass(frozen=True, eq=False)
class Singularity:
    """One singular configuration found.

    Attributes:
        q: The configuration [rad, m], within the limits.
        sigma_min: Its smallest singular value of the masked Jacobian.
        rank_loss: How many singular values are below `SINGULAR_SIGMA` there.
        joints: Names of the joints involved (whose motion restores the rank).
        gradient: ``|d sigma_k / d q_i|`` per joint at ``q``.
        direction: The lost task direction ``u_k`` (task rows, world axes), unit.
        null_motion: The joint motion ``v_k`` that moves the TCP not at all there, unit.
        rows: The names of the task rows ``direction`` is over.
        hits: How many starts ended in this cluster.
        family: Index of its family: clusters whose involved joints nest (one set within
            the other, the smaller of at least two joints) are one family, such as the
            UR5's shoulder singularity, a surface in (q2, q3, q4); numbered by hits.
    """

    q: np.ndarray
    sigma_min: float
    rank_loss: int
    joints: tuple[str, ...]
    gradient: np.ndarray
    direction: np.ndarray
    null_motion: np.ndarray
    rows: tuple[str, ...]
    hits: int
    family: int = 0

    def describe(self) -> str:
        """One line: the joints, sigma, u_k and q."""
        pairs = zip(self.rows, self.direction, strict=True)
        direction = ", ".join(f"{name} {x:+.3f}" for name, x in pairs if abs(x) >= 0.005)
        q = ", ".join(f"{x:.4f}" for x in self.q)
        joints = ", ".join(self.joints) or "-"
        return (f"family {self.family}: joints {joints}: sigma_min {self.sigma_min:.2e}"
                f"{f' (rank -{self.rank_loss})' if self.rank_loss > 1 else ''}, "
                f"lost u_k = [{direction}], {self.hits} hits, q = [{q}]")


def sigma_values(kinematics: Kinematics, q: np.ndarray, rows: tuple[int, ...]) -> np.ndarray:
    """Singular values of the masked TCP Jacobian at `q`, largest first."""
    jacobian = kinematics.tcp_jacobian(q)[list(rows)]
    return np.linalg.svd(jacobian, compute_uv=False)


@single_threaded
def find_singularities(robot: Robot, mask: str = "pose", *, starts: int = DEFAULT_STARTS,
                       seed: int = 0, margin: float = 0.0) -> list[Singularity]:
    """The distinct singular configurations found from `starts` seeded starts.

    Args:
        robot: The arm.
        mask: ``pose``, ``position`` or ``planar_xy`` (the task rows).
        starts: Number of seeded starting configurations (uniform within the limits).
        seed: Seed of the starts.
        margin: Search this far inside the limits [rad, m] (at most a quarter of a
            joint's range): configurations a reach can start from (a start on a limit
            is pushed back by the simulated limit).

    Returns:
        The clusters, most hits first (ties: smaller sigma first).

    Raises:
        ValueError: An unknown mask or a non-positive number of starts.
    """
    if mask not in MASK_ROWS:
        raise ValueError(f"mask: unknown {mask!r}; allowed: {', '.join(MASK_ROWS)}")
    if starts < 1:
        raise ValueError("starts: must be at least 1")
    rows = MASK_ROWS[mask]
    kinematics = Kinematics(robot)
    k = min(len(rows), robot.nq)
    revolute = np.array([kind != "prismatic" for kind in robot.joint_kinds])
    inset = np.minimum(max(margin, 0.0), (robot.upper - robot.lower) / 4.0)
    lower, upper = robot.lower + inset, robot.upper - inset
    bounds = list(zip(lower, upper, strict=True))

    def objective(q: np.ndarray) -> float:
        return float(sigma_values(kinematics, q, rows)[k - 1] ** 2)

    rng = np.random.default_rng(seed)
    minima = []
    for start in rng.uniform(robot.lower, robot.upper, (starts, robot.nq)):
        result = minimize(objective, np.clip(start, lower, upper), method="L-BFGS-B",
                          bounds=bounds, options={"ftol": 1e-30, "gtol": 1e-14, "maxiter": 400})
        q = np.clip(result.x, lower, upper)
        sigma = math.sqrt(max(objective(q), 0.0))
        if sigma < SINGULAR_SIGMA:
            minima.append((sigma, q))
    minima.sort(key=lambda item: item[0])

    clusters: list[dict] = []
    for sigma, q in minima:
        gradient = _sigma_gradient(kinematics, q, rows, k, robot)
        involved = tuple(np.flatnonzero(gradient >= INVOLVED_FRACTION * gradient.max()))
        for cluster in clusters:
            if cluster["involved"] == involved and _close(cluster["q"], q, involved, revolute):
                cluster["hits"] += 1
                break
        else:
            clusters.append({"q": q, "sigma": sigma, "involved": involved,
                             "gradient": gradient, "hits": 1})
    found = []
    for cluster in clusters:
        q = cluster["q"]
        jacobian = kinematics.tcp_jacobian(q)[list(rows)]
        u, s, vt = np.linalg.svd(jacobian)
        direction, null_motion = _signed(u[:, k - 1]), _signed(vt[k - 1])
        found.append(Singularity(
            q=q, sigma_min=cluster["sigma"], rank_loss=int(np.sum(s[:k] < SINGULAR_SIGMA)),
            joints=tuple(robot.joint_names[i] for i in cluster["involved"]),
            gradient=cluster["gradient"], direction=direction, null_motion=null_motion,
            rows=tuple(ROW_NAMES[r] for r in rows), hits=cluster["hits"]))
    found.sort(key=lambda s: (-s.hits, s.sigma_min))
    return _with_families(found)


def _with_families(found: list[Singularity]) -> list[Singularity]:
    """`found` with family numbers, grouped by family (families by total hits)."""
    import dataclasses

    families: list[set[str]] = []
    labels = []
    for singularity in found:
        joints = set(singularity.joints)
        for index, members in enumerate(families):
            smaller = min(len(joints), len(members))
            if smaller >= 2 and (joints <= members or members <= joints):
                families[index] = members | joints
                labels.append(index)
                break
        else:
            families.append(joints)
            labels.append(len(families) - 1)
    hits = [sum(s.hits for s, label in zip(found, labels, strict=True) if label == i)
            for i in range(len(families))]
    order = sorted(range(len(families)), key=lambda i: -hits[i])
    rank = {family: position for position, family in enumerate(order)}
    labelled = [dataclasses.replace(s, family=rank[label])
                for s, label in zip(found, labels, strict=True)]
    return sorted(labelled, key=lambda s: (s.family, -s.hits, s.sigma_min))


def _sigma_gradient(kinematics: Kinematics, q: np.ndarray, rows: tuple[int, ...], k: int,
                    robot: Robot) -> np.ndarray:
    """``|d sigma_k / d q_i|`` by one-sided differences inward of the limits."""
    base = sigma_values(kinematics, q, rows)[k - 1]
    gradient = np.zeros(robot.nq)
    for i in range(robot.nq):
        slopes = []
        for sign in (1.0, -1.0):
            step = q.copy()
            step[i] += sign * DERIVATIVE_STEP
            if robot.lower[i] <= step[i] <= robot.upper[i]:
                slopes.append(abs(sigma_values(kinematics, step, rows)[k - 1] - base)
                              / DERIVATIVE_STEP)
        gradient[i] = max(slopes, default=0.0)
    return gradient


def _close(a: np.ndarray, b: np.ndarray, involved: tuple[int, ...], revolute: np.ndarray
           ) -> bool:
    index = list(involved)
    difference = a[index] - b[index]
    turn = revolute[index]
    difference[turn] = (difference[turn] + math.pi) % (2.0 * math.pi) - math.pi
    return bool(np.all(np.abs(difference) < CLUSTER_RADIUS))


def _signed(vector: np.ndarray) -> np.ndarray:
    """`vector` with the sign that makes its largest-magnitude entry positive."""
    return vector if vector[np.argmax(np.abs(vector))] >= 0 else -vector



@single_threaded
def singular_near(robot: Robot, singularity: Singularity, toward: np.ndarray,
                  mask: str = "pose", *, margin: float = 0.0) -> tuple[np.ndarray, float]:
    """`toward` with the joints involved in `singularity` moved back onto its singular set.

    Starts from `toward` (e.g. home) with the involved joints set to the singularity's
    values, then minimises sigma_k^2 over those joints only (bounded L-BFGS-B, `margin`
    inside the limits as in `find_singularities`). Returns the configuration and its
    sigma_k, which is not singular when the set depends on the other joints too.
    """
    rows = MASK_ROWS[mask]
    kinematics = Kinematics(robot)
    k = min(len(rows), robot.nq)
    involved = [robot.joint_names.index(name) for name in singularity.joints]
    inset = np.minimum(max(margin, 0.0), (robot.upper - robot.lower) / 4.0)
    lower, upper = robot.lower + inset, robot.upper - inset
    q = np.clip(np.asarray(toward, dtype=float), lower, upper)
    q[involved] = np.clip(singularity.q[involved], lower[involved], upper[involved])

    def sigma_squared(x: np.ndarray) -> float:
        full = q.copy()
        full[involved] = x
        return float(sigma_values(kinematics, full, rows)[k - 1] ** 2)

    if involved:
        result = minimize(sigma_squared, q[involved], method="L-BFGS-B",
                          bounds=list(zip(lower[involved], upper[involved], strict=True)),
                          options={"ftol": 1e-30, "gtol": 1e-14, "maxiter": 400})
        q[involved] = np.clip(result.x, lower[involved], upper[involved])
    return q, float(sigma_values(kinematics, q, rows)[k - 1])
