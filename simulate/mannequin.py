"""A procedural walking mannequin: closed capsules and ellipsoids, 1.75 m tall.

A stand-in person for tests, calibration and benchmarks that needs no body
model files. Its topology is fixed, so every pose refits the same BVH.
Local frame: z up, feet on z = 0, facing +x, y to the person's left.
"""

from __future__ import annotations

import numpy as np
import trimesh

_HEIGHT_SEGMENTS = 24


def _capsule(count: int) -> trimesh.Trimesh:
    # Unit radius, spherical ends centred at z = 0 and z = 1.
    m = trimesh.creation.capsule(height=1.0, radius=1.0, count=[count, count])
    m.apply_translation([0.0, 0.0, 0.5])
    return m


class Mannequin:
    """`faces` is fixed; `vertices(phase, yaw, position)` poses the walk cycle."""

    def __init__(self, detail: int = _HEIGHT_SEGMENTS):
        self._cap = _capsule(detail)
        self._sphere = trimesh.creation.icosphere(subdivisions=3)
        parts, faces, offset = [], [], 0
        for kind in self._layout():
            mesh = self._cap if kind == "capsule" else self._sphere
            parts.append(mesh.vertices)
            faces.append(mesh.faces + offset)
            offset += len(mesh.vertices)
        self._templates = parts
        self.faces = np.vstack(faces).astype(np.int64)
        self.num_vertices = offset

    @staticmethod
    def _layout() -> list[str]:
        # head, neck, torso, pelvis, 2 x (upper arm, forearm, hand), 2 x (thigh, shin, foot)
        return ["sphere", "capsule", "capsule", "capsule"] + ["capsule", "capsule", "sphere"] * 2 \
            + ["capsule"] * 6

    def _segments(self, phase: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(start, end, radii) per part; for spheres start is the centre and radii xyz."""
        s = np.sin(phase)
        segs = [
            (np.array([0.0, 0.0, 1.625]), None, np.array([0.095, 0.08, 0.115])),     # head
            (np.array([0.0, 0.0, 1.45]), np.array([0.0, 0.0, 1.53]), np.array([0.055, 0.055])),
            (np.array([0.0, 0.0, 1.12]), np.array([0.0, 0.0, 1.33]), np.array([0.11, 0.17])),
            (np.array([0.0, 0.0, 0.92]), np.array([0.0, 0.0, 1.02]), np.array([0.11, 0.16])),
        ]
        for side, sign in ((1.0, 1.0), (-1.0, -1.0)):      # left (+y), right (-y)
            swing = np.deg2rad(-20.0) * s * sign            # arms swing opposite to the legs
            elbow = swing + np.deg2rad(-15.0)
            sh = np.array([0.0, 0.2 * side, 1.40])
            el = sh + 0.29 * np.array([np.sin(-swing), 0.0, -np.cos(swing)])
            wr = el + 0.25 * np.array([np.sin(-elbow), 0.0, -np.cos(elbow)])
            segs += [(sh, el, np.array([0.048, 0.048])), (el, wr, np.array([0.04, 0.04])),
                     (wr + [0.0, 0.0, -0.05], None, np.array([0.03, 0.045, 0.07]))]
        for side, sign in ((1.0, 1.0), (-1.0, -1.0)):
            hip_f = np.deg2rad(25.0) * s * sign             # hip flexion (+: knee forward)
            knee_f = np.deg2rad(35.0) * max(0.0, -s * sign)  # the trailing leg bends
            hip = np.array([0.0, 0.09 * side, 0.90])
            knee = hip + 0.43 * np.array([np.sin(hip_f), 0.0, -np.cos(hip_f)])
            shin = hip_f - knee_f
            ankle = knee + 0.40 * np.array([np.sin(shin), 0.0, -np.cos(shin)])
            toe = ankle + np.array([0.17, 0.0, -0.02])
            # Keep the lower foot on the ground: the whole body is lifted later.
            segs += [(hip, knee, np.array([0.075, 0.075])), (knee, ankle, np.array([0.055, 0.055])),
                     (ankle + [-0.04, 0.0, -0.03], toe + [0.0, 0.0, -0.03], np.array([0.04, 0.045]))]
        return segs

    def vertices(self, phase: float = 0.0, yaw: float = 0.0,
                 position: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """(V,3) vertices at walk-cycle `phase` (rad), turned by `yaw` about z, feet at `position`."""
        out = []
        for tmpl, (a, b, r) in zip(self._templates, self._segments(phase)):
            if b is None:
                out.append(tmpl * r + a)
                continue
            axis = b - a
            length = np.linalg.norm(axis)
            z = axis / length
            x = np.cross([0.0, 1.0, 0.0], z)
            x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
            y = np.cross(z, x)
            # Template: radius 1, cylinder over z in [0, 1], hemispheres beyond.
            local = tmpl * [r[0], r[1], 1.0]
            zz = tmpl[:, 2]
            end = 0.5 * (r[0] + r[1])
            local[:, 2] = np.where(zz < 0, zz * end, np.where(zz > 1, length + (zz - 1) * end, zz * length))
            out.append(local @ np.stack([x, y, z]) + a)
        v = np.vstack(out)
        v[:, 2] -= v[:, 2].min()
        c, s = np.cos(yaw), np.sin(yaw)
        v = v @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        return v + np.asarray(position, dtype=np.float64)
