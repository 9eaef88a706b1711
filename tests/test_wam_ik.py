"""Closed-form IK of spherical-shoulder / spherical-wrist arms (the WAM), against pinocchio and the WAM's DH table."""

from __future__ import annotations

import numpy as np
import pytest
from test_robot_model import DATA, HOME7, toy_arm, toy_hand

from stairgrasp.services.robot_model import RobotModel, RobotModelError
from stairgrasp.services.robot_model.srs_ik import SphericalWristIK, SRSConfig


@pytest.fixture(scope="module")
def wam() -> RobotModel:
    from stairgrasp.adapters.stair2.robot import STAIR2

    return RobotModel.from_mjcf(STAIR2.mjcf_path, STAIR2.hand, STAIR2.arm_joints, STAIR2.ready_q)


def fk_targets(model: RobotModel, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = rng.uniform(model.arm_lower, model.arm_upper, (n, model.n_arm))
    T = np.array([model.fk_arm(x) for x in q])
    return q, T[:, :3, 3], T[:, :3, 2]


def test_detected_on_the_wam_and_not_where_the_structure_is_missing(wam: RobotModel) -> None:
    ik = wam.closed_form_ik
    assert ik is not None
    np.testing.assert_allclose(ik.shoulder, [0.0, 0.0, 1.05], atol=1e-12)  # J1/J2 axes meet at the DH base
    np.testing.assert_allclose(ik.wrist, [0.0, 0.0, 1.05 + 0.55 + 0.30], atol=1e-12)  # at q = 0, arm up
    assert ik.wrist_to_palm == pytest.approx(0.06 + 0.08)  # d7 + the flange-to-palm-surface offset
    from stairgrasp.services.robot_model.planar_ik import PlanarWristIK

    assert isinstance(toy_arm(5).closed_form_ik, PlanarWristIK)  # 5 joints shaped like the Katana: its solver
    text = (DATA / "toy_arm.xml").read_text().replace('<body name="palm_body" pos="0 0 0.06">',
                                                       '<body name="palm_body" pos="0.03 0 0.06">')
    off_axis = RobotModel.from_mjcf(text, toy_hand(), [f"j{i}" for i in range(1, 8)], HOME7)
    assert off_axis.closed_form_ik is None  # the palm is not on the roll axis
    assert off_axis.palm_roll_sign is None and wam.palm_roll_sign in (-1.0, 1.0)


def test_solutions_agree_with_fk_and_stay_in_limits(wam: RobotModel) -> None:
    rng = np.random.default_rng(20)
    _, P, O = fk_targets(wam, rng, 300)
    seeds = rng.uniform(wam.arm_lower, wam.arm_upper, (300, 7))
    q, ok = wam.closed_form_ik.solve(P, O, seeds)
    assert ok.mean() >= 0.95  # reachable by construction; a narrow feasible q3 interval may fall between samples
    for x, p, o in zip(q[ok], P[ok], O[ok]):
        T = wam.fk_arm(x)
        assert np.linalg.norm(T[:3, 3] - p) <= 1e-6
        assert np.linalg.norm(np.cross(T[:3, 2], o)) <= 1e-6 and T[:3, 2] @ o > 0
        assert np.all(x >= wam.arm_lower) and np.all(x <= wam.arm_upper)
    np.testing.assert_array_equal(q[:, 6][ok], np.clip(seeds[:, 6], wam.arm_lower[6], wam.arm_upper[6])[ok])


def test_seeded_with_the_answer_it_returns_the_answer(wam: RobotModel) -> None:
    """The nearest solution to a seed that is itself a solution is that seed (branches and 2 pi wraps)."""
    rng = np.random.default_rng(21)
    q_true, P, O = fk_targets(wam, rng, 200)
    q, ok = wam.closed_form_ik.solve(P, O, q_true)
    assert ok.all()
    np.testing.assert_allclose(q, q_true, atol=1e-6)


def test_agrees_with_the_wam_manual_dh_table(wam: RobotModel) -> None:
    from stairgrasp.adapters.stair2.dh import dh_fk

    rng = np.random.default_rng(22)
    _, P, O = fk_targets(wam, rng, 50)
    q, ok = wam.closed_form_ik.solve(P, O, np.tile(wam.home_q_arm, (50, 1)))
    assert ok.sum() >= 45
    T_world_base = wam.T_world_base
    for x, p, o in zip(q[ok], P[ok], O[ok]):
        T = T_world_base @ dh_fk(x)  # world flange from the manual's DH parameters
        np.testing.assert_allclose(T[:3, 2], o, atol=1e-6)
        np.testing.assert_allclose(T[:3, 3] + 0.08 * T[:3, 2], p, atol=1e-6)  # palm surface 80 mm out


def test_nearest_to_the_seed_among_the_family(wam: RobotModel) -> None:
    """With the seed's q3 reaching the target, no solution at that q3 is nearer the seed than the returned one:
    the configuration the target came from is such a solution."""
    rng = np.random.default_rng(23)
    q_true, P, O = fk_targets(wam, rng, 60)
    seeds = np.tile(wam.home_q_arm, (60, 1))
    seeds[:, 2] = q_true[:, 2]
    q, ok = wam.closed_form_ik.solve(P, O, seeds)
    assert ok.all()
    np.testing.assert_allclose(q[:, 2], q_true[:, 2], atol=1e-12)
    d = np.linalg.norm((q - seeds)[:, :6], axis=1)
    d_true = np.linalg.norm((q_true - seeds)[:, :6], axis=1)
    assert np.all(d <= d_true + 1e-9)
    assert np.any(d < d_true - 1e-3)  # another branch or wrap was nearer for some targets


def test_unreachable_targets_fail_and_rows_keep_their_seed(wam: RobotModel) -> None:
    P = np.array([[2.5, 0.0, 1.0], [0.6, 0.0, 0.9]])
    O = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    seeds = np.tile(wam.home_q_arm, (2, 1))
    q, ok = wam.closed_form_ik.solve(P, O, seeds)
    assert not ok[0] and ok[1]
    np.testing.assert_array_equal(q[0], seeds[0])


def test_seven_joint_toy_arm_without_elbow_offsets() -> None:
    arm = toy_arm(7)
    assert arm.closed_form_ik is not None
    rng = np.random.default_rng(24)
    q_true, P, O = fk_targets(arm, rng, 100)
    q, ok = arm.closed_form_ik.solve(P, O, q_true)
    assert ok.all()
    for x, p in zip(q, P):
        assert np.linalg.norm(arm.fk_arm(x)[:3, 3] - p) <= 1e-6


def test_config_is_validated() -> None:
    with pytest.raises(RobotModelError, match="q3_samples"):
        SRSConfig(q3_samples=0)
    with pytest.raises(RobotModelError, match="seed_weights"):
        SRSConfig(seed_weights=(1.0, 2.0))
    assert SphericalWristIK.from_model(toy_arm(5).ik_model, toy_arm(5).ik_palm_frame_id, np.zeros(5),
                                       np.ones(5)) is None


def test_compiled_solve_is_the_numpy_solve(wam: RobotModel) -> None:
    """``srs_kernel`` (the default) and the numpy form pick the same branch for every target: reachable ones,
    ones perturbed off the reachable set (the q3 grid's retry) and ones out of reach, from home and random
    seeds; the compiled palm check (product of exponentials) agrees with pinocchio's FK."""
    from stairgrasp.services.robot_model.srs_kernel import palm_rows

    rng = np.random.default_rng(22)
    q_true, P, O = fk_targets(wam, rng, 600)
    P = P + rng.normal(0.0, 0.05, P.shape) * (np.arange(600) % 3 == 1)[:, None]
    P[::7] += 2.0  # out of reach
    O = O + rng.normal(0.0, 0.3, O.shape) * (np.arange(600) % 3 == 2)[:, None]
    O /= np.linalg.norm(O, axis=1, keepdims=True)
    seeds = np.tile(wam.home_q_arm, (600, 1))
    seeds[300:] = rng.uniform(wam.arm_lower, wam.arm_upper, (300, 7))
    ik = wam.closed_form_ik
    q_c, ok_c = ik.solve(P, O, seeds)
    q_n, ok_n = ik.solve(P, O, seeds, compiled=False)
    np.testing.assert_array_equal(ok_c, ok_n)
    assert 0.3 < ok_c.mean() < 0.95  # both kinds of target occur
    np.testing.assert_allclose(q_c, q_n, atol=1e-9)
    p, z = palm_rows(q_true, ik.axes, ik.origins, ik.p0, ik.z0)
    T = np.array([wam.fk_arm(x) for x in q_true])
    np.testing.assert_allclose(p, T[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(z, T[:, :3, 2], atol=1e-12)
    np.testing.assert_allclose(ik.palm_poses(q_true), T, atol=1e-12)  # the whole pose (the search's rolls)
