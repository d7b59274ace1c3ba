"""The posing helpers the motion kinds (motions.kinds) are built from: what a generator
gets (`Ctx`), joint rotations by the body's conventions, arms, spine and head, IK reaches
and hand aims, planted feet, and activation timelines.

Conventions (SMPL T-pose frame, Y up, facing +Z, +X = subject's left): hip flexion is
a rotation about −X, knee flexion about +X, ankle plantarflexion about +X; lowering an
arm from the T-pose is about −Z (left) / +Z (right); elbow flexion about −Y (left) /
+Y (right); a forward bend of spine or head is about +X; turning to the left is about
+Y.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from motions.clips import MotionClip
from motions.curves import ramp, smooth_noise, smoothstep
from motions.ik import axis_rotation, minimal_rotation, slerp_rotations
from motions.rig import JOINTS, Foot, Rig

D = np.radians
L, R_ = JOINTS["left"], JOINTS["right"]


@dataclasses.dataclass
class Ctx:
    """What a generator gets: times, randomness, style and the rig."""

    t: np.ndarray          # (T,) seconds
    seconds: float         # the asked-for length (timelines are drawn against it, not T)
    fps: float
    rng: np.random.Generator
    rig: Rig
    speed: float = 1.0
    amplitude: float = 1.0
    turning: float = 0.0   # degrees per second

    @property
    def T(self) -> int:
        return len(self.t)

    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))


def rx(a):
    return axis_rotation([1, 0, 0], a)


def ry(a):
    return axis_rotation([0, 1, 0], a)


def rz(a):
    return axis_rotation([0, 0, 1], a)


def identity(T: int) -> np.ndarray:
    return np.broadcast_to(np.eye(3), (T, 24, 3, 3)).copy()


def const(ctx: Ctx, value: float) -> np.ndarray:
    return np.full(ctx.T, float(value))


def standing_feet(ctx: Ctx, toe_out: float = D(7), spread: float = 0.0,
                  offsets: dict | None = None) -> dict[str, Foot]:
    """Both feet planted beside each other; `offsets` side -> (T, 3) moves an anchor."""
    feet = {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        anchor = np.tile(ctx.rig.foot_anchor_at_rest(side) + [sign * spread, 0.0, 0.0], (ctx.T, 1))
        if offsets and side in offsets:
            anchor = anchor + offsets[side]
        feet[side] = Foot(anchor, const(ctx, sign * toe_out), const(ctx, 0.0))
    return feet


def arm_rotation(side: str, lower: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Shoulder rotation: arm lowered from the T-pose by `lower`, then swung forward."""
    s = 1.0 if side == "left" else -1.0
    return rx(-np.asarray(forward)) @ rz(-s * np.asarray(lower))


def elbow_rotation(side: str, flex: np.ndarray) -> np.ndarray:
    return axis_rotation([0, -1, 0] if side == "left" else [0, 1, 0], flex)


def relax_arms(R: np.ndarray, ctx: Ctx, lower: float = D(74), elbow: float = D(14),
               noise: float = D(3)) -> None:
    """Arms hanging at the sides, with a little life in them."""
    n = smooth_noise(ctx.t, ctx.rng, 4, freq=0.25, amp=noise)
    for k, (side, j) in enumerate((("left", L), ("right", R_))):
        R[:, j["shoulder"]] = arm_rotation(side, lower + n[:, 2 * k], n[:, 2 * k + 1])
        R[:, j["elbow"]] = elbow_rotation(side, elbow + n[:, 2 * k + 1] ** 2 / max(noise, 1e-9))


def bend_spine(R: np.ndarray, flex=0.0, side=0.0, twist=0.0, split=(0.3, 0.35, 0.35)) -> None:
    """Distribute a forward bend, side bend and twist over spine1..3 (after what is there)."""
    for j, w in zip((3, 6, 9), split):
        R[:, j] = ry(np.asarray(twist) * w) @ rx(np.asarray(flex) * w) @ rz(np.asarray(side) * w) @ R[:, j]


def turn_head(R: np.ndarray, yaw=0.0, pitch=0.0, roll=0.0) -> None:
    """Neck takes 40 %, head 60 % of a look (yaw left +, pitch down +, roll)."""
    for j, w in ((12, 0.4), (15, 0.6)):
        R[:, j] = ry(np.asarray(yaw) * w) @ rx(np.asarray(pitch) * w) @ rz(np.asarray(roll) * w) @ R[:, j]


def idle(R: np.ndarray, ctx: Ctx, amount: float = 1.0) -> None:
    """Breathing-scale sway of spine and head, so nobody stands frozen."""
    n = smooth_noise(ctx.t, ctx.rng, 6, freq=0.2, amp=D(1.5) * amount)
    bend_spine(R, n[:, 0], n[:, 1], n[:, 2])
    turn_head(R, 2 * n[:, 3], n[:, 4], n[:, 5])


