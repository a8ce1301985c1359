"""SMPL-X in JAX: linear blend skinning from a user-supplied model file (the official `.npz` layout).

The file is read once at the edge (`load_smplx`); `smplx_forward` is a pure, jit-able function of
the model arrays and the parameters, batched over a leading axis. It reproduces the `smplx`
PyTorch package's `SMPLX` forward (PCA hands, hand mean pose, expression blend shapes, the vertex
joints and static face landmarks) so that joints and vertices agree with it to float32 precision.

Joint order of the output (127 joints, as `smplx` with `use_face_contour=False`):
  0–54   the kinematic joints (0–21 body: the project's 22-joint skeleton; 22 jaw, 23–24 eyes,
         25–39 left hand, 40–54 right hand),
  55–75  vertex joints (nose, eyes, ears, feet keypoints, fingertips),
  76–126 the 51 static face landmarks.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from scemos_jax.errors import DataError

NUM_KINEMATIC_JOINTS = 55
NUM_BODY_JOINTS = 21  # excluding the pelvis
SHAPE_SPACE_DIM = 300

# Vertices of the SMPL-X template that serve as extra joints (nose, eyes, ears, feet, fingertips),
# in the order the reference appends them.
VERTEX_JOINTS = (
    9120, 9929, 9448, 616, 6,            # nose, right eye, left eye, right ear, left ear
    5770, 5780, 8846, 8463, 8474, 8635,  # L big toe, L small toe, L heel, R big toe, R small toe, R heel
    5361, 4933, 5058, 5169, 5286,        # left thumb, index, middle, ring, pinky tips
    8079, 7669, 7794, 7905, 8022,        # right thumb, index, middle, ring, pinky tips
)

_REQUIRED = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")
_HANDS = ("hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr")
_LANDMARKS = ("lmk_faces_idx", "lmk_bary_coords")


@dataclasses.dataclass(frozen=True)
class SmplxModel:
    """The arrays of one SMPL-X model (a pytree; V vertices, S shape + E expression directions)."""

    v_template: jax.Array        # (V, 3)
    shapedirs: jax.Array         # (V, 3, S + E): shape directions then expression directions
    posedirs: jax.Array          # (54 * 9, V * 3)
    j_regressor: jax.Array       # (55, V)
    weights: jax.Array           # (V, 55)
    left_hand_components: jax.Array   # (P, 45)
    right_hand_components: jax.Array  # (P, 45)
    pose_mean: jax.Array         # (165,) added to the full pose (hand mean unless flat_hand_mean)
    lmk_faces_idx: jax.Array     # (51,) int
    lmk_bary_coords: jax.Array   # (51, 3)
    faces: np.ndarray = dataclasses.field(metadata={"static": True})   # (F, 3) int
    parents: tuple = dataclasses.field(metadata={"static": True})      # (55,) -1 for the root
    num_betas: int = dataclasses.field(metadata={"static": True})
    num_expression: int = dataclasses.field(metadata={"static": True})
    use_pca: bool = dataclasses.field(metadata={"static": True})


def _flatten(model: SmplxModel):
    children = tuple(getattr(model, f.name) for f in dataclasses.fields(model) if not f.metadata.get("static"))
    aux = tuple(getattr(model, f.name) for f in dataclasses.fields(model) if f.metadata.get("static"))
    return children, (aux[0].tobytes(), aux[0].shape) + aux[1:]


def _unflatten(aux, children):
    faces_bytes, faces_shape, parents, num_betas, num_expression, use_pca = aux
    faces = np.frombuffer(faces_bytes, dtype=np.int64).reshape(faces_shape)
    dynamic = [f.name for f in dataclasses.fields(SmplxModel) if not f.metadata.get("static")]
    return SmplxModel(**dict(zip(dynamic, children)), faces=faces, parents=parents,
                      num_betas=num_betas, num_expression=num_expression, use_pca=use_pca)


jax.tree_util.register_pytree_node(SmplxModel, _flatten, _unflatten)


def load_smplx(
    path: str,
    num_betas: int = 10,
    num_expression: int = 10,
    use_pca: bool = True,
    num_pca_comps: int = 6,
    flat_hand_mean: bool = False,
) -> SmplxModel:
    """Read an SMPL-X `.npz` (the official layout, e.g. SMPLX_NEUTRAL.npz). A folder → SMPLX_NEUTRAL.npz in it."""
    if os.path.isdir(path):
        path = os.path.join(path, "SMPLX_NEUTRAL.npz")
    if not os.path.isfile(path):
        raise DataError(f"{path}: SMPL-X model file not found")
    try:
        data = np.load(path, allow_pickle=False)
        arrays = {k: data[k] for k in data.files}
    except Exception as exc:  # noqa: BLE001 - a damaged or pickled file: report, never unpickle
        raise DataError(f"{path}: cannot read as an SMPL-X .npz ({exc})") from exc
    missing = [k for k in _REQUIRED + _HANDS + _LANDMARKS if k not in arrays]
    if missing:
        raise DataError(f"{path}: not an SMPL-X model file, missing arrays: {', '.join(missing)}")

    v_template = arrays["v_template"].astype(np.float32)
    num_vertices = v_template.shape[0]
    shapedirs = arrays["shapedirs"].astype(np.float32)
    if shapedirs.ndim == 2:
        shapedirs = shapedirs[:, :, None]
    # The reference treats a model with fewer than 300 + 100 directions as a 10 + 10 model.
    if shapedirs.shape[-1] < SHAPE_SPACE_DIM + 100:
        num_betas, num_expression = min(num_betas, 10), min(num_expression, 10)
        expr_start = 10
    else:
        num_betas, num_expression = min(num_betas, SHAPE_SPACE_DIM), min(num_expression, 100)
        expr_start = SHAPE_SPACE_DIM
    dirs = np.concatenate(
        [shapedirs[:, :, :num_betas], shapedirs[:, :, expr_start:expr_start + num_expression]], axis=-1)

    posedirs = arrays["posedirs"].astype(np.float32)
    posedirs = posedirs.reshape(-1, posedirs.shape[-1]).T  # (P, V*3)
    parents = arrays["kintree_table"][0].astype(np.int64).copy()
    parents[0] = -1
    problems = []
    if arrays["J_regressor"].shape != (NUM_KINEMATIC_JOINTS, num_vertices):
        problems.append(f"J_regressor has shape {arrays['J_regressor'].shape}, expected (55, {num_vertices})")
    if arrays["weights"].shape != (num_vertices, NUM_KINEMATIC_JOINTS):
        problems.append(f"weights has shape {arrays['weights'].shape}, expected ({num_vertices}, 55)")
    if posedirs.shape != ((NUM_KINEMATIC_JOINTS - 1) * 9, num_vertices * 3):
        problems.append(f"posedirs has {posedirs.shape[0]} pose directions over {posedirs.shape[1]} coordinates")
    if num_vertices <= max(VERTEX_JOINTS):
        problems.append(f"{num_vertices} vertices: too few for the SMPL-X vertex joints (need > {max(VERTEX_JOINTS)})")
    if problems:
        raise DataError(f"{path}: " + "; ".join(problems))

    left_mean = np.zeros(45, np.float32) if flat_hand_mean else arrays["hands_meanl"].astype(np.float32)
    right_mean = np.zeros(45, np.float32) if flat_hand_mean else arrays["hands_meanr"].astype(np.float32)
    pose_mean = np.concatenate([np.zeros(3 + 63 + 9, np.float32), left_mean, right_mean])
    return SmplxModel(
        v_template=jnp.asarray(v_template),
        shapedirs=jnp.asarray(dirs),
        posedirs=jnp.asarray(posedirs),
        j_regressor=jnp.asarray(arrays["J_regressor"].astype(np.float32)),
        weights=jnp.asarray(arrays["weights"].astype(np.float32)),
        left_hand_components=jnp.asarray(arrays["hands_componentsl"][:num_pca_comps].astype(np.float32)),
        right_hand_components=jnp.asarray(arrays["hands_componentsr"][:num_pca_comps].astype(np.float32)),
        pose_mean=jnp.asarray(pose_mean),
        lmk_faces_idx=jnp.asarray(arrays["lmk_faces_idx"].astype(np.int32)),
        lmk_bary_coords=jnp.asarray(arrays["lmk_bary_coords"].astype(np.float32)),
        faces=arrays["f"].astype(np.int64),
        parents=tuple(int(p) for p in parents),
        num_betas=num_betas,
        num_expression=num_expression,
        use_pca=use_pca,
    )


def _rodrigues(axis_angle: jax.Array) -> jax.Array:
    """(..., 3) axis-angle → (..., 3, 3). Matches the reference's ε-regularised angle at zero rotation."""
    angle = jnp.linalg.norm(axis_angle + 1e-8, axis=-1, keepdims=True)
    axis = axis_angle / angle
    c, s = jnp.cos(angle)[..., None], jnp.sin(angle)[..., None]
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = jnp.zeros_like(x)
    k = jnp.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(axis.shape[:-1] + (3, 3))
    eye = jnp.eye(3, dtype=axis_angle.dtype)
    return eye + s * k + (1.0 - c) * (k @ k)


