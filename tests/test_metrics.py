"""Metrics on analytic cases: each expected value is derived by hand in the comment beside it."""

import numpy as np
import pytest

from scemos_jax.evaluate import metrics


def _standing(t=60, seed=0):
    rng = np.random.default_rng(seed)
    pose = rng.normal(size=(22, 3)) * 0.3
    pose[:, 1] = np.abs(pose[:, 1]) + 0.2
    return np.repeat(pose[None], t, axis=0)


def test_still_pose_has_zero_pfc():
    # No root acceleration at all: the per-sequence maximum is 0, so the score is 0 by definition.
    assert metrics.pfc(_standing(), fps=30) == 0.0


def test_pfc_sliding_feet_under_upward_acceleration():
    t = 40
    joints = _standing(t)
    frames = np.arange(t, dtype=np.float64)
    joints[:, 0, 1] += 0.001 * frames**2 / 2          # constant upward root acceleration: normalised to 1
    s = 0.01                                           # every foot joint slides s metres per frame along x
    for j in (7, 8, 10, 11):
        joints[:, j, 0] += s * frames
    # score per frame = min(left) * min(right) * 1 = s²; ×10⁴ → 1.0
    assert metrics.pfc(joints, fps=30) == pytest.approx(s * s * 1e4, rel=1e-9)
    # a batch of two copies and a list of different lengths give the same mean
    assert metrics.pfc(np.stack([joints, joints]), fps=30) == pytest.approx(1.0, rel=1e-9)
    assert metrics.pfc([joints, joints[:25]], fps=30) == pytest.approx(1.0, rel=1e-9)


def test_pfc_downward_acceleration_does_not_count():
    t = 40
    joints = _standing(t)
    frames = np.arange(t, dtype=np.float64)
    joints[:, 0, 1] -= 0.001 * frames**2 / 2   # falling: the clamped up component is 0, peak is 0
    for j in (7, 8, 10, 11):
        joints[:, j, 0] += 0.01 * frames
    assert metrics.pfc(joints, fps=30) == 0.0


def test_fid_of_a_set_with_itself_is_zero_and_shift_is_squared_distance():
    x = np.random.default_rng(0).normal(size=(500, 16))
    assert metrics.fid(x, x) == pytest.approx(0.0, abs=1e-6)
    shift = np.zeros(16)
    shift[3] = 2.0
    # Same covariance, means 2 apart: FID = ‖Δμ‖² = 4.
    assert metrics.fid(x, x + shift) == pytest.approx(4.0, rel=1e-6)


def test_frechet_distance_of_diagonal_gaussians_is_the_closed_form():
    # Commuting covariances: Tr((Σ₁Σ₂)^½) = Σ √(a·b), so the distance is Σ (√a − √b)² + ‖Δμ‖².
    a, b = np.array([1.0, 4.0, 9.0, 0.25]), np.array([4.0, 1.0, 9.0, 1.0])
    mu1, mu2 = np.zeros(4), np.array([1.0, 0.0, 2.0, 0.0])
    expected = ((np.sqrt(a) - np.sqrt(b)) ** 2).sum() + 5.0
    assert metrics.frechet_distance(mu1, np.diag(a), mu2, np.diag(b)) == pytest.approx(expected, rel=1e-12)


def test_frechet_distance_matches_the_matrix_square_root_for_non_commuting_covariances():
    import scipy.linalg

    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(6, 6)), rng.normal(size=(6, 6))
    s1, s2 = x @ x.T + 0.1 * np.eye(6), y @ y.T + 0.1 * np.eye(6)
    reference = np.trace(s1) + np.trace(s2) - 2.0 * np.real(np.trace(scipy.linalg.sqrtm(s1 @ s2)))
    assert metrics.frechet_distance(np.zeros(6), s1, np.zeros(6), s2) == pytest.approx(reference, rel=1e-9)


def test_diversity_of_two_points():
    x = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert metrics.diversity(x, num_pairs=50) == pytest.approx(5.0)


def test_time_shifted_copy_gives_known_mpjve_and_mpjpe():
    t, k, a = 50, 3, 0.002
    frames = np.arange(t + k, dtype=np.float64)
    joints = np.zeros((t + k, 22, 3))
    joints[..., 0] = 0.5 * a * frames[:, None] ** 2     # constant acceleration a along x
    pred, target = joints[k:], joints[:t]
    # Δp(f) = a(f + ½): the k-frame shift changes every velocity by a·k → MPJVE = a·k metres/frame.
    assert metrics.mpjve_mm(pred, target) == pytest.approx(a * k * 1e3, rel=1e-9)
    still = np.zeros((t, 22, 3))
    moved = still.copy()
    moved[..., 2] += 0.01
    assert metrics.mpjpe_mm(moved, still) == pytest.approx(10.0)
    assert metrics.mpjve_mm(moved, still) == pytest.approx(0.0)


def test_mpjpe_splits_into_pose_error_and_root_drift():
    rng = np.random.default_rng(0)
    target = rng.normal(size=(40, 22, 3))
    shifted = target + np.array([0.03, 0.5, 0.04])   # the whole body moved: 5 cm horizontally, 0.5 m up
    assert metrics.mpjpe_local_mm(shifted, target) == pytest.approx(0.0, abs=1e-9)
    assert metrics.root_drift_mm(shifted, target) == pytest.approx(50.0)
    bent = target.copy()
    bent[:, 15] += np.array([0.0, 0.0, 0.022])      # the head alone moved 22 mm; the pelvis stayed
    assert metrics.root_drift_mm(bent, target) == pytest.approx(0.0)
    assert metrics.mpjpe_local_mm(bent, target) == pytest.approx(22.0 / 22)


def test_foot_skate_counts_only_feet_on_the_ground():
    t, fps = 30, 30.0
    joints = np.zeros((t, 22, 3))
    joints[:, :, 1] = 1.0                            # everything high up ...
    joints[:, 7, 1] = 0.05                           # ... except the left ankle, on the floor
    joints[:, 7, 0] = 0.02 * np.arange(t)            # sliding 0.02 m per frame = 0.6 m/s
    joints[:, 8, 0] = 0.5 * np.arange(t)             # the right ankle flies fast but is in the air
    assert metrics.foot_skate(joints, fps) == pytest.approx(0.6)
    # raising the ground under the feet to 1 m puts every foot joint on it
    ground = [np.full((t, 4), 0.98)]
    assert metrics.foot_skate(joints, fps, ground=ground) > 0.6
    joints[:, 7, 1] = 0.5
    assert metrics.foot_skate(joints, fps) == 0.0
