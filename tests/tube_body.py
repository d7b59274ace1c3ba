"""A body in the SMPL file format whose segments are tubes of known radius.

Limbs are circular tubes around their bones and the torso is a stack of
elliptical tubes, all built on the stick figure's T-pose skeleton
(`tests.smpl_fixtures`), so fitted capsules and collisions have answers one can
state in advance. Each joint is the centre of the first ring of its own tube,
which is how the joint regressor finds it.
"""

from __future__ import annotations

import numpy as np

from tests.smpl_fixtures import PARENTS, REST_JOINTS

# Tube radius (m) per limb joint, and (half-width, half-depth, top y) per torso joint.
LIMB_RADIUS = {
    1: 0.070, 2: 0.070, 4: 0.050, 5: 0.050, 7: 0.040, 8: 0.040, 10: 0.030, 11: 0.030,
    12: 0.050, 13: 0.040, 14: 0.040, 15: 0.090, 16: 0.045, 17: 0.045, 18: 0.035, 19: 0.035,
    20: 0.030, 21: 0.030, 22: 0.020, 23: 0.020,
}
TORSO = {0: (0.15, 0.10, 0.98), 3: (0.14, 0.10, 1.10), 6: (0.15, 0.10, 1.19), 9: (0.16, 0.10, 1.38)}
LEAF_DIRECTION = {15: (0.0, 0.25, 0.0), 22: (0.08, 0.0, 0.0), 23: (-0.08, 0.0, 0.0),
                  10: (0.0, 0.0, 0.08), 11: (0.0, 0.0, 0.08)}


def _ring(centre, u, v, a, b, n):
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return centre + a * np.cos(phi)[:, None] * u + b * np.sin(phi)[:, None] * v


def tube_model(rings: int = 6, around: int = 16, radius: dict[int, float] | None = None) -> dict[str, np.ndarray]:
    """Arrays of the tube body, keyed as in the official SMPL files; `radius` overrides limb radii."""
    radii = {**LIMB_RADIUS, **(radius or {})}
    verts, owner, first = [], [], {}
    for j in range(24):
        first[j] = len(verts)
        if j in TORSO:
            a, b, top = TORSO[j]
            low = 0.85 if j == 0 else REST_JOINTS[j, 1]  # the pelvis tube reaches down to the hips
            for y in np.concatenate([[REST_JOINTS[j, 1]], np.linspace(low, top, rings)]):
                c = np.array([REST_JOINTS[j, 0], y, REST_JOINTS[j, 2]])
                verts += list(_ring(c, np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), a, b, around))
            owner += [j] * (around * (rings + 1))
            continue
        kids = [c for c in range(24) if PARENTS[c] == j]
        bone = REST_JOINTS[kids[0]] - REST_JOINTS[j] if kids else np.array(LEAF_DIRECTION[j])
        axis = bone / np.linalg.norm(bone)
        u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        for t in np.linspace(0.0, 0.85, rings):
            verts += list(_ring(REST_JOINTS[j] + t * bone, u, v, radii[j], radii[j], around))
        owner += [j] * (around * rings)
    v_template = np.array(verts)
    V = len(v_template)
    weights = np.zeros((V, 24))
    weights[np.arange(V), owner] = 1.0
    J_regressor = np.zeros((24, V))
    for j in range(24):
        J_regressor[j, first[j]:first[j] + around] = 1.0 / around
    shapedirs = np.zeros((V, 3, 10))
    shapedirs[:, 1, 0] = 0.05 * v_template[:, 1]  # beta0 scales height, as in the stick figure
    faces = np.stack([np.arange(V - 2), np.arange(1, V - 1), np.arange(2, V)], axis=1).astype(np.uint32)
    kintree = np.stack([np.where(PARENTS < 0, 4294967295, PARENTS), np.arange(24)]).astype(np.int64)
    return dict(v_template=v_template, shapedirs=shapedirs, posedirs=np.zeros((V, 3, 207)),
                J_regressor=J_regressor, weights=weights, kintree_table=kintree, f=faces)
