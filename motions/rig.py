"""The procedural rig: a body's skeleton and feet, and the two ways of placing a motion.

- Stance motions (`Rig.place_stance`): the feet are given as ground anchors (the ball of
  the foot), the pelvis as a trajectory; the legs are solved by two-bone IK, so planted
  feet do not slide at all.
- Gaits (`Rig.place_gait`): joint-angle curves drive the legs; the root translation is
  solved from the stance feet. Each frame the body is posed at the origin, each foot's
  contact point (a soft minimum over its sole vertices) is measured with the body's own
  forward kinematics, and the root path is the least-squares one that keeps the planted
  feet still and on the ground, smooth in between (ballistic in flight phases).

Local rotations are (T, 24, 3, 3) arrays relative to SMPL's T-pose; the "heading frame"
is the motion's own frame: ground y = 0, facing +Z at yaw 0.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.ndimage import gaussian_filter1d

from motions import lbs
from motions.clips import MotionClip
from motions.curves import smoothstep
from motions.ik import axis_rotation, two_bone_ik
from motions.rotations import matrix_to_axis_angle

SIDES = ("left", "right")
JOINTS = {  # SMPL joint ids per side
    "left": dict(hip=1, knee=4, ankle=7, foot=10, collar=13, shoulder=16, elbow=18, wrist=20, hand=22),
    "right": dict(hip=2, knee=5, ankle=8, foot=11, collar=14, shoulder=17, elbow=19, wrist=21, hand=23),
}
ELBOW_HINGE = {"left": np.array([0.0, -1.0, 0.0]), "right": np.array([0.0, 1.0, 0.0])}
KNEE_HINGE = np.array([1.0, 0.0, 0.0])
GRAVITY = 9.81
_SOFT_CONTACT_M = 0.001   # height band of the vertices that count as touching
_SMOOTH_H = 2e-4          # s², horizontal root smoothness against planted-foot drift
_SMOOTH_V = 4e-6          # s⁴, vertical root smoothness against contact height
_LOWER_FOOT_M = 0.012     # height difference over which the carrying foot hands over
_CONTACT_M = (0.004, 0.02)  # footskate cleanup: fully locked below, free above (lowest vertex, m)
_LOCK_RELAX_S = 0.08        # seconds for a lifted foot's correction to fade
_BLUR_S = 0.010             # temporal blur of the lowest-vertex heights
_LOCK_BLUR_S = 0.02         # temporal blur of the footskate correction


@dataclasses.dataclass
class Foot:
    """A foot's pose: the ground point under the ball of the foot, its yaw and heel raise."""

    anchor: np.ndarray   # (T, 3) heading frame, y = height above the ground
    yaw: np.ndarray      # (T,) radians about +Y
    pitch: np.ndarray    # (T,) heel raise about the ball (radians, > 0 lifts the heel)
    knee: np.ndarray | None = None  # (T, 3) where the knee points; default the foot's forward