def point(G: np.ndarray, P: np.ndarray, joint: int, offset) -> np.ndarray:
    """A point fixed in a joint's frame (offset (3,) or (T, 3)), in world coordinates."""
    offset = np.broadcast_to(np.asarray(offset, float), P[:, joint].shape)
    return P[:, joint] + np.einsum("tab,tb->ta", G[:, joint], offset)


def bring_hand(R: np.ndarray, ctx: Ctx, root_pos: np.ndarray, side: str, target: np.ndarray,
               pole: np.ndarray, weight: np.ndarray, bulge) -> None:
    """Move a wrist from where it is to `target` along an arc bulging by `bulge` (3,) at mid-way.

    IK follows the whole path (it takes over while the target is still at the hand), so
    the hand travels round the body instead of through it as a blend of poses would.
    """
    j = JOINTS[side]
    _, P = ctx.rig.fk(R, root_pos)
    start = P[:, j["wrist"]]
    w = np.clip(weight, 0.0, 1.0)[:, None]
    path = start + (target - start) * w + np.asarray(bulge, float) * np.sin(np.pi * w)
    # The elbow starts out pointing where it points now and turns towards `pole`.
    elbow_now = P[:, j["elbow"]] - 0.5 * (P[:, j["shoulder"]] + start)
    elbow_now /= np.linalg.norm(elbow_now, axis=1, keepdims=True)
    poles = elbow_now * (1 - w) + np.asarray(pole, float) / np.linalg.norm(pole) * w
    reach(R, ctx, root_pos, side, path, poles, smoothstep(3.0 * weight))


def reach(R: np.ndarray, ctx: Ctx, root_pos: np.ndarray, side: str, target: np.ndarray,
          pole: np.ndarray, weight: np.ndarray) -> None:
    """Blend an arm from its current pose to the IK pose putting the wrist at `target`."""
    j = JOINTS[side]
    sh, el = ctx.rig.solve_arm(R, root_pos, side, target, np.broadcast_to(pole, target.shape))
    w = np.clip(weight, 0.0, 1.0)
    R[:, j["shoulder"]] = slerp_rotations(R[:, j["shoulder"]], sh, w)
    R[:, j["elbow"]] = slerp_rotations(R[:, j["elbow"]], el, w)


def aim_hand(R: np.ndarray, ctx: Ctx, root_pos: np.ndarray, side: str, direction: np.ndarray,
             weight: np.ndarray) -> None:
    """Bend the wrist (least rotation) so the hand points along `direction` (T, 3), blended in."""
    j = JOINTS[side]
    G, _ = ctx.rig.fk(R, root_pos)
    rest = ctx.rig.J[j["hand"]] - ctx.rig.J[j["wrist"]]
    forearm = G[:, j["elbow"]]
    Q = minimal_rotation(forearm @ rest, direction) @ forearm
    R[:, j["wrist"]] = slerp_rotations(R[:, j["wrist"]], np.swapaxes(forearm, -1, -2) @ Q, np.clip(weight, 0, 1))


def episodes(ctx: Ctx, rest, rise, hold, fall, first=(0.2, 0.6)):
    """A repeating rest → rise → hold → fall timeline; returns activation (T,) and events.

    Durations are drawn in seconds of the asked-for clip and divided by the speed, so a
    seed gives the same timeline at every frame rate.
    """
    events = []
    t0 = ctx.u(*first) / ctx.speed
    while t0 < ctx.seconds:
        a = t0 + ctx.u(*rise) / ctx.speed
        b = a + ctx.u(*hold) / ctx.speed
        c = b + ctx.u(*fall) / ctx.speed
        events.append((t0, a, b, c))
        t0 = c + ctx.u(*rest) / ctx.speed
    act = np.zeros(ctx.T)
    for t0, a, b, c in events:
        act += ramp(ctx.t, t0, a) * (1.0 - ramp(ctx.t, b, c))
    return np.clip(act, 0.0, 1.0), events


def pelvis_at(ctx: Ctx, x=0.0, y=0.0, z=0.0, drop: float = 0.004) -> np.ndarray:
    """Pelvis positions (T, 3) relative to standing, knees softly unlocked by `drop`."""
    pos = np.zeros((ctx.T, 3))
    pos[:, 0] += x
    pos[:, 1] = ctx.rig.standing_height - drop + np.asarray(y)
    pos[:, 2] += z
    return pos


def stand(ctx: Ctx, R: np.ndarray, root_pos: np.ndarray, kind: str, feet=None) -> MotionClip:
    return ctx.rig.place_stance(R, root_pos, feet or standing_feet(ctx), ctx.fps, kind)


def hermite(t: np.ndarray, keys) -> np.ndarray:
    """C1 curve through (time, value, slope) keys, held flat outside them."""
    k = np.asarray(keys, float)
    f = CubicHermiteSpline(k[:, 0], k[:, 1], k[:, 2])
    tc = np.clip(t, k[0, 0], k[-1, 0])
    return f(tc)
