"""The seed's worked 2-DOF example (section 1.3), numerically, on the real planar2 model."""

from __future__ import annotations

import numpy as np

from rrc.cli import main
from rrc.law.svd import jacobian_svd, null_space_basis
from rrc.models import Kinematics, load_robot


def _xy_jacobian_at_zero() -> np.ndarray:
    _, _, jacobian = Kinematics(load_robot("planar2")).update(np.zeros(2))
    return jacobian[:2]


def test_jacobian_at_stretched_configuration():
    assert np.allclose(_xy_jacobian_at_zero(), [[0.0, 0.0], [2.0, 1.0]], atol=1e-12)


def test_svd_matches_the_seed():
    svd = jacobian_svd(_xy_jacobian_at_zero())
    assert np.allclose(svd.sigma, [np.sqrt(5.0), 0.0], atol=1e-12)
    # Range u1 = (0, 1) and row v1 = (2, 1)/sqrt 5, null row v2 = (-1, 2)/sqrt 5, up to sign.
    assert np.allclose(np.abs(svd.U[:, 0]), [0.0, 1.0], atol=1e-12)
    assert np.allclose(abs(svd.Vt[0] @ np.array([2.0, 1.0]) / np.sqrt(5.0)), 1.0)
    null = null_space_basis(svd, 1e-9)
    assert null.shape == (2, 1)
    assert np.allclose(abs(null[:, 0] @ np.array([-1.0, 2.0]) / np.sqrt(5.0)), 1.0)
    # And U S V^T rebuilds J.
    rebuilt = svd.U[:, :2] @ np.diag(svd.sigma) @ svd.Vt[:2]
    assert np.allclose(rebuilt, _xy_jacobian_at_zero(), atol=1e-12)


def test_null_motion_gives_zero_tip_velocity():
    # Joint rates (-1, 2) rad/s: the tip does not move.
    assert np.allclose(_xy_jacobian_at_zero() @ np.array([-1.0, 2.0]), 0.0, atol=1e-12)


def test_rrc_inspect_prints_the_seed_example(capsys):
    assert main(["inspect", "--robot", "planar2", "--q", "0", "0"]) == 0
    out = capsys.readouterr().out
    assert "S = [2.236068 0.      ]" in out
    assert "manipulability = 0" in out
    null_block = out.split("null-space basis")[1]
    values = [float(v) for v in null_block.split("=")[1].replace("[", " ").replace("]", " ")
              .split()]
    assert np.allclose(np.abs(values), [1 / np.sqrt(5), 2 / np.sqrt(5)], atol=1e-6)
    assert values[0] * values[1] < 0  # (-1, 2) up to sign
