"""SMPL-X in JAX against the `smplx` PyTorch package on a random model file of the official layout."""

import numpy as np
import pytest

from scemos_jax.body.smplx import load_smplx, smplx_forward_jit
from scemos_jax.errors import DataError

NUM_VERTICES = 10_000  # > the largest vertex-joint index (9929); smaller than the real 10475 to stay fast


def _smplx_parents():
    body = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
    face = [15, 15, 15]  # jaw, left eye, right eye
    hands = []
    for wrist, first in ((20, 25), (21, 40)):
        for finger in range(5):  # 3 joints per finger, each chain starting at the wrist
            base = first + 3 * finger
            hands += [wrist, base, base + 1]
    return np.array(body + face + hands, dtype=np.int64)


def write_random_smplx(path, seed=0, num_vertices=NUM_VERTICES, num_dirs=20):
    rng = np.random.default_rng(seed)
    parents = _smplx_parents()
    weights = rng.random((num_vertices, 55)) ** 4
    weights /= weights.sum(1, keepdims=True)
    regressor = rng.random((55, num_vertices)) ** 8
    regressor /= regressor.sum(1, keepdims=True)
    faces = rng.integers(0, num_vertices, size=(2000, 3))
    bary = rng.random((51, 3))
    np.savez(
        path,
        v_template=rng.normal(size=(num_vertices, 3)) * 0.5,
        shapedirs=rng.normal(size=(num_vertices, 3, num_dirs)) * 0.01,
        posedirs=rng.normal(size=(num_vertices, 3, 486)) * 0.001,
        J_regressor=regressor,
        weights=weights,
        kintree_table=np.stack([np.where(parents < 0, 4294967295, parents), np.arange(55)]),
        f=faces.astype(np.int32),
        hands_componentsl=rng.normal(size=(45, 45)) * 0.1,
        hands_componentsr=rng.normal(size=(45, 45)) * 0.1,
        hands_meanl=rng.normal(size=45) * 0.1,
        hands_meanr=rng.normal(size=45) * 0.1,
        lmk_faces_idx=rng.integers(0, 2000, size=51),
        lmk_bary_coords=bary / bary.sum(1, keepdims=True),
        dynamic_lmk_faces_idx=rng.integers(0, 2000, size=(79, 17)),
        dynamic_lmk_bary_coords=rng.random((79, 17, 3)),
    )
    return path


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    return write_random_smplx(str(tmp_path_factory.mktemp("smplx") / "SMPLX_NEUTRAL.npz"))


def test_smplx_matches_reference(model_file):
    torch = pytest.importorskip("torch")
    smplx = pytest.importorskip("smplx")
    rng = np.random.default_rng(1)
    b = 3
    params = {
        "betas": rng.normal(size=(b, 10)),
        "expression": rng.normal(size=(b, 10)),
        "global_orient": rng.normal(size=(b, 3)) * 0.5,
        "body_pose": rng.normal(size=(b, 63)) * 0.4,
        "left_hand_pose": rng.normal(size=(b, 6)),
        "right_hand_pose": rng.normal(size=(b, 6)),
        "jaw_pose": rng.normal(size=(b, 3)) * 0.2,
        "leye_pose": rng.normal(size=(b, 3)) * 0.2,
        "reye_pose": rng.normal(size=(b, 3)) * 0.2,
        "transl": rng.normal(size=(b, 3)),
    }
    params = {k: v.astype(np.float32) for k, v in params.items()}
    ref_model = smplx.SMPLX(model_file, ext="npz", num_betas=10, num_expression_coeffs=10,
                            use_pca=True, num_pca_comps=6, batch_size=b)
    with torch.no_grad():
        ref = ref_model(**{k: torch.from_numpy(v) for k, v in params.items()})
    model = load_smplx(model_file, num_betas=10, num_expression=10, num_pca_comps=6)
    vertices, joints = smplx_forward_jit(model, **params)
    ref_v, ref_j = ref.vertices.numpy(), ref.joints.numpy()
    assert vertices.shape == ref_v.shape and joints.shape == ref_j.shape == (b, 127, 3)
    for ours, theirs in ((np.asarray(vertices), ref_v), (np.asarray(joints), ref_j)):
        rel = np.linalg.norm(ours - theirs) / np.linalg.norm(theirs)
        assert rel < 1e-5, rel


def test_rest_pose_joints_are_regressed_template(model_file):
    model = load_smplx(model_file)
    _, joints = smplx_forward_jit(model, batch_size=1)
    # With zero shape and body pose, the 22 body joints are the regressor applied to the template
    # (the hand mean pose moves only hand joints, which are not ancestors of the body joints).
    expected = np.asarray(model.j_regressor) @ np.asarray(model.v_template)
    np.testing.assert_allclose(np.asarray(joints)[0, :22], expected[:22], atol=1e-5)


def test_bad_model_files(tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_smplx(str(tmp_path / "missing.npz"))
    np.savez(tmp_path / "partial.npz", v_template=np.zeros((10, 3)))
    with pytest.raises(DataError, match="missing arrays: shapedirs"):
        load_smplx(str(tmp_path / "partial.npz"))
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file")
    with pytest.raises(DataError, match="cannot read"):
        load_smplx(str(tmp_path / "garbage.npz"))
