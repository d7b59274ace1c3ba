"""The procedural daily-motion kinds: one generator per kind, each a pure function of
(time, seeded generator, style, rig) returning a placed `MotionClip`, built from the
posing helpers of motions.posing (which states the joint-rotation conventions).

Gestures are made with the right hand; the library mirrors them for left-handers.
Gaits (walking, jogging, running) are joint-angle curves placed by `Rig.place_gait`;
everything else stands on IK-planted feet (`Rig.place_stance`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicSpline

from motions.clips import MotionClip
from motions.curves import bump, keyframes, periodic_window, ramp, smooth_noise, smoothstep, window
from motions.ik import slerp_rotations
from motions.posing import (D, L, R_, Ctx, aim_hand, arm_rotation, bend_spine, bring_hand, const, elbow_rotation,
                            episodes, hermite, identity, idle, pelvis_at, point, reach, relax_arms, rx, ry, rz,
                            stand, standing_feet, turn_head)
from motions.rig import GRAVITY, JOINTS, Foot


# -- gaits ----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Gait:
    """Sagittal joint-angle curves over one stride (cycle fraction 0 = this foot's contact).

    Key tables are (cycle %, degrees): thigh flexion from vertical, knee flexion, ankle
    dorsiflexion; shaped after the textbook normative curves (walking: heel strike,
    loading response, push-off near 60 %; running: no double support).
    """

    freq: float                 # strides per second at speed 1
    duty: float                 # stance fraction of the cycle
    hip: tuple
    knee: tuple
    ankle: tuple
    arm_swing: float            # degrees either way
    elbow: float
    lean: float
    freq_exp: float             # cadence ∝ speed^freq_exp, stride length the rest
    margin: float               # cycle fraction a foot may carry weight beyond its stance

    def curve(self, table, phase: np.ndarray) -> np.ndarray:
        x = np.array([k for k, _ in table] + [100.0]) / 100.0
        y = np.array([v for _, v in table] + [table[0][1]])
        return CubicSpline(x, y, bc_type="periodic")(np.mod(phase, 1.0))


GAITS = {
    "walking": Gait(0.92, 0.62,
                    hip=((0, 25), (10, 22), (30, 8), (50, -10), (60, -8), (70, 5), (85, 27), (95, 28)),
                    knee=((0, 4), (12, 17), (25, 12), (40, 5), (50, 12), (60, 38), (72, 65), (85, 42), (95, 6)),
                    ankle=((0, 0), (7, -6), (20, 4), (45, 10), (55, 0), (62, -17), (72, 2), (85, 6), (95, 2)),
                    arm_swing=16, elbow=16, lean=3, freq_exp=0.5, margin=0.08),
    "jogging": Gait(1.30, 0.44,
                    hip=((0, 28), (22, 5), (44, -12), (58, -5), (75, 25), (88, 38), (95, 33)),
                    knee=((0, 15), (15, 35), (44, 15), (58, 50), (72, 85), (85, 55), (95, 20)),
                    ankle=((0, 3), (18, 15), (44, -20), (58, -8), (72, 2), (90, 4)),
                    arm_swing=26, elbow=75, lean=6, freq_exp=0.4, margin=0.0),
    "running": Gait(1.45, 0.36,
                    hip=((0, 32), (20, 5), (36, -12), (50, -8), (65, 20), (85, 45), (95, 38)),
                    knee=((0, 20), (14, 40), (36, 18), (50, 60), (65, 100), (80, 85), (92, 35)),
                    ankle=((0, 5), (15, 18), (36, -22), (50, -10), (65, 2), (85, 5), (95, 5)),
                    arm_swing=36, elbow=88, lean=9, freq_exp=0.4, margin=0.0),
}


def gait(ctx: Ctx, name: str) -> MotionClip:
    g = GAITS[name]
    amp = ctx.amplitude * ctx.u(0.93, 1.07)
    freq = g.freq * ctx.speed ** g.freq_exp * ctx.u(0.95, 1.05)
    stride = ctx.speed ** (1 - g.freq_exp)  # speed = cadence × stride length
    phase0 = ctx.u(0, 1)
    # The root path is solved over half a second more on either side, so the clip's ends
    # are as well supported by the feet as its middle.
    pad = int(np.ceil(0.5 * ctx.fps))
    t = np.arange(-pad, ctx.T + pad) / ctx.fps
    ctx = dataclasses.replace(ctx, t=t)
    R = identity(ctx.T)
    s = {"left": np.mod(freq * t + phase0, 1.0), "right": np.mod(freq * t + phase0 + 0.5, 1.0)}
    # A foot may carry the body around its stance phase; Rig.place_gait picks the lower one.
    support = np.stack([periodic_window(s[side], -g.margin, g.duty + g.margin, 0.06) for side in ("left", "right")], 1)
    # Turn only while one foot carries the body, pivoting on it (no double-support skid).
    single = np.abs(support[:, 0] - support[:, 1])
    single = single / max(single.mean(), 1e-6)
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (single[1:] + single[:-1]) * np.diff(t))]) * D(ctx.turning)
    sl = s["left"]
    p_yaw = -D(4) * amp * np.cos(2 * np.pi * (sl - 0.9))
    p_roll = D(3) * amp * np.sin(2 * np.pi * sl)
    n = smooth_noise(t, ctx.rng, 4, freq=0.3, amp=D(1.0))
    p_osc = ry(p_yaw) @ rz(p_roll) @ rx(D(g.lean * 0.4) + n[:, 0])
    R[:, 0] = ry(yaw) @ p_osc
    hip_mean = np.mean([v for _, v in g.hip])
    for side, j, sign in (("left", L, 1.0), ("right", R_, -1.0)):
        ph = s[side]
        hip = D(hip_mean + (g.curve(g.hip, ph) - hip_mean) * amp * stride)
        knee = D(np.maximum(g.curve(g.knee, ph) * amp, 0.0))
        ankle = D(g.curve(g.ankle, ph))
        # The pelvis sways; the thighs do not, so the feet keep facing the walk.
        R[:, j["hip"]] = np.swapaxes(p_osc, -1, -2) @ rz(sign * D(2)) @ rx(-hip)
        R[:, j["knee"]] = rx(knee)
        R[:, j["ankle"]] = rx(-ankle)
        R[:, j["foot"]] = rx(-D(25) * bump(ph, g.duty - 0.05, 0.1))  # toes bend at push-off
        other = s["right" if side == "left" else "left"]
        swing = np.cos(2 * np.pi * (other - 0.9))
        R[:, j["shoulder"]] = arm_rotation(side, const(ctx, D(78)), D(g.arm_swing * amp * stride) * swing)
        # The elbow bends more as the arm swings forward.
        R[:, j["elbow"]] = elbow_rotation(side, D(g.elbow + 0.25 * g.arm_swing * amp * stride * (1 + swing)))
    bend_spine(R, D(g.lean * 0.6) + n[:, 1], -0.6 * p_roll, -0.9 * p_yaw + n[:, 2])
    turn_head(R, -0.3 * p_yaw, -D(g.lean * 0.8) + n[:, 3])
    clip = ctx.rig.place_gait(R, support, ctx.fps, name)
    return clip.segment(pad, len(t) - pad)


# -- stance motions -------------------------------------------------------------------

def phoning(ctx: Ctx) -> MotionClip:
    t = ctx.t
    R = identity(ctx.T)
    idle(R, ctx)
    act, _ = episodes(ctx, rest=(0.8, 2.0), rise=(0.7, 1.0), hold=(2.5, 5.0), fall=(0.6, 0.9))
    nod = smooth_noise(t, ctx.rng, 2, freq=0.6, amp=D(3))
    turn_head(R, -D(8) * act + nod[:, 0], D(6) * act + nod[:, 1], D(10) * ctx.amplitude * act)
    sway = smooth_noise(t, ctx.rng, 1, freq=0.15, amp=0.012)[:, 0]
    root = pelvis_at(ctx, x=sway)
    R[:, 0] = rz(-D(2) * sway / 0.012)
    relax_arms(R, ctx)
    G, P = ctx.rig.fk(R, root)
    ear = point(G, P, 15, [-0.12, -0.11, 0.05])  # wrist below the right ear, beside the jaw
    bring_hand(R, ctx, root, "right", ear, np.array([-0.6, -1.0, 0.5]), act, [-0.12, 0.0, 0.12])
    # The hand turns up over the ear, as far as the wrist comfortably bends.
    aim_hand(R, ctx, root, "right", np.einsum("tab,b->ta", G[:, 15], [-0.15, 1.0, -0.1]), 0.5 * act ** 3)
    # The free hand gestures while talking.
    talk = act * (0.5 + 0.5 * np.sin(2 * np.pi * ctx.u(0.3, 0.6) * t + ctx.u(0, 6)))
    R[:, L["elbow"]] = elbow_rotation("left", D(14 + 55 * ctx.amplitude * talk))
    return stand(ctx, R, root, "phoning")


def bowing(ctx: Ctx) -> MotionClip:
    R = identity(ctx.T)
    idle(R, ctx, 0.5)
    act, _ = episodes(ctx, rest=(0.8, 1.6), rise=(0.8, 1.2), hold=(0.4, 1.0), fall=(0.9, 1.3))
    depth = D(np.clip(35 * ctx.amplitude * ctx.u(0.85, 1.15), 5, 70)) * act
    hip_tilt = 0.55 * depth
    R[:, 0] = rx(hip_tilt)
    bend_spine(R, 0.45 * depth)
    turn_head(R, 0.0, 0.25 * depth)
    root = pelvis_at(ctx, z=-0.20 * np.sin(hip_tilt), y=-0.03 * act)
    relax_arms(R, ctx, noise=D(1.5))
    # Arms hang with gravity, so they swing forward relative to the bending torso.
    for side, j in (("left", L), ("right", R_)):
        R[:, j["shoulder"]] = rx(-0.85 * depth) @ R[:, j["shoulder"]]
    return stand(ctx, R, root, "bowing")


def waving(ctx: Ctx) -> MotionClip:
    t = ctx.t
    R = identity(ctx.T)
    idle(R, ctx)
    act, _ = episodes(ctx, rest=(0.8, 1.8), rise=(0.5, 0.8), hold=(2.0, 3.5), fall=(0.5, 0.8))
    root = pelvis_at(ctx)
    bend_spine(R, 0.0, -D(4) * act)
    turn_head(R, -D(10) * act, 0.0)
    relax_arms(R, ctx)
    G, P = ctx.rig.fk(R, root)
    f = 2.2 * ctx.speed * ctx.u(0.85, 1.15)
    swing = 0.12 * ctx.amplitude * np.sin(2 * np.pi * f * t)
    hand = np.stack([-0.22 + swing, 0.31 + 0.02 * np.cos(4 * np.pi * f * t), const(ctx, 0.10)], 1)
    target = P[:, R_["shoulder"]] + np.einsum("tab,tb->ta", G[:, 9], hand)  # chest-aligned, at the shoulder
    reach(R, ctx, root, "right", target, np.array([-1.0, -0.6, 0.1]), act)
    R[:, R_["wrist"]] = rz(D(15) * np.sin(2 * np.pi * f * t - 0.8) * act)
    return stand(ctx, R, root, "waving")


def jumping(ctx: Ctx) -> MotionClip:
    """Counter-movement jumps in place: crouch, push, ballistic flight, land, recover."""
    t = ctx.t
    lift = 0.015  # pelvis rise over standing at take-off (on the toes, knees not locked)
    land = 0.05   # lower at touch-down than at take-off: landing on bent knees
    keys = {k: [(-1.0, 0.0)] for k in ("pitch", "swing", "raise", "lean")}
    keys_y = [(-1.0, 0.0, 0.0)]
    flights = []
    t0 = ctx.u(0.3, 0.7) / ctx.speed
    amp = np.clip(ctx.amplitude, 0.3, 1.6)
    while t0 < ctx.seconds:
        crouch = (0.20 + 0.04 * ctx.rng.standard_normal()) * amp
        v0 = GRAVITY * float(np.clip(0.38 * np.sqrt(amp) * ctx.u(0.9, 1.1), 0.15, 0.6)) / 2
        v1 = np.sqrt(v0 ** 2 + 2 * GRAVITY * land)       # touching down with the knees unlocked
        a = t0 + 0.45 / ctx.speed      # bottom of the crouch
        b = a + 0.24                   # take-off
        c = b + (v0 + v1) / GRAVITY    # landing
        d = c + 0.28                   # bottom of the landing
        e = d + 0.45 / ctx.speed       # standing again
        # Pelvis height: through the flight the Hermite keys reproduce the ballistic parabola.
        keys_y += [(t0, 0, 0), (a, -crouch, 0), (b, lift, v0), (b + v0 / GRAVITY, lift + v0 ** 2 / (2 * GRAVITY), 0),
                   (c, lift - land, -v1), (d, -0.6 * crouch, 0), (e, 0, 0)]
        keys["pitch"] += [(t0, 0), (b - 0.1, D(8)), (b, D(38)), (b + v0 / GRAVITY, D(25)), (c, D(28)), (c + 0.15, 0)]
        keys["swing"] += [(t0, 0), (a, -1.0), (b + 0.1, 1.0), (c, 0.6), (e, 0)]   # arms back, then forward-up
        keys["raise"] += [(a, 0), (b + 0.1, 1.0), (c, 0.6), (e, 0)]
        keys["lean"] += [(t0, 0), (a, D(28) * amp), (b, D(5)), (c, D(5)), (d, D(18) * amp), (e, 0)]
        flights.append((b, c))
        t0 = e + ctx.u(0.3, 0.9) / ctx.speed
    end = max(ctx.seconds, t0) + 1.0
    keys_y.append((end, 0, 0))
    y = hermite(t, keys_y)
    curve = {k: keyframes(t, [x[0] for x in v] + [end], [x[1] for x in v] + [0.0]) for k, v in keys.items()}
    # Feet leave the floor at take-off and meet it at landing (zero height and rate at both).
    feet_up = np.zeros(ctx.T)
    for b, c in flights:
        s_air = np.clip((t - b) / (c - b), 0, 1)
        air = (y - lift + land * s_air - 0.06 * np.sin(np.pi * s_air) ** 2) * ramp(t, b, b + 0.08) \
            * (1 - ramp(t, c - 0.08, c))
        feet_up = np.where((t > b) & (t < c), air, feet_up)
    lean = curve["lean"]
    R = identity(ctx.T)
    R[:, 0] = rx(lean)
    bend_spine(R, 0.4 * lean)
    turn_head(R, 0.0, -0.5 * lean)
    root = pelvis_at(ctx, y=y, z=-0.25 * np.sin(lean))
    relax_arms(R, ctx, noise=D(2))
    for side, j in (("left", L), ("right", R_)):
        R[:, j["shoulder"]] = arm_rotation(side, D(72) - D(40) * curve["raise"], D(70) * curve["swing"])
    feet = standing_feet(ctx)
    for foot in feet.values():
        foot.anchor[:, 1] += feet_up
        foot.pitch = curve["pitch"].copy()
    return stand(ctx, R, root, "jumping", feet)


def squatting(ctx: Ctx) -> MotionClip:
    t = ctx.t
    period = 2.6 / ctx.speed * ctx.u(0.9, 1.1)
    phase = np.mod(t / period + ctx.u(0, 1), 1.0)
    down = (0.5 - 0.5 * np.cos(2 * np.pi * phase)) ** 1.3
    depth = np.clip(0.38 * ctx.amplitude * ctx.u(0.9, 1.1), 0.05, 0.5)
    R = identity(ctx.T)
    idle(R, ctx, 0.5)
    lean = D(30) * down * depth / 0.38
    R[:, 0] = rx(lean)
    bend_spine(R, 0.25 * lean)
    turn_head(R, 0.0, -0.6 * lean)
    root = pelvis_at(ctx, y=-depth * down, z=-0.16 * down * depth / 0.38)
    relax_arms(R, ctx, noise=D(2))
    for side, j in (("left", L), ("right", R_)):
        # The arms reach forward for balance (leaning the trunk swings hanging arms back).
        R[:, j["shoulder"]] = arm_rotation(side, const(ctx, D(80)), D(80) * down + 1.25 * lean)
    return stand(ctx, R, root, "squatting", standing_feet(ctx, toe_out=D(14), spread=0.06))


def stretching(ctx: Ctx) -> MotionClip:
    t = ctx.t
    seq = ctx.rng.permutation(["up", "side", "twist", "forward"])
    times, t0 = [], ctx.u(0.3, 0.8) / ctx.speed
    while t0 < ctx.seconds:
        for name in seq:
            times.append((t0, name))
            t0 += ctx.u(2.2, 3.0) / ctx.speed
    amp = ctx.amplitude
    up = np.zeros(ctx.T)
    side = np.zeros(ctx.T)
    twist = np.zeros(ctx.T)
    fwd = np.zeros(ctx.T)
    toes = np.zeros(ctx.T)
    for t0, name in times:
        dur = 2.0 / ctx.speed
        w = window(t, t0 + 0.6 / ctx.speed, t0 + dur - 0.6 / ctx.speed, 0.6 / ctx.speed)
        if name == "up":
            up += w
            toes += w * D(12) * amp
        elif name == "side":
            up += w
            side += w * D(22) * amp * np.sign(ctx.rng.standard_normal())
        elif name == "twist":
            twist += w * D(40) * amp * np.sign(ctx.rng.standard_normal())
        else:
            fwd += w * D(35) * amp
    R = identity(ctx.T)
    R[:, 0] = rx(0.5 * fwd) @ rz(0.2 * side)
    bend_spine(R, 0.5 * fwd, side, twist)
    turn_head(R, 0.3 * twist, -D(15) * up + 0.3 * fwd)
    root = pelvis_at(ctx, z=-0.12 * np.sin(0.5 * fwd), y=0.02 * toes / D(12) - 0.01 * fwd / D(35))
    relax_arms(R, ctx)
    for side_name, j in (("left", L), ("right", R_)):
        lower = D(74) - D(160) * up
        elbow = D(14) * (1 - up) + D(5)
        R[:, j["shoulder"]] = arm_rotation(side_name, lower, D(30) * np.sin(np.pi * up) + D(60) * fwd / D(35))
        R[:, j["elbow"]] = elbow_rotation(side_name, elbow)
    feet = standing_feet(ctx)
    for foot in feet.values():
        foot.pitch = toes.copy()
    return stand(ctx, R, root, "stretching", feet)


def kicking(ctx: Ctx) -> MotionClip:
    """Front kicks with the right leg: weight onto the left foot, chamber, snap, recoil, plant."""
    t = ctx.t
    rig = ctx.rig
    act, events = episodes(ctx, rest=(0.6, 1.4), rise=(0.35, 0.5), hold=(0.35, 0.6), fall=(0.35, 0.5))
    shift = np.zeros(ctx.T)
    lift = np.zeros(ctx.T)
    snap = np.zeros(ctx.T)
    amp = np.clip(ctx.amplitude * ctx.u(0.85, 1.15), 0.3, 1.4)
    for t0, a, b, c in events:
        shift += window(t, t0 + 0.05, c + 0.05, 0.3)
        lift += window(t, a, b, a - t0, c - b)
        mid = 0.5 * (a + b)
        snap += window(t, mid - 0.05, mid + 0.05, 0.16)
    base_r = rig.foot_anchor_at_rest("right")
    base_l = rig.foot_anchor_at_rest("left")
    R = identity(ctx.T)
    idle(R, ctx, 0.5)
    lean = -D(12) * snap * amp
    R[:, 0] = rx(lean) @ rz(D(4) * shift)
    bend_spine(R, -0.3 * lean, -D(4) * shift)
    root = pelvis_at(ctx, x=0.09 * shift + 0.5 * (base_l[0] + base_r[0]), drop=0.02)
    height = (0.22 + 0.48 * snap) * amp * lift
    reach_fwd = (0.12 + 0.42 * snap) * amp * lift
    offs = np.stack([0.03 * lift, height, reach_fwd], 1)
    feet = standing_feet(ctx, offsets={"right": offs})
    feet["right"].pitch = D(45) * lift * (0.4 + 0.6 * snap)
    # A raised knee points up-forward: the foot's forward would be parallel to the kick.
    feet["right"].knee = np.stack([const(ctx, 0.0), 0.2 + 1.2 * lift, const(ctx, 1.0)], 1)
    relax_arms(R, ctx)
    for side, j in (("left", L), ("right", R_)):
        R[:, j["shoulder"]] = arm_rotation(side, const(ctx, D(70)) - D(15) * shift, D(35) * shift)
        R[:, j["elbow"]] = elbow_rotation(side, D(14) + D(70) * shift)
    rig.solve_legs(R, root, feet)
    # In the air the foot points along the shin (plantarflexed), not relative to the floor.
    R[:, R_["ankle"]] = slerp_rotations(R[:, R_["ankle"]], rx(D(35) * snap), smoothstep(lift))
    return rig.clip(R, root - rig.J[0], ctx.fps, "kicking")


def boxing(ctx: Ctx) -> MotionClip:
    """Orthodox stance with a bounce; jabs, crosses and hooks at random, guard in between."""
    t = ctx.t
    rig = ctx.rig
    bounce_f = 1.8 * ctx.speed * ctx.u(0.9, 1.1)
    bounce = np.sin(2 * np.pi * bounce_f * t) ** 2
    stance = {"left": np.array([0.07, 0.0, 0.16]), "right": np.array([-0.05, 0.0, -0.18])}
    feet = standing_feet(ctx, toe_out=0.0, offsets={s: np.tile(v, (ctx.T, 1)) for s, v in stance.items()})
    feet["left"].yaw = const(ctx, -D(20))
    feet["right"].yaw = const(ctx, -D(35))
    feet["right"].pitch = D(12) + D(8) * bounce
    feet["left"].pitch = D(4) * bounce
    punches = []
    t0 = ctx.u(0.3, 0.8) / ctx.speed
    while t0 < ctx.seconds:
        punches.append((t0, ctx.rng.choice(["jab", "cross", "hook", "jab"])))
        t0 += ctx.u(0.45, 1.1) / ctx.speed
    # Each channel is the union 1 − Π(1 − w) of its punches: overlaps stay below 1, smoothly.
    free = {(s, k): np.ones(ctx.T) for s in ("left", "right") for k in ("ext", "hook")}
    for t0, kind in punches:
        w = window(t, t0 + 0.12, t0 + 0.16, 0.12, 0.2) * min(ctx.amplitude, 1.0)
        side = "left" if kind in ("jab", "hook") else "right"
        free[side, "hook" if kind == "hook" else "ext"] *= 1.0 - w
    ext = {s: 1.0 - free[s, "ext"] for s in ("left", "right")}
    hook = {s: (1.0 - free[s, "hook"]) * free[s, "ext"] for s in ("left", "right")}
    twist = D(25) * ext["right"] - D(12) * (ext["left"] + hook["left"])
    R = identity(ctx.T)
    R[:, 0] = ry(-D(25) + 0.4 * twist)
    bend_spine(R, D(10), 0.0, 0.6 * twist)
    turn_head(R, D(20) - 0.8 * twist, D(8))
    root = pelvis_at(ctx, x=0.01, z=-0.02, y=-0.035 - 0.02 * bounce)
    relax_arms(R, ctx, noise=D(1))
    G, P = rig.fk(R, root)
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        guard = point(G, P, 15, [sgn * 0.12, -0.14, 0.22])
        aim = np.array([-sgn * 0.08, 0.15, 1.0]) / np.linalg.norm([-sgn * 0.08, 0.15, 1.0])
        punch = P[:, JOINTS[side]["shoulder"]] + np.einsum("tab,b->ta", G[:, 9], 0.97 * rig.arm_length * aim)
        swing = point(G, P, 9, [sgn * 0.04, 0.26, 0.40])
        e = ext[side][:, None]
        hk = hook[side][:, None]
        target = guard * (1 - e - hk) + punch * e + swing * hk
        pole = np.array([sgn * 0.9, -1.0, -0.3]) + hk * np.array([sgn * 0.5, 1.2, 0.0])
        reach(R, ctx, root, side, target, pole, np.ones(ctx.T))
    return stand(ctx, R, root, "boxing", feet)


def clapping(ctx: Ctx) -> MotionClip:
    t = ctx.t
    R = identity(ctx.T)
    idle(R, ctx)
    act, _ = episodes(ctx, rest=(0.6, 1.5), rise=(0.4, 0.6), hold=(1.5, 3.5), fall=(0.4, 0.6))
    root = pelvis_at(ctx)
    relax_arms(R, ctx)
    turn_head(R, 0.0, D(5) * act)
    G, P = ctx.rig.fk(R, root)
    f = 2.4 * ctx.speed * ctx.u(0.85, 1.15)
    gap = 0.065 + 0.13 * ctx.amplitude * (0.5 - 0.5 * np.cos(2 * np.pi * f * t)) ** 0.7
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        target = point(G, P, 9, np.stack([sgn * gap / 2, const(ctx, -0.02), const(ctx, 0.36)], 1))
        reach(R, ctx, root, side, target, np.array([sgn * 0.8, -1.0, -0.2]), act)
        R[:, JOINTS[side]["wrist"]] = rx(-D(60) * act)
    return stand(ctx, R, root, "clapping")


def turning_around(ctx: Ctx) -> MotionClip:
    """Stepping turns of 180° (left or right), pivoting in a few small steps."""
    t = ctx.t
    rig = ctx.rig
    rate = D(ctx.turning if ctx.turning else 110.0 * ctx.speed)
    direction = np.sign(rate) if ctx.turning else np.sign(ctx.rng.standard_normal())
    rate = abs(rate)
    yaw_keys = [(-1.0, 0.0)]
    steps = []  # (side, start, end, yaw_from, yaw_to)
    heading = 0.0
    t0 = ctx.u(0.3, 0.8)
    while t0 < ctx.seconds:
        total = D(180) * direction * np.clip(ctx.amplitude, 0.25, 2.0)
        n_steps = max(2, int(np.ceil(abs(total) / D(30))))  # small steps keep the hips untwisted
        dur = abs(total) / rate
        step_t = dur / n_steps
        # The inside foot goes first: turning left (+yaw), the left foot leads.
        first = "left" if direction > 0 else "right"
        for k in range(n_steps):
            side = first if k % 2 == 0 else ("right" if first == "left" else "left")
            a = t0 + k * step_t
            steps.append((side, a, a + 1.3 * step_t, heading + total * k / n_steps, heading + total * (k + 1) / n_steps))
        yaw_keys += [(t0, heading), (t0 + dur + 0.3 * step_t, heading + total)]
        heading += total
        t0 += dur + 0.3 * step_t + ctx.u(0.5, 1.2) / ctx.speed
    yaw_keys.append((max(ctx.seconds, t0) + 1.0, heading))
    body_yaw = keyframes(t, [k[0] for k in yaw_keys], [k[1] for k in yaw_keys])
    feet = {}
    for side in ("left", "right"):
        sgn = 1.0 if side == "left" else -1.0
        yaw = np.zeros(ctx.T)
        up = np.zeros(ctx.T)
        done = 0.0
        for s_side, a, b, y0, y1 in steps:
            if s_side != side:
                continue
            yaw = yaw + (y1 - done) * ramp(t, a, b)
            up = up + 0.06 * np.sin(np.pi * np.clip((t - a) / (b - a), 0, 1)) ** 2
            done = y1
        rest = rig.foot_anchor_at_rest(side) + [sgn * 0.02, 0.0, 0.0]
        anchor = np.einsum("tab,b->ta", ry(yaw), rest)
        anchor[:, 1] = up
        feet[side] = Foot(anchor, yaw + sgn * D(6), D(10) * up / 0.06)
    R = identity(ctx.T)
    idle(R, ctx, 0.5)
    R[:, 0] = ry(body_yaw)
    turn_head(R, 0.25 * (np.gradient(body_yaw, t) / max(rate, 1e-6)) * D(30), 0.0)
    root = pelvis_at(ctx, drop=0.03)
    relax_arms(R, ctx)
    return stand(ctx, R, root, "turning_around", feet)


def looking_around(ctx: Ctx) -> MotionClip:
    t = ctx.t
    times, yaws, pitches = [], [], []
    t0 = 0.0
    while t0 < ctx.seconds + 2:
        times += [t0, t0 + ctx.u(0.5, 0.9) / ctx.speed]
        y = ctx.u(-70, 70) * ctx.amplitude
        p = ctx.u(-20, 15) * ctx.amplitude
        yaws += [y, y]
        pitches += [p, p]
        t0 = times[-1] + ctx.u(0.6, 1.6) / ctx.speed
    yaw = D(keyframes(t, times[1:], yaws[1:]))
    pitch = D(keyframes(t, times[1:], pitches[1:]))
    shift = smooth_noise(t, ctx.rng, 1, freq=0.12, amp=0.02)[:, 0]
    R = identity(ctx.T)
    idle(R, ctx, 0.5)
    R[:, 0] = ry(0.12 * yaw) @ rz(-D(2) * shift / 0.02)
    bend_spine(R, 0.2 * pitch, 0.0, 0.3 * yaw)
    turn_head(R, 0.58 * yaw, 0.8 * pitch)
    root = pelvis_at(ctx, x=shift)
    relax_arms(R, ctx)
    return stand(ctx, R, root, "looking_around")


def sit_stand(ctx: Ctx) -> MotionClip:
    """Sit down on an (invisible) seat, stay a while, stand up again."""
    t = ctx.t
    rig = ctx.rig
    act, events = episodes(ctx, rest=(0.8, 1.5), rise=(1.2, 1.6), hold=(1.0, 2.5), fall=(1.2, 1.6),
                           first=(0.3, 0.8))
    seat = rig.standing_height * (0.52 + 0.04 * ctx.rng.standard_normal())  # pelvis height when seated
    back = 0.30
    # The trunk leans forward while the hips travel over the feet (rising or lowering).
    travel = np.zeros(ctx.T)
    for t0, a, b, c in events:
        travel += np.sin(np.pi * np.clip((t - t0) / (a - t0), 0, 1)) ** 2
        travel += np.sin(np.pi * np.clip((t - b) / (c - b), 0, 1)) ** 2
    lean = D(38) * ctx.amplitude * travel + D(-6) * act
    R = identity(ctx.T)
    idle(R, ctx, 0.5)
    R[:, 0] = rx(lean)
    bend_spine(R, 0.3 * lean + D(6) * act)
    turn_head(R, 0.0, -0.6 * lean)
    drop = (rig.standing_height - 0.012 - seat) * act
    root = pelvis_at(ctx, y=-drop, z=-back * act ** 0.8 - 0.05 * travel)
    relax_arms(R, ctx)
    for side, j in (("left", L), ("right", R_)):
        R[:, j["shoulder"]] = arm_rotation(side, const(ctx, D(74)), D(45) * act + D(30) * travel)
        R[:, j["elbow"]] = elbow_rotation(side, D(14) + D(35) * act)
    feet = standing_feet(ctx, toe_out=D(10), spread=0.03,
                         offsets={s: np.stack([const(ctx, 0), const(ctx, 0), 0.04 * act], 1) for s in ("left", "right")})
    return stand(ctx, R, root, "sit_stand", feet)


def picking_up(ctx: Ctx) -> MotionClip:
    """Bend and pick something off the floor with the right hand, hold it, put it back."""
    t = ctx.t
    rig = ctx.rig
    down, events = episodes(ctx, rest=(0.5, 1.0), rise=(1.0, 1.4), hold=(0.3, 0.5), fall=(0.9, 1.2))
    hold_obj = np.zeros(ctx.T)
    for t0, a, b, c in events:
        hold_obj += window(t, b, c + 1.0, 0.15)
    R = identity(ctx.T)
    idle(R, ctx, 0.5)
    lean = D(52) * down
    R[:, 0] = rx(lean)
    bend_spine(R, 0.4 * lean, 0.0, -D(10) * down)
    turn_head(R, -D(8) * down, 0.2 * lean)
    root = pelvis_at(ctx, y=-0.36 * np.clip(ctx.amplitude, 0.5, 1.1) * down, z=-0.22 * np.sin(lean))
    relax_arms(R, ctx)
    G, P = rig.fk(R, root)
    floor = np.tile([-0.20, 0.17, 0.36], (ctx.T, 1))   # wrist over the object on the floor, heading frame
    carry = point(G, P, 0, [-0.20, 0.10, 0.28])        # held in front of the hip
    target = floor * down[:, None] + carry * (1 - down[:, None])
    reach(R, ctx, root, "right", target, np.array([-1.0, 0.2, -0.3]), 1 - (1 - down) * (1 - hold_obj))
    R[:, L["shoulder"]] = rx(-0.8 * lean) @ arm_rotation("left", D(74) - D(25) * down, const(ctx, 0.0))
    feet = standing_feet(ctx, toe_out=D(12), spread=0.05)
    return stand(ctx, R, root, "picking_up", feet)


def dancing(ctx: Ctx) -> MotionClip:
    """Step-touch to a beat, hips swaying and bouncing, arms in a seeded pattern."""
    t = ctx.t
    bpm = ctx.u(100, 126) * ctx.speed
    beat = 60.0 / bpm
    b = t / beat + ctx.u(0, 0.3)
    width = 0.22 * np.clip(ctx.amplitude, 0.3, 1.5)
    # Bar of 4 beats: right steps out (1), left closes (2), left steps out (3), right closes (4).
    bar = np.mod(b, 4.0)

    def move(lo, hi):
        return ramp(bar, lo, hi)

    right_x = -width * (move(0.0, 0.7) - move(3.0, 3.7))
    left_x = -width * (move(1.0, 1.7) - move(2.0, 2.7))
    lift_r = 0.05 * (np.sin(np.pi * np.clip(bar / 0.7, 0, 1)) ** 2 + np.sin(np.pi * np.clip((bar - 3) / 0.7, 0, 1)) ** 2)
    lift_l = 0.05 * (np.sin(np.pi * np.clip((bar - 1) / 0.7, 0, 1)) ** 2 + np.sin(np.pi * np.clip((bar - 2) / 0.7, 0, 1)) ** 2)
    feet = standing_feet(ctx, toe_out=D(10), offsets={
        "right": np.stack([right_x, lift_r, const(ctx, 0)], 1),
        "left": np.stack([left_x, lift_l, const(ctx, 0)], 1)})
    centre = 0.5 * (feet["left"].anchor[:, 0] + feet["right"].anchor[:, 0])
    bounce = 0.5 - 0.5 * np.cos(2 * np.pi * b)
    sway = np.sin(np.pi * b)
    R = identity(ctx.T)
    R[:, 0] = rz(D(5) * sway * ctx.amplitude) @ ry(D(8) * np.sin(np.pi * b / 2))
    bend_spine(R, D(5), -D(7) * sway, -D(10) * np.sin(np.pi * b / 2))
    turn_head(R, D(10) * np.sin(np.pi * b / 4), -D(4) * bounce)
    root = pelvis_at(ctx, x=centre, y=-0.03 - 0.035 * bounce * ctx.amplitude, drop=0.0)
    style = ctx.rng.integers(3)
    for side, j in (("left", L), ("right", R_)):
        ph = np.pi * b + (0 if side == "left" else np.pi)
        if style == 0:    # arms pumping in front
            lower, fwd, el = const(ctx, D(70)), D(35) + D(25) * np.sin(ph), D(80) + D(20) * np.sin(ph)
        elif style == 1:  # disco point, alternating up and down
            up = 0.5 + 0.5 * np.sin(ph / 2)
            lower, fwd, el = D(70) - D(110) * up, const(ctx, D(20)), const(ctx, D(20))
        else:             # swinging side to side
            lower, fwd, el = D(60) + D(20) * np.sin(ph), const(ctx, D(25)), const(ctx, D(45))
        R[:, j["shoulder"]] = arm_rotation(side, lower, fwd)
        R[:, j["elbow"]] = elbow_rotation(side, el)
    return stand(ctx, R, root, "dancing", feet)


def crossing_arms(ctx: Ctx) -> MotionClip:
    t = ctx.t
    R = identity(ctx.T)
    idle(R, ctx)
    act, _ = episodes(ctx, rest=(0.8, 1.6), rise=(0.8, 1.1), hold=(2.5, 5.0), fall=(0.7, 1.0))
    shift = smooth_noise(t, ctx.rng, 1, freq=0.12, amp=0.015)[:, 0]
    R[:, 0] = rz(-D(2) * shift / 0.015)
    root = pelvis_at(ctx, x=shift)
    turn_head(R, 0.0, -D(3) * act)
    relax_arms(R, ctx)
    G, P = ctx.rig.fk(R, root)
    # Right forearm over the left, both in front of the chest; each wrist near the other elbow.
    left = point(G, P, 9, [-0.06, -0.16, 0.22])
    right = point(G, P, 9, [0.07, -0.05, 0.26])
    reach(R, ctx, root, "left", left, np.array([1.0, -0.5, 0.0]), act)
    reach(R, ctx, root, "right", right, np.array([-1.0, -0.5, 0.0]), act)
    for side in ("left", "right"):  # hands wrap round the opposite upper arm
        R[:, JOINTS[side]["wrist"]] = elbow_rotation(side, D(35) * act)
    return stand(ctx, R, root, "crossing_arms")


def drinking(ctx: Ctx) -> MotionClip:
    t = ctx.t
    R = identity(ctx.T)
    idle(R, ctx)
    hold, events = episodes(ctx, rest=(0.6, 1.2), rise=(0.5, 0.8), hold=(3.0, 5.0), fall=(0.5, 0.8),
                            first=(0.1, 0.4))
    sip = np.zeros(ctx.T)
    for t0, a, b, c in events:
        s0 = a + ctx.u(0.2, 0.6)
        while s0 + 1.8 < b:
            d = ctx.u(0.8, 1.5)
            sip += window(t, s0 + 0.6, s0 + 0.6 + d, 0.6)
            s0 += 0.6 + d + 0.6 + ctx.u(0.4, 1.2)
    sip = np.clip(sip, 0, 1)
    root = pelvis_at(ctx)
    turn_head(R, 0.0, -D(22) * ctx.amplitude * sip)
    relax_arms(R, ctx)
    G, P = ctx.rig.fk(R, root)
    mouth = point(G, P, 15, [-0.05, -0.16, 0.11])  # wrist below the mouth, cup at the lips
    waist = point(G, P, 0, [-0.17, 0.22, 0.30])
    target = waist + (mouth - waist) * sip[:, None]
    reach(R, ctx, root, "right", target, np.array([-0.9, -0.8, -0.1]), hold)
    R[:, R_["wrist"]] = rz(-D(25) * sip)
    return stand(ctx, R, root, "drinking")


def swimming(ctx: Ctx) -> MotionClip:
    """Standing swim strokes: front crawl (alternating arm circles) or breaststroke."""
    t = ctx.t
    freq = 0.55 * ctx.speed * ctx.u(0.9, 1.1)
    crawl = ctx.rng.uniform() < 0.65
    u0 = ctx.u(0, 1)
    R = identity(ctx.T)
    amp = ctx.amplitude
    root = pelvis_at(ctx, drop=0.02)
    if crawl:
        R[:, 0] = ry(D(6) * np.sin(2 * np.pi * (freq * t + u0)))
        roll = D(14) * amp * np.sin(2 * np.pi * (freq * t + u0))
        bend_spine(R, D(12), 0.0, roll)
        breathe = np.maximum(np.sin(np.pi * (freq * t + u0)), 0) ** 6
        turn_head(R, -D(55) * breathe, D(5))
        for side, j, off in (("left", L, 0.0), ("right", R_, 0.5)):
            u = np.mod(freq * t + u0 + off, 1.0)
            w = u + 0.07 * np.sin(2 * np.pi * u)  # pull a little quicker than recovery
            flex = D(70 + 100 * np.cos(2 * np.pi * w) * np.clip(amp, 0.3, 1.1))
            recover = bump(w, 0.72, 0.35)
            abduct = D(8) + D(45) * recover
            R[:, j["shoulder"]] = arm_rotation(side, D(90) - abduct, flex)
            R[:, j["elbow"]] = elbow_rotation(side, D(15) + D(55) * recover)
    else:
        ph = np.mod(freq * 1.2 * t + u0, 1.0)
        glide = bump(ph, 0.15, 0.3)
        sweep = bump(ph, 0.45, 0.25)
        tuck = bump(ph, 0.75, 0.25)
        bend_spine(R, D(10) + D(8) * sweep)
        turn_head(R, 0.0, -D(12) * sweep)
        for side, j in (("left", L), ("right", R_)):
            lower = D(82) - D(30) * sweep
            fwd = D(85) * glide + D(50) * sweep + D(60) * tuck
            R[:, j["shoulder"]] = arm_rotation(side, lower, fwd)
            R[:, j["elbow"]] = elbow_rotation(side, D(10) + D(20) * sweep + D(110) * tuck)
    return stand(ctx, R, root, "swimming", standing_feet(ctx, toe_out=D(8), spread=0.04))


GENERATORS = {
    "walking": lambda ctx: gait(ctx, "walking"),
    "running": lambda ctx: gait(ctx, "running"),
    "jogging": lambda ctx: gait(ctx, "jogging"),
    "swimming": swimming,
    "phoning": phoning,
    "bowing": bowing,
    "waving": waving,
    "jumping": jumping,
    "squatting": squatting,
    "stretching": stretching,
    "kicking": kicking,
    "boxing": boxing,
    "clapping": clapping,
    "turning_around": turning_around,
    "looking_around": looking_around,
    "sit_stand": sit_stand,
    "picking_up": picking_up,
    "dancing": dancing,
    "crossing_arms": crossing_arms,
    "drinking": drinking,
}
LOCOMOTION = ("walking", "running", "jogging", "turning_around")
