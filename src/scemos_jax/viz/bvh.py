"""BVH export of 22-joint motions, a BVH parser, and forward kinematics of parsed files.

File written (docs/bvh.md): HIERARCHY with the SMPL joint names, OFFSETs in METRES (y up, +z the
body's forward at yaw 0), the root with 6 channels `Xposition Yposition Zposition Zrotation
Xrotation Yrotation`, every other joint 3 channels `Zrotation Xrotation Yrotation` (degrees, local
rotation R = Rz·Rx·Ry), an End Site after each leaf joint; MOTION with one row per frame.
Blender imports it with File > Import > Motion Capture (.bvh), scale 1.0, forward -Z/up Y flags
left at their defaults (Y up).

Fitting: bone offsets are fixed for the whole motion (median bone lengths along the rest template's
directions, `kinematics.bone_offsets`), local rotations come from `kinematics.inverse_kinematics`;
the fit's error against the input joints is returned (bones of other lengths cannot match exactly).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.errors import DataError, ScemosError
from scemos_jax.io_utils import atomic_write_text
from scemos_jax.kinematics import bone_offsets, forward_kinematics, inverse_kinematics
from scemos_jax.skeleton import CHILDREN, JOINT_NAMES, NUM_JOINTS, PARENTS

END_SITE_LENGTH = 0.05  # metres: the End Site continues the leaf's bone so importers draw a bone
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")


@dataclasses.dataclass
class BvhFit:
    """offsets (22, 3) m; rotations (T, 22, 3, 3) local; root (T, 3) m; joints (T, 22, 3) = FK of the
    fit; error_mm: mean and max distance of the fit from the input joints, in millimetres."""

    offsets: np.ndarray
    rotations: np.ndarray
    root: np.ndarray
    joints: np.ndarray
    error_mm: dict


def fit_skeleton(joints: np.ndarray) -> BvhFit:
    """Fit fixed-length bones and local rotations to world joints (T, 22, 3) metres."""
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or len(joints) == 0:
        raise ScemosError(f"BVH: joints must be (T, 22, 3), got {joints.shape}")
    if not np.isfinite(joints).all():
        raise ScemosError("BVH: joints have non-finite values")
    offsets = np.asarray(bone_offsets(joints), np.float64)
    rots, root = inverse_kinematics(joints, offsets)
    fitted = forward_kinematics(rots, root, offsets)
    dist = np.linalg.norm(fitted - joints, axis=-1) * 1000.0
    return BvhFit(offsets, np.asarray(rots), np.asarray(root), np.asarray(fitted),
                  {"mean": float(dist.mean()), "max": float(dist.max())})


# ---------------------------------------------------------------- Euler angles (Z, X, Y order)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


AXIS_MATRIX = {"X": _rx, "Y": _ry, "Z": _rz}


def matrix_to_zxy(m: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> angles (..., 3) radians (z, x, y) with m = Rz(z)·Rx(x)·Ry(y)."""
    m = np.asarray(m, np.float64)
    x = np.arcsin(np.clip(m[..., 2, 1], -1.0, 1.0))
    gimbal = np.abs(m[..., 2, 1]) > 1.0 - 1e-9
    z = np.where(gimbal, np.arctan2(m[..., 1, 0], m[..., 0, 0]), np.arctan2(-m[..., 0, 1], m[..., 1, 1]))
    y = np.where(gimbal, 0.0, np.arctan2(-m[..., 2, 0], m[..., 2, 2]))
    return np.stack([z, x, y], axis=-1)


def channels_to_matrix(angles_deg: np.ndarray, axes: str) -> np.ndarray:
    """Angles (..., n) degrees about `axes` (e.g. "ZXY"), applied as R = R_a0 · R_a1 · ..."""
    r = np.broadcast_to(np.eye(3), angles_deg.shape[:-1] + (3, 3)).copy()
    for i, axis in enumerate(axes):
        r = r @ AXIS_MATRIX[axis](np.radians(angles_deg[..., i]))
    return r


# ---------------------------------------------------------------- writing


def _end_site(j: int, offsets: np.ndarray) -> np.ndarray:
    bone = offsets[j]
    n = np.linalg.norm(bone)
    return bone / n * END_SITE_LENGTH if n > 1e-9 else np.array([0.0, END_SITE_LENGTH, 0.0])


def bvh_text(fit: BvhFit, fps: float) -> str:
    """The BVH file for a fit at `fps` frames/s, as text."""
    if not fps > 0:
        raise ScemosError(f"BVH: fps must be positive, got {fps}")
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        off = np.zeros(3) if j == 0 else fit.offsets[j]
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {JOINT_NAMES[j]}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        chans = ROOT_CHANNELS if j == 0 else JOINT_CHANNELS
        lines.append(f"{pad}  CHANNELS {len(chans)} {' '.join(chans)}")
        if CHILDREN[j]:
            for c in CHILDREN[j]:
                emit(c, depth + 1)
        else:
            e = _end_site(j, fit.offsets)
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", pad + "  }"])
        lines.append(pad + "}")

    emit(0, 0)
    order = depth_first_order()
    angles = np.degrees(matrix_to_zxy(fit.rotations))  # (T, 22, 3)
    t = len(fit.root)
    lines += ["MOTION", f"Frames: {t}", f"Frame Time: {1.0 / fps:.8f}"]
    for f in range(t):
        row = [f"{v:.6f}" for v in fit.root[f]]
        for j in order:
            row += [f"{v:.6f}" for v in angles[f, j]]
        lines.append(" ".join(row))
    return "\n".join(lines) + "\n"


