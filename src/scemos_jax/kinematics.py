"""Forward and inverse kinematics of the 22-joint tree (skeleton.PARENTS), metres and radians.

FK: world_rot[j] = world_rot[parent] @ local[j];  pos[j] = pos[parent] + world_rot[parent] @ offset[j].
So the local rotation of joint j orients j's children; leaves' rotations move nothing.

`two_bone_ik`: a limb's middle and end joints placed for an end target, bones kept (the procedural
rig's legs, the scene projection's leg fix).

IK (positions -> local rotations): the root rotation and spine3's (the two joints with several
children) come from two-vector frames (hip across + spine1; collar across + neck), every other
joint with a child gets the minimal swing taking its child's rest offset onto the observed bone;
leaves get the identity. With the skeleton's own offsets FK(IK(p)) == p up to rounding.

Array-namespace generic (see rotations.array_namespace): numpy in -> numpy out (float64 exact),
jax in -> jax out (jit-able, differentiable). Both walk the tree one level at a time; jax IK runs
the levels in a `lax.scan` so the compiled graph holds one level's maths (compile time).
"""

from __future__ import annotations

import numpy as np

from scemos_jax import rotations as R
from scemos_jax.skeleton import CHILDREN, NUM_JOINTS, PARENTS, rest_template

_ROOT_ACROSS = (1, 2)    # left hip - right hip
_ROOT_UP = 3             # spine1
_SPINE3 = 9
_SPINE3_ACROSS = (13, 14)  # left collar - right collar
_SPINE3_UP = 12          # neck


def _check_joints(name, a, last=(NUM_JOINTS, 3)):
    if a.ndim < len(last) or tuple(a.shape[-len(last):]) != last:
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, last))}), got {tuple(a.shape)}")


def _depths():
    depth = np.zeros(NUM_JOINTS, np.int64)
    for j in range(1, NUM_JOINTS):
        depth[j] = depth[PARENTS[j]] + 1
    return depth


_DEPTH = _depths()
# Joints grouped by depth in the tree: one batched step per level keeps the jitted graph small.
_LEVELS = tuple(tuple(int(j) for j in np.nonzero(_DEPTH == d)[0]) for d in range(1, int(_DEPTH.max()) + 1))


def forward_kinematics_full(local_rots, root_pos, offsets):
    """World joint positions (..., 22, 3) and world rotations (..., 22, 3, 3).

    local_rots: (..., 22, 3, 3) local rotation matrices; root_pos: (..., 3) metres;
    offsets: (22, 3) or (..., 22, 3) rest offsets from each joint's parent (row 0 ignored).
    """
    xp = R.array_namespace(local_rots, root_pos, offsets)
    local_rots, root_pos, offsets = (xp.asarray(a) for a in (local_rots, root_pos, offsets))
    _check_joints("forward_kinematics local_rots", local_rots, (NUM_JOINTS, 3, 3))
    _check_joints("forward_kinematics offsets", offsets)
    pos = [None] * NUM_JOINTS
    rot = [None] * NUM_JOINTS
    rot[0] = local_rots[..., 0, :, :]
    pos[0] = root_pos + xp.zeros_like(local_rots[..., 0, :, 0])
    for level in _LEVELS:
        idx = list(level)
        parents = [int(PARENTS[j]) for j in level]
        parent_rot = xp.stack([rot[p] for p in parents], axis=-3)
        parent_pos = xp.stack([pos[p] for p in parents], axis=-2)
        level_pos = parent_pos + R.matvec(parent_rot, offsets[..., idx, :])
        level_rot = R.matmul(parent_rot, local_rots[..., idx, :, :])
        for k, j in enumerate(level):
            pos[j], rot[j] = level_pos[..., k, :], level_rot[..., k, :, :]
    return xp.stack(pos, axis=-2), xp.stack(rot, axis=-3)


def forward_kinematics(local_rots, root_pos, offsets):
    """World joints (..., 22, 3) from local rotations (..., 22, 3, 3), root (..., 3), offsets (22|..., 3)."""
    return forward_kinematics_full(local_rots, root_pos, offsets)[0]