class Rig:
    def __init__(self, body, betas=None):
        self.body = body
        self.betas = None if betas is None else np.asarray(betas, float)
        self.J = body.rest_joints(self.betas)
        self.parents = np.asarray(body.parents)
        owner = np.argmax(body.data.weights, axis=1)
        rest = body.rest_vertices(self.betas)
        self.foot_vertices = {s: np.flatnonzero(np.isin(owner, [JOINTS[s]["ankle"], JOINTS[s]["foot"]]))
                              for s in SIDES}
        self.sole_y = float(min(rest[idx, 1].min() for idx in self.foot_vertices.values()))
        # Ground point under the ball of the foot (SMPL's "foot" joint), about which heels lift.
        self.pivot = {s: np.array([self.J[JOINTS[s]["foot"], 0], self.sole_y, self.J[JOINTS[s]["foot"], 2]])
                      for s in SIDES}
        self.standing_height = float(self.J[0, 1] - self.sole_y)  # pelvis over the sole, straight legs
        self.leg_length = float(np.linalg.norm(self.J[JOINTS["left"]["knee"]] - self.J[JOINTS["left"]["hip"]])
                                + np.linalg.norm(self.J[JOINTS["left"]["ankle"]] - self.J[JOINTS["left"]["knee"]]))
        self.arm_length = float(np.linalg.norm(self.J[JOINTS["left"]["elbow"]] - self.J[JOINTS["left"]["shoulder"]])
                                + np.linalg.norm(self.J[JOINTS["left"]["wrist"]] - self.J[JOINTS["left"]["elbow"]]))

    # -- kinematics -------------------------------------------------------------------
    def fk(self, R: np.ndarray, root_pos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Global rotations (T, 24, 3, 3) and joint positions (T, 24, 3); root_pos is the pelvis."""
        T = R.shape[0]
        G = lbs.chain_transforms(R, np.broadcast_to(self.J, (T, 24, 3)).copy(), self.parents)
        pos = G[..., :3, 3]
        if root_pos is not None:
            pos = pos + (root_pos - self.J[0])[:, None]
        return G[..., :3, :3], pos

    def foot_anchor_at_rest(self, side: str) -> np.ndarray:
        """Where a foot's anchor sits in the heading frame when standing in the T-pose at the origin."""
        return self.pivot[side] - np.array([0.0, self.sole_y, 0.0]) - np.array([self.J[0, 0], 0.0, self.J[0, 2]])

    # -- solvers ----------------------------------------------------------------------
    def solve_legs(self, R: np.ndarray, root_pos: np.ndarray, feet: dict[str, Foot]) -> None:
        """Set hips, knees, ankles and toes (in place) so each foot takes its given pose."""
        for side, foot in feet.items():
            j = JOINTS[side]
            foot_rot = axis_rotation([0, 1, 0], foot.yaw) @ axis_rotation([1, 0, 0], foot.pitch)
            ankle = foot.anchor + foot_rot @ (self.J[j["ankle"]] - self.pivot[side])
            pole = foot.knee if foot.knee is not None else foot_rot @ np.array([0.0, 0.0, 1.0])
            self.leg_ik(R, root_pos, side, ankle, foot_rot, pole)
            # Toes stay flat on the floor while the heel lifts, and follow the foot in the air.
            grounded = 1.0 - smoothstep(foot.anchor[:, 1] / 0.04)
            R[:, j["foot"]] = axis_rotation([1, 0, 0], -foot.pitch * grounded)

    def leg_ik(self, R: np.ndarray, root_pos: np.ndarray, side: str, ankle: np.ndarray,
               foot_rot: np.ndarray, pole: np.ndarray, soft: float | None = 0.985) -> None:
        """Hip and knee (in place) putting the ankle at `ankle`; ankle so the foot has `foot_rot`."""
        j = JOINTS[side]
        root_rot = R[:, 0]
        hip_pos = root_pos + root_rot @ (self.J[j["hip"]] - self.J[0])
        R[:, j["hip"]], R[:, j["knee"]] = two_bone_ik(
            root_rot, hip_pos, self.J[j["knee"]] - self.J[j["hip"]], self.J[j["ankle"]] - self.J[j["knee"]],
            KNEE_HINGE, ankle, pole, soft=soft)
        knee_rot = root_rot @ R[:, j["hip"]] @ R[:, j["knee"]]
        R[:, j["ankle"]] = np.swapaxes(knee_rot, -1, -2) @ foot_rot

    def solve_arm(self, R: np.ndarray, root_pos: np.ndarray, side: str, target: np.ndarray,
                  pole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shoulder and elbow local rotations putting the wrist at `target` (T, 3)."""
        j = JOINTS[side]
        G, P = self.fk(R, root_pos)
        return two_bone_ik(G[:, j["collar"]], P[:, j["shoulder"]], self.J[j["elbow"]] - self.J[j["shoulder"]],
                           self.J[j["wrist"]] - self.J[j["elbow"]], ELBOW_HINGE[side], target, pole,
                           max_bend=np.radians(150.0), soft=0.93)  # arms straighten gently

    def clip(self, R: np.ndarray, trans: np.ndarray, fps: float, kind: str) -> MotionClip:
        pose = matrix_to_axis_angle(R).reshape(len(R), 72)
        return MotionClip(pose, trans, fps, kind=kind, source="procedural", betas=self.betas)

    def place_stance(self, R: np.ndarray, root_pos: np.ndarray, feet: dict[str, Foot], fps: float,
                     kind: str) -> MotionClip:
        """Legs by IK to the given feet; the pelvis goes where `root_pos` says."""
        self.solve_legs(R, root_pos, feet)
        return self.clip(R, root_pos - self.J[0], fps, kind)

    def sole_contact(self, clip: MotionClip) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per foot: lowest vertex height (T,) and material displacement of the contact (T−1, 3).

        The displacement averages the frame-to-frame motion of the lowest vertices (weight
        exp(−Δy/1 mm)), following the same vertices: it is zero when the touching part of
        the sole stays put, also while the foot rolls from heel to toe (the centroid of
        the lowest vertices would move then).
        """
        # Only the sole vertices are posed: the feet are a small part of the mesh.
        ids = np.concatenate([self.foot_vertices[s] for s in SIDES])
        verts = np.concatenate([self.body.forward(clip.pose[s0:s0 + 64], self.betas, clip.trans[s0:s0 + 64],
                                                  vertex_ids=ids).vertices
                                for s0 in range(0, clip.num_frames, 64)])
        out = {}
        for side, v in zip(SIDES, np.split(verts, [len(self.foot_vertices[SIDES[0]])], axis=1)):
            y = v[..., 1]
            a = np.exp(-(y - y.min(axis=1, keepdims=True)) / _SOFT_CONTACT_M)
            a /= a.sum(axis=1, keepdims=True)
            a_step = 0.5 * (a[1:] + a[:-1])
            # The lowest vertex switches with kinks as the sole rolls (the mesh is polyhedral);
            # a short temporal blur, defined in seconds, keeps what follows C1 at any fps.
            low = gaussian_filter1d(y.min(axis=1), _BLUR_S * clip.fps, mode="nearest")
            out[side] = (low, np.einsum("tv,tvc->tc", a_step, np.diff(v, axis=0)))
        return out

    def place_gait(self, R: np.ndarray, support: np.ndarray, fps: float, kind: str) -> MotionClip:
        """Root path from the stance feet, then footskate cleanup.

        support (T, 2): left/right weights in [0, 1] saying when a foot may carry the body
        (0 in swing, both 0 in flight). Within that, the lower foot carries it: weights are
        shared by a soft comparison of the two feet's heights, so the lowest foot is the one
        held on the ground and still, and a leading heel takes over as it comes down.
        """
        T = len(R)
        at_origin = self.clip(R, np.zeros((T, 3)), fps, kind)
        contact = self.sole_contact(at_origin)
        h = np.stack([contact[s][0] for s in SIDES], axis=1)    # (T, 2)
        m = np.stack([contact[s][1] for s in SIDES], axis=1)    # (T−1, 2, 3)
        lower_left = 1.0 / (1.0 + np.exp(np.clip((h[:, 0] - h[:, 1]) / _LOWER_FOOT_M, -50, 50)))
        share = support * np.stack([lower_left, 1.0 - lower_left], axis=1)
        gate = np.clip(support.sum(1), 0.0, 1.0)
        w = share / np.maximum(share.sum(1, keepdims=True), 1e-9) * gate[:, None]
        dt = 1.0 / fps
        trans = np.zeros((T, 3))
        D1 = sp.diags([-np.ones(T - 1), np.ones(T - 1)], [0, 1], shape=(T - 1, T))
        D2 = sp.diags([np.ones(T - 2), -2 * np.ones(T - 2), np.ones(T - 2)], [0, 1, 2], shape=(T - 2, T))
        pin = sp.csr_matrix(([1e-6], ([0], [0])), shape=(T, T))
        # Planted soles keep still: Σ w (Δp + m)² + μ/dt² Σ (Δ²p)²  (per horizontal axis).
        w_step = 0.5 * (w[1:] + w[:-1])                                   # (T−1, 2)
        A = D1.T @ sp.diags(w_step.sum(1)) @ D1 + (_SMOOTH_H / dt ** 2) * (D2.T @ D2) + pin
        for k in (0, 2):
            trans[:, k] = spla.spsolve(A.tocsc(), -D1.T @ np.sum(w_step * m[..., k], axis=1))
        # Planted feet touch the ground; unsupported frames fall with gravity:
        # Σ w (y + h)² + μ/dt⁴ Σ (Δ²y + g·dt²·flight)².
        s = _SMOOTH_V / dt ** 4
        A = sp.diags(w.sum(1) + 1e-9) + s * (D2.T @ D2)
        rhs = -np.sum(w * h, axis=1) - s * (D2.T @ (GRAVITY * dt ** 2 * (1.0 - gate[1:-1])))
        trans[:, 1] = spla.spsolve(A.tocsc(), rhs)
        R = self._lock_feet(R, trans, h + trans[:, 1:2], m + np.diff(trans, axis=0)[:, None], fps)
        return self.clip(R, trans, fps, kind)

    def _lock_feet(self, R, trans, height, moved, fps) -> np.ndarray:
        """Footskate cleanup: a foot near the ground is shifted (by leg IK) so its sole stays put.

        The angle curves never keep both feet exactly still through double support, and a
        toe may still reach down after its stance phase. A contact strength λ(height)
        (1 on the ground, 0 from 2 cm up, smooth between) drives a leaky integrator: the
        foot's correction moves against the sole's material displacement while λ = 1 and
        relaxes to zero in the air; its lowest vertex is lowered by λ·height. Being a
        smooth function of time, this keeps the motion C1 at any frame rate.
        """
        T = len(R)
        dt = 1.0 / fps
        root_pos = trans + self.J[0]
        G, P = self.fk(R, root_pos)
        R = R.copy()
        strength = 1.0 - smoothstep((height - _CONTACT_M[0]) / (_CONTACT_M[1] - _CONTACT_M[0]))
        relax = np.exp(-dt / _LOCK_RELAX_S)
        for i, side in enumerate(SIDES):
            j = JOINTS[side]
            shift = np.zeros((T, 3))
            lam = 0.5 * (strength[1:, i] + strength[:-1, i])
            for k in range(T - 1):
                shift[k + 1] = shift[k] - lam[k] * moved[k, i] - (1 - lam[k]) * (1 - relax) * shift[k]
            shift[:, 1] = -strength[:, i] * height[:, i]
            # λ rises and falls within a few ms as a foot lands or leaves; a short blur of the
            # correction turns those corners into bends (C1).
            shift = gaussian_filter1d(shift, _LOCK_BLUR_S * fps, axis=0, mode="nearest")
            pole = P[:, j["knee"]] - 0.5 * (P[:, j["hip"]] + P[:, j["ankle"]])
            self.leg_ik(R, root_pos, side, P[:, j["ankle"]] + shift, G[:, j["ankle"]], pole)
        return R