def _rigid_transforms(rotations: jax.Array, joints: jax.Array, parents: tuple):
    """Chain local rotations about rest joints. (B,J,3,3), (B,J,3) → posed joints (B,J,3), skinning (B,J,4,4)."""
    rel = jnp.concatenate([joints[:, :1], joints[:, 1:] - joints[:, jnp.asarray(parents[1:])]], axis=1)
    local = jnp.concatenate([rotations, rel[..., None]], axis=-1)  # (B,J,3,4)
    bottom = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 0.0, 1.0], rotations.dtype), local.shape[:-2] + (1, 4))
    local = jnp.concatenate([local, bottom], axis=-2)  # (B,J,4,4)
    world = [local[:, 0]]
    for j in range(1, len(parents)):  # the tree is topologically ordered: parents come first
        world.append(world[parents[j]] @ local[:, j])
    world = jnp.stack(world, axis=1)
    posed = world[..., :3, 3]
    # Skinning transforms move rest-pose points: subtract the transformed rest joint.
    offset = jnp.einsum("bjik,bjk->bji", world[..., :3, :3], joints)
    skin = world.at[..., :3, 3].add(-offset)
    return posed, skin


def smplx_forward(
    model: SmplxModel,
    betas: Optional[jax.Array] = None,
    global_orient: Optional[jax.Array] = None,
    body_pose: Optional[jax.Array] = None,
    left_hand_pose: Optional[jax.Array] = None,
    right_hand_pose: Optional[jax.Array] = None,
    jaw_pose: Optional[jax.Array] = None,
    leye_pose: Optional[jax.Array] = None,
    reye_pose: Optional[jax.Array] = None,
    expression: Optional[jax.Array] = None,
    transl: Optional[jax.Array] = None,
    batch_size: Optional[int] = None,
):
    """Posed vertices (B, V, 3) and joints (B, 127, 3) in metres.

    Poses are axis-angle: global_orient (B,3), body_pose (B,63), jaw/eyes (B,3); hand poses are
    PCA coefficients (B,P) when the model uses PCA, else (B,45). betas (B,num_betas) or (num_betas,)
    (shared), expression (B,num_expression), transl (B,3). Missing inputs are zeros.
    """
    given = [a for a in (global_orient, body_pose, transl, betas, left_hand_pose) if a is not None and a.ndim == 2]
    b = batch_size or (given[0].shape[0] if given else 1)
    p_hand = model.left_hand_components.shape[0] if model.use_pca else 45

    def zeros(n):
        return jnp.zeros((b, n), jnp.float32)

    betas = zeros(model.num_betas) if betas is None else jnp.broadcast_to(betas, (b, model.num_betas))
    expression = zeros(model.num_expression) if expression is None else expression
    global_orient = zeros(3) if global_orient is None else global_orient
    body_pose = zeros(63) if body_pose is None else body_pose
    jaw_pose = zeros(3) if jaw_pose is None else jaw_pose
    leye_pose = zeros(3) if leye_pose is None else leye_pose
    reye_pose = zeros(3) if reye_pose is None else reye_pose
    left_hand_pose = zeros(p_hand) if left_hand_pose is None else left_hand_pose
    right_hand_pose = zeros(p_hand) if right_hand_pose is None else right_hand_pose
    if model.use_pca:
        left_hand_pose = left_hand_pose @ model.left_hand_components
        right_hand_pose = right_hand_pose @ model.right_hand_components

    full_pose = jnp.concatenate(
        [global_orient, body_pose, jaw_pose, leye_pose, reye_pose, left_hand_pose, right_hand_pose], axis=-1
    ) + model.pose_mean
    coefficients = jnp.concatenate([betas, expression], axis=-1)

    v_shaped = model.v_template + jnp.einsum("bl,vcl->bvc", coefficients, model.shapedirs)
    rest_joints = jnp.einsum("jv,bvc->bjc", model.j_regressor, v_shaped)
    rotations = _rodrigues(full_pose.reshape(b, NUM_KINEMATIC_JOINTS, 3))
    pose_feature = (rotations[:, 1:] - jnp.eye(3)).reshape(b, -1)
    v_posed = v_shaped + (pose_feature @ model.posedirs).reshape(b, -1, 3)

    joints, skin = _rigid_transforms(rotations, rest_joints, model.parents)
    per_vertex = jnp.einsum("vj,bjmn->bvmn", model.weights, skin)
    vertices = jnp.einsum("bvmn,bvn->bvm", per_vertex[..., :3, :3], v_posed) + per_vertex[..., :3, 3]

    vertex_joints = vertices[:, jnp.asarray(VERTEX_JOINTS)]
    tri = jnp.asarray(model.faces)[model.lmk_faces_idx]          # (51, 3) vertex ids
    landmarks = jnp.einsum("blkc,lk->blc", vertices[:, tri], model.lmk_bary_coords)
    joints = jnp.concatenate([joints, vertex_joints, landmarks], axis=1)
    if transl is not None:
        joints = joints + transl[:, None]
        vertices = vertices + transl[:, None]
    return vertices, joints