def bone_lengths(joints):
    """Distance of each joint from its parent (..., 22) (0 for the root). joints: (..., 22, 3)."""
    xp = R.array_namespace(joints)
    joints = xp.asarray(joints)
    bones = joints - joints[..., PARENTS.clip(0), :]
    return xp.sqrt(xp.sum(bones * bones, axis=-1))


def bone_offsets(joints, template=None):
    """Rest offsets (..., 22, 3) for a sequence: median bone lengths along the template's directions.

    joints: (..., T, 22, 3) world joints (metres); template: (22, 3) rest offsets whose directions
    are used (default `skeleton.rest_template()`); lengths are medians over the T frames.
    """
    xp = R.array_namespace(joints)
    joints = xp.asarray(joints)
    _check_joints("bone_offsets joints", joints)
    if joints.ndim < 3:
        raise ValueError(f"bone_offsets: expected (..., T, 22, 3), got {tuple(joints.shape)}")
    tpl = rest_template() if template is None else np.asarray(template, dtype=np.float64)
    directions = np.zeros_like(tpl)
    n = np.linalg.norm(tpl[1:], axis=-1, keepdims=True)
    directions[1:] = tpl[1:] / np.where(n > 0, n, 1.0)
    lengths = xp.median(bone_lengths(joints), axis=-2)
    return lengths[..., None] * xp.asarray(directions, dtype=joints.dtype)


def inverse_kinematics(joints, offsets):
    """Local rotations (..., 22, 3, 3) and root position (..., 3) that reproduce `joints` under FK.

    joints: (..., 22, 3) world positions (metres); offsets: (22, 3) or (..., 22, 3) rest offsets.
    Exact (to rounding) when the joints come from a rigid skeleton with these offsets; otherwise
    every bone keeps its observed direction and takes the offset's length (the two branching
    joints fit their children's plane, so those children can also be off in direction).
    """
    xp = R.array_namespace(joints, offsets)
    joints, offsets = xp.asarray(joints), xp.asarray(offsets)
    _check_joints("inverse_kinematics joints", joints)
    _check_joints("inverse_kinematics offsets", offsets)
    offsets = offsets + xp.zeros_like(joints)
    if xp is not np:
        return _inverse_kinematics_scan(joints, offsets), joints[..., 0, :]
    eye = np.eye(3, dtype=joints.dtype) + np.zeros_like(joints[..., 0, :, None])
    world = [None] * NUM_JOINTS
    local = [eye] * NUM_JOINTS
    root, spine3 = _branch_rotations(joints, offsets)
    world[0] = local[0] = root
    for level in _LEVELS:
        for j in level:
            if not CHILDREN[j]:
                world[j] = world[int(PARENTS[j])]  # leaves: identity local rotation
        if _SPINE3 in level:
            world[_SPINE3] = spine3
            local[_SPINE3] = R.matmul(R.transpose(world[int(PARENTS[_SPINE3])]), spine3)
        swing = [j for j in level if len(CHILDREN[j]) == 1]
        if not swing:
            continue
        kids = [CHILDREN[j][0] for j in swing]
        parent_rot = xp.stack([world[int(PARENTS[j])] for j in swing], axis=-3)
        bone_in_parent = R.matvec(R.transpose(parent_rot), joints[..., kids, :] - joints[..., swing, :])
        level_local = R.matrix_between(offsets[..., kids, :], bone_in_parent)
        level_world = R.matmul(parent_rot, level_local)
        for k, j in enumerate(swing):
            local[j], world[j] = level_local[..., k, :, :], level_world[..., k, :, :]
    return xp.stack(local, axis=-3), joints[..., 0, :]


def _branch_rotations(joints, offsets):
    """World rotations of the root and of spine3 (..., 3, 3): both follow from positions alone."""
    a, b = _ROOT_ACROSS
    root = R.matmul(
        R.frame_from_two_vectors(joints[..., a, :] - joints[..., b, :], joints[..., _ROOT_UP, :] - joints[..., 0, :]),
        R.transpose(R.frame_from_two_vectors(offsets[..., a, :] - offsets[..., b, :], offsets[..., _ROOT_UP, :])))
    a, b = _SPINE3_ACROSS
    spine3 = R.matmul(
        R.frame_from_two_vectors(joints[..., a, :] - joints[..., b, :],
                                 joints[..., _SPINE3_UP, :] - joints[..., _SPINE3, :]),
        R.transpose(R.frame_from_two_vectors(offsets[..., a, :] - offsets[..., b, :], offsets[..., _SPINE3_UP, :])))
    return root, spine3