def depth_first_order() -> list[int]:
    """Joint indices in the order the hierarchy lists them (and the MOTION rows hold them)."""
    out: list[int] = []

    def walk(j):
        out.append(j)
        for c in CHILDREN[j]:
            walk(c)

    walk(0)
    return out


def write_bvh(path: str, joints: np.ndarray, fps: float) -> BvhFit:
    """Fit `joints` (T, 22, 3) metres and write the BVH to `path` atomically; returns the fit."""
    fit = fit_skeleton(joints)
    atomic_write_text(path, bvh_text(fit, fps))
    return fit


# ---------------------------------------------------------------- parsing and FK


@dataclasses.dataclass
class BvhFile:
    """names (J,), parents (J,) (-1 for the root), offsets (J, 3), channels: per joint a tuple of
    channel names, frame_time seconds, motion (T, total channels) as written."""

    names: list
    parents: np.ndarray
    offsets: np.ndarray
    channels: list
    frame_time: float
    motion: np.ndarray


def parse_bvh(path: str) -> BvhFile:
    """Read a BVH file; DataError naming the file and line for anything malformed."""
    try:
        with open(path) as f:
            tokens_by_line = [(i + 1, line.split()) for i, line in enumerate(f)]
    except OSError as exc:
        raise DataError(f"{path}: cannot read BVH ({exc.strerror})") from None
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    in_end = False
    it = iter(tokens_by_line)
    motion_rows, frame_time, frames = [], None, None
    try:
        for lineno, tok in it:
            if not tok:
                continue
            head = tok[0]
            if head in ("ROOT", "JOINT"):
                names.append(tok[1])
                parents.append(stack[-1] if stack else -1)
                offsets.append(None)
                channels.append(())
                stack.append(len(names) - 1)
            elif head == "End":
                in_end = True
            elif head == "OFFSET" and not in_end:
                offsets[stack[-1]] = [float(v) for v in tok[1:4]]
            elif head == "CHANNELS":
                channels[stack[-1]] = tuple(tok[2:2 + int(tok[1])])
            elif head == "}":
                if in_end:
                    in_end = False
                else:
                    stack.pop()
            elif head == "Frames:":
                frames = int(tok[1])
            elif head == "Frame" and tok[1] == "Time:":
                frame_time = float(tok[2])
                break
        for lineno, tok in it:
            if tok:
                motion_rows.append([float(v) for v in tok])
    except (ValueError, IndexError) as exc:
        raise DataError(f"{path}: malformed BVH at line {lineno} ({exc})") from None
    if not names or frame_time is None or frames is None or any(o is None for o in offsets):
        raise DataError(f"{path}: not a complete BVH (missing HIERARCHY joints, OFFSETs or MOTION header)")
    motion = np.asarray(motion_rows, np.float64)
    width = sum(len(c) for c in channels)
    if motion.shape != (frames, width):
        raise DataError(f"{path}: MOTION has shape {motion.shape}, the header says {frames} frames x {width} channels")
    return BvhFile(names, np.asarray(parents), np.asarray(offsets, np.float64), channels, frame_time, motion)


def bvh_forward_kinematics(bvh: BvhFile) -> np.ndarray:
    """World joint positions (T, J, 3) of a parsed BVH, in the file's units, in the file's joint order."""
    t, j_count = len(bvh.motion), len(bvh.names)
    pos = np.zeros((t, j_count, 3))
    rot = np.zeros((t, j_count, 3, 3))
    col = 0
    for j in range(j_count):
        chans = bvh.channels[j]
        values = bvh.motion[:, col:col + len(chans)]
        col += len(chans)
        translation = np.zeros((t, 3))
        axes, angles = "", []
        for k, name in enumerate(chans):
            if name.endswith("position"):
                translation[:, "XYZ".index(name[0])] = values[:, k]
            else:
                axes += name[0]
                angles.append(values[:, k])
        local = channels_to_matrix(np.stack(angles, -1), axes) if axes else np.broadcast_to(np.eye(3), (t, 3, 3))
        p = bvh.parents[j]
        if p < 0:
            pos[:, j] = bvh.offsets[j] + translation
            rot[:, j] = local
        else:
            pos[:, j] = pos[:, p] + np.einsum("tab,b->ta", rot[:, p], bvh.offsets[j]) + translation
            rot[:, j] = rot[:, p] @ local
    return pos


def bvh_joints_in_smpl_order(bvh: BvhFile) -> np.ndarray:
    """FK of a file written by `write_bvh`, reordered to the 22 SMPL joints (T, 22, 3)."""
    index = {n: i for i, n in enumerate(bvh.names)}
    missing = [n for n in JOINT_NAMES if n not in index]
    if missing:
        raise DataError(f"BVH lacks joints {missing}")
    return bvh_forward_kinematics(bvh)[:, [index[n] for n in JOINT_NAMES]]


assert len(PARENTS) == NUM_JOINTS