smplx_forward_jit = jax.jit(smplx_forward, static_argnames=("batch_size",))


def rest_joints(model: SmplxModel, betas: Optional[jax.Array] = None, num_joints: int = 22) -> jax.Array:
    """Rest-pose joints (..., num_joints, 3) of body shapes betas (..., num_betas) ((num_joints, 3) by default).

    Rest joints are linear in betas, so the regressor is applied to the template and the shape
    directions once and no vertex is shaped per body (cheap for per-frame betas).
    """
    betas = jnp.zeros(model.num_betas, jnp.float32) if betas is None else jnp.asarray(betas, jnp.float32)
    regressor = model.j_regressor[:num_joints]
    template = regressor @ model.v_template
    directions = jnp.einsum("jv,vcl->jcl", regressor, model.shapedirs[:, :, :model.num_betas])
    return template + jnp.einsum("...l,jcl->...jc", betas, directions)


def pose_body_joints(model: SmplxModel, rest: jax.Array, global_orient: jax.Array, body_pose: jax.Array,
                     transl: jax.Array) -> jax.Array:
    """World body joints (B, 22, 3) without skinning any vertex: equal to `smplx_forward(...)[1][:, :22]`.

    Body joints depend only on the shape's rest joints (from `rest_joints`: (22, 3) shared or
    (B, 22, 3) per frame) and the 22 body rotations, so this skips the blend shapes and the
    vertices (importers pose millions of frames).
    """
    num = rest.shape[-2]
    full = jnp.concatenate([global_orient, body_pose], axis=-1) + model.pose_mean[: 3 * num]
    rotations = _rodrigues(full.reshape(-1, num, 3))
    joints, _ = _rigid_transforms(rotations, jnp.broadcast_to(rest, (full.shape[0], num, 3)), model.parents[:num])
    return joints + transl[:, None]