def _swing_schedule():
    """Per tree level, the single-child joints padded to a common width: (joint, child, parent, slot).

    Padding rows write to slot 22, a scratch row dropped at the end.
    """
    rows = []
    for level in _LEVELS:
        swing = [j for j in level if len(CHILDREN[j]) == 1]
        if swing:
            rows.append([(j, CHILDREN[j][0], int(PARENTS[j]), j) for j in swing])
    width = max(len(r) for r in rows)
    table = np.array([r + [(0, 0, 0, NUM_JOINTS)] * (width - len(r)) for r in rows], np.int32)
    return table  # (levels, width, 4)


_SWING_SCHEDULE = _swing_schedule()


def _inverse_kinematics_scan(joints, offsets):
    """jax IK: `lax.scan` over tree levels, so the compiled graph holds one level's swing maths."""
    import jax
    import jax.numpy as jnp

    root, spine3 = _branch_rotations(joints, offsets)
    lead = joints.shape[:-2]
    eye = jnp.broadcast_to(jnp.eye(3, dtype=joints.dtype), lead + (NUM_JOINTS + 1, 3, 3))
    world = eye.at[..., 0, :, :].set(root).at[..., _SPINE3, :, :].set(spine3)
    local = eye.at[..., 0, :, :].set(root)

    def level(carry, row):
        world, local = carry
        joint, child, parent, slot = row[:, 0], row[:, 1], row[:, 2], row[:, 3]
        parent_rot = jnp.take(world, parent, axis=-3)
        bone = jnp.take(joints, child, axis=-2) - jnp.take(joints, joint, axis=-2)
        swing = R.matrix_between(jnp.take(offsets, child, axis=-2), R.matvec(R.transpose(parent_rot), bone))
        world = world.at[..., slot, :, :].set(R.matmul(parent_rot, swing))
        local = local.at[..., slot, :, :].set(swing)
        return (world, local), None

    (world, local), _ = jax.lax.scan(level, (world, local), jnp.asarray(_SWING_SCHEDULE))
    # Leaves keep the identity; spine3's local rotation is relative to its (now known) parent.
    local = local.at[..., _SPINE3, :, :].set(R.matmul(R.transpose(world[..., int(PARENTS[_SPINE3]), :, :]), spine3))
    return local[..., :NUM_JOINTS, :, :]


def two_bone_ik(root: np.ndarray, target: np.ndarray, pole: np.ndarray, l1, l2):
    """Analytic two-bone IK (numpy). root, target, pole (T, 3); bone lengths l1, l2 scalars or (T, 1)
    -> (mid (T, 3), end (T, 3)).

    The end reaches the target when it is within [|l1-l2|, l1+l2]; otherwise it stops at the
    nearest reachable distance along the root->target line. The middle joint bends towards `pole`.
    |mid - root| = l1 and |end - mid| = l2 exactly.
    """
    d = target - root
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    u = d / np.maximum(dist, 1e-12)
    dist = np.clip(dist, np.abs(l1 - l2) + 1e-6, l1 + l2 - 1e-9)
    v = pole - np.sum(pole * u, -1, keepdims=True) * u
    vn = np.linalg.norm(v, axis=-1, keepdims=True)
    # A pole along the bone line gives no bending plane: fall back to any perpendicular.
    alt = np.cross(u, np.array([1.0, 0.0, 0.0]))
    v = np.where(vn > 1e-6, v / np.maximum(vn, 1e-12), alt / np.maximum(np.linalg.norm(alt, axis=-1, keepdims=True), 1e-12))
    cos_a = np.clip((l1 ** 2 + dist ** 2 - l2 ** 2) / (2 * l1 * dist), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a ** 2)
    mid = root + l1 * (cos_a * u + sin_a * v)
    end = root + dist * u
    # Re-project the end so that |end - mid| is l2 to the last bit.
    e = end - mid
    end = mid + l2 * e / np.linalg.norm(e, axis=-1, keepdims=True)
    return mid, end
