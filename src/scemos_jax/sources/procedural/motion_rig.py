"""The procedural rig: a few per-frame pose parameters -> 22 world joints with exact bone lengths.

Every joint is its parent plus a fixed-length vector (a rotated rest offset, or a unit direction
times the bone length), and the legs reach their ankle targets with analytic two-bone IK, so bone
lengths never drift. Body frame: x = left, y = up, z = forward.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.kinematics import two_bone_ik
from scemos_jax.rotations import yaw_to_matrix
from scemos_jax.sources.procedural.character import Character

FIELDS = ("pelvis", "yaw", "pitch", "lean", "ankle", "foot_yaw", "foot_pitch", "arm_flex", "arm_abd", "elbow")


@dataclasses.dataclass
class RigParams:
    """Per-frame pose parameters, T frames (angles in radians, positions in metres, world frame).

    pelvis (T, 3); yaw (T,) body heading (unwrapped); pitch (T,) backward tilt of the whole body
    about its left axis (pi/2 = lying on the back); lean (T,) forward bend of the torso over the
    pelvis; ankle (T, 2, 3) ankle targets [left, right]; foot_yaw (T, 2); foot_pitch (T, 2) toes-up
    rotation of each foot; arm_flex (T, 2) shoulder flexion (forward +); arm_abd (T, 2) abduction
    (outward +); elbow (T, 2) elbow flexion.
    """

    pelvis: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    lean: np.ndarray
    ankle: np.ndarray
    foot_yaw: np.ndarray
    foot_pitch: np.ndarray
    arm_flex: np.ndarray
    arm_abd: np.ndarray
    elbow: np.ndarray

    def __len__(self) -> int:
        return int(self.pelvis.shape[0])

    def frame(self, t: int) -> "RigParams":
        """Frame t as a 1-frame RigParams."""
        return RigParams(**{k: getattr(self, k)[t:t + 1 if t != -1 else None].copy() for k in FIELDS})

    def last(self) -> "RigParams":
        return self.frame(-1)

    def repeat(self, n: int) -> "RigParams":
        """A 1-frame RigParams repeated n times."""
        return RigParams(**{k: np.repeat(getattr(self, k)[-1:], n, axis=0) for k in FIELDS})

    def reversed(self) -> "RigParams":
        return RigParams(**{k: getattr(self, k)[::-1].copy() for k in FIELDS})

    @staticmethod
    def concat(parts: list["RigParams"]) -> "RigParams":
        return RigParams(**{k: np.concatenate([getattr(p, k) for p in parts], axis=0) for k in FIELDS})


def rot_x(angle: np.ndarray) -> np.ndarray:
    """(T,) -> (T, 3, 3) rotation about +x (left) by angle: +y tilts towards +z... for angle > 0."""
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(angle), np.ones_like(angle)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def body_frame(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """(T, 3, 3) pelvis frame: heading `yaw`, then tilted back by `pitch` (up -> backward)."""
    return yaw_to_matrix(yaw) @ rot_x(-pitch)


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(T, 3, 3) @ (T, 3) or (3,) -> (T, 3)."""
    return np.einsum("tij,tj->ti", R, np.broadcast_to(v, (R.shape[0], 3)))


def pose_joints(char: Character, p: RigParams) -> np.ndarray:
    """RigParams (T frames) -> world joints (T, 22, 3) float64, SMPL joint order."""
    T = len(p)
    o = char.offsets
    J = np.zeros((T, 22, 3))
    Rp = body_frame(p.yaw, p.pitch)
    Rt = Rp @ rot_x(p.lean)
    mirror = np.array([-1.0, 1.0, 1.0])
    J[:, 0] = p.pelvis
    for side, (hip, knee, ankle, toe) in enumerate(((1, 4, 7, 10), (2, 5, 8, 11))):
        sign = mirror if side else 1.0
        J[:, hip] = p.pelvis + _apply(Rp, o["hip"] * sign)
        pole = _apply(Rp, np.array([0.0, 0.4, 1.0]))   # knees bend forward, and up when the leg is level
        J[:, knee], J[:, ankle] = two_bone_ik(J[:, hip], p.ankle[:, side], pole, char.thigh, char.shin)
        Rf = body_frame(p.foot_yaw[:, side], p.foot_pitch[:, side])
        J[:, toe] = J[:, ankle] + _apply(Rf, o["toe"] * sign)
    J[:, 3] = p.pelvis + _apply(Rp, o["spine1"])
    J[:, 6] = J[:, 3] + _apply(Rt, o["spine2"])
    J[:, 9] = J[:, 6] + _apply(Rt, o["spine3"])
    J[:, 12] = J[:, 9] + _apply(Rt, o["neck"])
    J[:, 15] = J[:, 12] + _apply(Rt, o["head"])
    for side, (collar, shoulder, elbow, wrist) in enumerate(((13, 16, 18, 20), (14, 17, 19, 21))):
        sx = -1.0 if side else 1.0
        sign = mirror if side else 1.0
        J[:, collar] = J[:, 9] + _apply(Rt, o["collar"] * sign)
        J[:, shoulder] = J[:, collar] + _apply(Rt, o["shoulder"] * sign)
        a, f, e = p.arm_abd[:, side], p.arm_flex[:, side], p.arm_flex[:, side] + p.elbow[:, side]
        upper = np.stack([sx * np.sin(a), -np.cos(a) * np.cos(f), np.cos(a) * np.sin(f)], -1)
        lower = np.stack([sx * np.sin(a), -np.cos(a) * np.cos(e), np.cos(a) * np.sin(e)], -1)
        J[:, elbow] = J[:, shoulder] + char.upper_arm * _apply(Rt, upper)
        J[:, wrist] = J[:, elbow] + char.forearm * _apply(Rt, lower)
    return J


def standing_params(char: Character, xz, yaw: float, ground: float = 0.0) -> RigParams:
    """One frame of a person standing still at `xz` (the point between the feet) facing `yaw`."""
    f = np.array([np.sin(yaw), np.cos(yaw)])
    left = np.array([np.cos(yaw), -np.sin(yaw)])
    xz = np.asarray(xz, np.float64)
    feet = [xz + left * char.foot_width / 2, xz - left * char.foot_width / 2]
    ankle = np.array([[[q[0], ground + char.ankle_height, q[1]] for q in feet]])
    return RigParams(
        pelvis=np.array([[xz[0], ground + char.standing_pelvis_height(), xz[1]]]) + np.r_[f[0], 0, f[1]] * 0.0,
        yaw=np.array([yaw], np.float64), pitch=np.zeros(1), lean=np.full(1, 0.03),
        ankle=ankle, foot_yaw=np.full((1, 2), yaw, np.float64), foot_pitch=np.zeros((1, 2)),
        arm_flex=np.full((1, 2), 0.05), arm_abd=np.full((1, 2), 0.12), elbow=np.full((1, 2), 0.2))
