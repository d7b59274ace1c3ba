"""Analytic two-bone inverse kinematics (legs, arms) on SMPL-style skeletons, batched over frames.

Local rotations here are relative to the T-pose, as SMPL's are, so a bone's rest
offset is expressed in its parent's frame at rest.
"""

from __future__ import annotations

import numpy as np

from motions.rotations import axis_angle_to_matrix, matrix_to_quaternion, quaternion_slerp, quaternion_to_matrix


def axis_rotation(axis, angle: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) by `angle` (...) radians about one fixed axis."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return axis_angle_to_matrix(np.asarray(angle, float)[..., None] * axis)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotations (..., 3, 3) taking directions a onto directions b (batched)."""
    a, b = np.broadcast_arrays(_unit(np.asarray(a, float)), _unit(np.asarray(b, float)))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    c = np.sum(a * b, axis=-1, keepdims=True)
    # Opposite directions: any axis perpendicular to a will do.
    helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    perp = _unit(np.cross(a, helper))
    axis = np.where(s > 1e-9, axis / np.maximum(s, 1e-12), perp)
    return axis_angle_to_matrix(axis * np.arctan2(s, c))


def frame_from(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns a, b⊥a, a×b (a, b need not be unit)."""
    e1 = _unit(a)
    e2 = _unit(b - np.sum(b * e1, -1, keepdims=True) * e1)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def hinge_angle(u: np.ndarray, v: np.ndarray, hinge: np.ndarray, dist: np.ndarray,
                max_bend: float = np.radians(160.0), soft: float | None = 0.985) -> np.ndarray:
    """Bend θ in [0, max_bend] about `hinge` at the middle joint so that |u + Rot(hinge, θ)·v| = dist.

    |u + Rv|² = |u|² + |v|² + 2(u·v∥ + cos θ·u·v⊥ + sin θ·u·(h×v⊥)) = c + 2ρ·cos(θ − φ) is
    solved in closed form. Targets beyond the longest reachable length (at θ = φ, or at
    θ = 0 if the rest chain is bent backwards) give the straightest solution; with `soft`
    the approach to it is eased (`soft_reach`) so the joint does not snap straight.
    """
    h = hinge / np.linalg.norm(hinge)
    v_par = (v @ h) * h
    v_perp = v - v_par
    a = float(u @ v_perp)
    b = float(u @ np.cross(h, v_perp))
    c = float(u @ u + v @ v + 2 * u @ v_par)
    rho, phi = np.hypot(a, b), np.arctan2(b, a)
    longest = np.sqrt(c + 2 * rho * np.cos(np.clip(phi, 0.0, max_bend) - phi))
    dist = np.asarray(dist, float)
    dist = soft_reach(dist, longest, soft) if soft is not None else np.minimum(dist, longest)
    m = np.clip((dist ** 2 - c) / (2 * rho), -1.0, 1.0)
    # Length decreases as the bend grows past φ: θ = φ + arccos(m) is the flexing branch.
    theta = np.maximum(phi + np.arccos(m), 0.0)
    # Targets too close for the bend limit: ease into it instead of stopping dead (C1).
    ease = np.radians(15.0)
    top = max_bend - ease
    return np.where(theta > top, top + ease * np.tanh((theta - top) / ease), theta)


def soft_reach(dist: np.ndarray, reach: float, start: float = 0.985) -> np.ndarray:
    """Distances above start·reach are eased towards 0.9995·reach, never past it (C1).

    A chain driven through full extension otherwise snaps straight (the bend angle has
    an infinite rate there).
    """
    d0 = start * reach
    span = 0.9995 * reach - d0
    over = np.maximum(np.asarray(dist) - d0, 0.0)
    return np.where(dist > d0, d0 + span * np.tanh(over / span), dist)


def two_bone_ik(parent_rot: np.ndarray, root_pos: np.ndarray, u: np.ndarray, v: np.ndarray,
                hinge: np.ndarray, target: np.ndarray, pole: np.ndarray,
                max_bend: float = np.radians(160.0), soft: float | None = 0.985) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations of a root joint and a hinged middle joint reaching `target`.

    parent_rot (T, 3, 3): global rotation of the root joint's parent; root_pos (T, 3): the
    root joint's position; u, v (3,): rest offsets root→middle and middle→end; hinge (3,):
    the middle joint's bending axis (rest frame); target (T, 3); pole (T, 3): the world
    direction the middle joint (knee, elbow) should point to, off the root→target line.
    `soft`: fraction of the reach where easing starts (None: exact, for reachable targets).
    Returns (root local (T, 3, 3), middle local (T, 3, 3)).
    """
    u, v, hinge = (np.asarray(x, float) for x in (u, v, hinge))
    to_target = target - root_pos
    theta = hinge_angle(u, v, hinge, np.linalg.norm(to_target, axis=-1), max_bend, soft)
    mid = axis_rotation(hinge, theta)
    w = u + mid @ v                                  # root→end in the root's rest frame (T, 3)
    bend_dir = np.cross(w, hinge / np.linalg.norm(hinge))  # where the middle joint sits, off w
    local_frame = frame_from(w, bend_dir)
    world_frame = frame_from(to_target, pole)
    Q = world_frame @ np.swapaxes(local_frame, -1, -2)
    return np.swapaxes(parent_rot, -1, -2) @ Q, mid


def slerp_rotations(Ra: np.ndarray, Rb: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per-frame geodesic blend of rotation matrices (..., 3, 3), w (...) in [0, 1]."""
    qa, qb = matrix_to_quaternion(Ra), matrix_to_quaternion(Rb)
    return quaternion_to_matrix(quaternion_slerp(qa, qb, w))
