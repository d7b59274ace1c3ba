"""An MJCF humanoid built from a body model's skeleton and mesh.

One MuJoCo body per SMPL joint, named as the joint: the pelvis hangs on a free
joint, every other joint is a 3-DoF ball. Each body carries one capsule fitted to
the rest-pose vertices it owns (largest skinning weight), and 17 bodies carry an
IMU site with an accelerometer and a gyro.

Frames. The world is MuJoCo's Z-up (gravity (0, 0, −9.81), ground plane z = 0);
SMPL's Y-up world maps into it by the fixed rotation C = Rx(+90°),
(x, y, z)_SMPL → (x, −z, y). Only the pelvis pose carries C: every body frame
below it is the SMPL joint frame (at the T-pose: X = subject's left, Y up,
Z forward), so child offsets are SMPL rest offsets and a ball joint's quaternion
is the SMPL local rotation itself. IMU sites keep their body's axes, so the
accelerometer and gyro read in the segment's SMPL frame; the ground y = 0 of a
clip is the plane z = 0.

Joint limits. `JOINT_LIMITS` holds per-joint ranges as a swing–twist box: the
twist about the bone's axis and the two components of the swing rotation vector,
in degrees, about SMPL's local X, Y, Z. Values are typical adult active ranges of
motion from clinical goniometry tables (AAOS, "Joint Motion: Method of Measuring
and Recording", 1965, as reproduced in common physiotherapy references), mapped
onto SMPL's axes by hand:
- SMPL's three spine joints and its neck/head pair split single anatomical
  ranges; each joint is allowed a large share of the total rather than a third,
  since retargets and procedural clips put the bend in different joints.
- Clavicle, finger (SMPL "hand") and toe ("foot") ranges are coarse; SMPL has
  no elbow/knee side-bend, so those get a small allowance for fitting noise.
- Left and centre joints are listed; right joints are checked as mirror images
  (x, y, z) → (x, −y, −z) of the rotation vector.
- The shoulder's twist (humeral rotation) is measured from the arm hanging at the
  side, where clinical rotation is measured, not from the T-pose: measured from
  the T-pose, raising the arm forwards would read as up to 180° of twist
  (Codman's paradox). Within 60° of straight up the twist is not checked.
In the MJCF each ball joint gets MuJoCo's only ball limit, a cone on the total
rotation angle, set to the box's largest swing plus its largest twist (capped at
180°): an outer bound for anyone who simulates the model, looser than the box.
"""

from __future__ import annotations

import dataclasses
import time
from xml.sax.saxutils import quoteattr

import numpy as np

from common.errors import InputError
from motions.clips import MotionClip
from motions.rotations import axis_angle_to_matrix, matrix_to_quaternion
from motions.smpl_file import NUM_JOINTS, SMPL_JOINT_NAMES

WORLD_FROM_SMPL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # C = Rx(+90°)
GRAVITY = 9.81
GRAVITY_SMPL = np.array([0.0, -GRAVITY, 0.0])  # the same gravity in SMPL's Y-up frame


@dataclasses.dataclass(frozen=True)
class ImuSite:
    """A Noitom-style sensor: the segment it rides on and the surface side it sits on."""

    name: str
    joint: str
    side: tuple[float, float, float]  # outward direction in the T-pose SMPL frame


# The 17 sensors of a Noitom Perception Neuron-style suit. Each sits on its
# capsule's surface at mid-length, on the side a strap would hold it.
IMU_SITES: tuple[ImuSite, ...] = (
    ImuSite("head", "head", (0.0, 0.0, -1.0)),                    # back of the head (headband)
    ImuSite("spine", "spine3", (0.0, 0.0, -1.0)),                 # upper back, between the shoulder blades
    ImuSite("hips", "pelvis", (0.0, 0.0, -1.0)),                  # sacrum
    ImuSite("left_shoulder", "left_collar", (0.0, 0.0, -1.0)),    # on the shoulder blade
    ImuSite("right_shoulder", "right_collar", (0.0, 0.0, -1.0)),
    ImuSite("left_upper_arm", "left_shoulder", (0.0, 1.0, 0.0)),  # lateral once the arm hangs down
    ImuSite("right_upper_arm", "right_shoulder", (0.0, 1.0, 0.0)),
    ImuSite("left_forearm", "left_elbow", (0.0, 1.0, 0.0)),       # back of the forearm (palm down in T-pose)
    ImuSite("right_forearm", "right_elbow", (0.0, 1.0, 0.0)),
    ImuSite("left_hand", "left_wrist", (0.0, 1.0, 0.0)),          # back of the hand
    ImuSite("right_hand", "right_wrist", (0.0, 1.0, 0.0)),
    ImuSite("left_thigh", "left_hip", (1.0, 0.0, 0.0)),           # outer thigh
    ImuSite("right_thigh", "right_hip", (-1.0, 0.0, 0.0)),
    ImuSite("left_shin", "left_knee", (0.0, 0.0, 1.0)),           # front of the shin
    ImuSite("right_shin", "right_knee", (0.0, 0.0, 1.0)),
    ImuSite("left_foot", "left_ankle", (0.0, 1.0, 0.0)),          # top of the foot
    ImuSite("right_foot", "right_ankle", (0.0, 1.0, 0.0)),
)
IMU_NAMES: tuple[str, ...] = tuple(s.name for s in IMU_SITES)


@dataclasses.dataclass(frozen=True)
class JointLimit:
    """Swing–twist box in degrees; `twist_axis` (0, 1, 2) is the bone's axis among X, Y, Z.

    `twist_reference` (axis-angle, degrees) is the posture the twist is measured
    from, when that is not the T-pose.
    """

    twist_axis: int
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    twist_reference: tuple[float, float, float] | None = None


# Signs in SMPL's frame (left side): hip flexion is −X, knee flexion +X, ankle
# plantarflexion +X, spine/neck flexion +X, shoulder abduction above the T-pose
# +Z and horizontal flexion −Y, elbow flexion −Y, wrist flexion −Z, ulnar
# deviation +Y, ankle eversion +Z.
JOINT_LIMITS: dict[str, JointLimit] = {
    # hip: flexion 120, extension 30, abduction 45, adduction 30, rotation 45/45
    "left_hip": JointLimit(1, (-120.0, -45.0, -30.0), (30.0, 45.0, 45.0)),
    # knee: flexion 135, hyperextension 10; tibial rotation 40; varus/valgus allowance 10
    "left_knee": JointLimit(1, (-10.0, -40.0, -10.0), (135.0, 40.0, 10.0)),
    # ankle: dorsiflexion 35 (weight-bearing, as in a lunge or a landing; 20 unloaded), plantarflexion 50,
    # foot ab/adduction 30, inversion 35, eversion 15
    "left_ankle": JointLimit(2, (-35.0, -30.0, -35.0), (50.0, 30.0, 15.0)),
    # toes (MTP): extension 70, flexion 45
    "left_foot": JointLimit(2, (-70.0, -20.0, -20.0), (45.0, 20.0, 20.0)),
    # thoracolumbar spine (flexion 80, extension 25, lateral 35, rotation 45), per SMPL joint
    "spine1": JointLimit(1, (-25.0, -25.0, -20.0), (40.0, 25.0, 20.0)),
    "spine2": JointLimit(1, (-25.0, -25.0, -20.0), (40.0, 25.0, 20.0)),
    "spine3": JointLimit(1, (-25.0, -25.0, -20.0), (40.0, 25.0, 20.0)),
    # cervical spine (flexion 45, extension 45, lateral 45, rotation 80), per SMPL joint
    "neck": JointLimit(1, (-35.0, -50.0, -25.0), (35.0, 50.0, 25.0)),
    "head": JointLimit(1, (-35.0, -50.0, -25.0), (35.0, 50.0, 25.0)),
    # clavicle: elevation 45, depression 10, protraction/retraction 30, axial rotation 30
    "left_collar": JointLimit(0, (-30.0, -30.0, -10.0), (30.0, 30.0, 45.0)),
    # shoulder swing from the T-pose: arm down −90 (adduction), overhead +90, horizontal flexion 135,
    # horizontal extension 45 (the box reaches +90 on Y so arm-swing extension behind the body fits);
    # internal/external rotation 70/90, measured from the arm hanging at the side
    "left_shoulder": JointLimit(0, (-90.0, -135.0, -95.0), (90.0, 90.0, 90.0), twist_reference=(0.0, 0.0, -90.0)),
    # elbow: flexion 150, hyperextension 10, pronation/supination shared with the wrist
    "left_elbow": JointLimit(0, (-90.0, -150.0, -15.0), (90.0, 10.0, 15.0)),
    # wrist: flexion 80, extension 70, radial deviation 20, ulnar deviation 30
    "left_wrist": JointLimit(0, (-80.0, -20.0, -80.0), (80.0, 30.0, 70.0)),
    # fingers (SMPL "hand"): MCP flexion 90, extension 45
    "left_hand": JointLimit(0, (-20.0, -20.0, -90.0), (20.0, 20.0, 45.0)),
}


def joint_limit(name: str) -> JointLimit | None:
    """The box for an SMPL joint (right joints use the left's, mirrored); None for the pelvis."""
    return JOINT_LIMITS.get(name.replace("right_", "left_"))


@dataclasses.dataclass(frozen=True)
class Capsule:
    """A capsule in its joint's body frame: the segment start–end and the radius (metres)."""

    joint: int
    start: np.ndarray
    end: np.ndarray
    radius: float

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.start + self.end)

    @property
    def length(self) -> float:
        """End to end, caps included."""
        return float(np.linalg.norm(self.end - self.start) + 2 * self.radius)


@dataclasses.dataclass(frozen=True)
class Humanoid:
    """The compiled humanoid and what is needed to drive and read it."""

    xml: str
    model: object                      # mujoco.MjModel
    rest_joints: np.ndarray            # (24, 3) SMPL T-pose joints of this shape
    capsules: tuple[Capsule, ...]      # one per SMPL joint, in SMPL order
    excluded_pairs: tuple[tuple[str, str], ...]  # body pairs whose capsules already touch at rest
    qpos_adr: np.ndarray               # (24,) qpos address of each SMPL joint (root: position first)
    sensor_adr: np.ndarray             # (17, 2) sensordata address of each site's (accelerometer, gyro)
    site_ids: np.ndarray               # (17,) MuJoCo site ids in IMU_SITES order
    build_seconds: float


def fit_capsules(body, betas=None, radius_percentile: float = 50.0,
                 extent_percentiles: tuple[float, float] = (2.0, 98.0)) -> tuple[Capsule, ...]:
    """One capsule per joint from the rest-pose vertices the joint owns.

    The axis is the segment's principal direction through its centroid (for a limb
    that is the bone; for a torso slab it runs left–right, which fits the torso
    better than a vertical bone would). The radius is a percentile of the vertices'
    distances to that axis; the ends are percentiles of their positions along it.
    """
    verts = body.rest_vertices(betas)
    joints = body.rest_joints(betas)
    owner = np.argmax(body.data.weights, axis=1)
    capsules = []
    for j in range(NUM_JOINTS):
        pts = verts[owner == j]
        if len(pts) < 2:
            raise InputError(f"body model '{body.name}': joint {SMPL_JOINT_NAMES[j]} owns {len(pts)} "
                             "vertices (largest skinning weight); at least 2 are needed to fit a capsule")
        centroid = pts.mean(axis=0)
        rel = pts - centroid
        _, _, vt = np.linalg.svd(rel, full_matrices=False)
        axis = vt[0]
        along = rel @ axis
        radial = np.linalg.norm(rel - along[:, None] * axis, axis=1)
        radius = float(np.percentile(radial, radius_percentile))
        lo, hi = np.percentile(along, extent_percentiles)
        radius = max(min(radius, 0.5 * (hi - lo)), 1e-3)
        a, b = lo + radius, hi - radius
        if a > b:
            a = b = 0.5 * (lo + hi)
        # Stored relative to the joint, i.e. in the body's frame.
        capsules.append(Capsule(j, centroid + a * axis - joints[j], centroid + b * axis - joints[j], radius))
    return tuple(capsules)


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.ravel(v))


def _cone_degrees(limit: JointLimit) -> float:
    span = np.maximum(np.abs(limit.lo), np.abs(limit.hi))
    twist = span[limit.twist_axis]
    swing = np.linalg.norm(np.delete(span, limit.twist_axis))
    return float(min(180.0, swing + twist))


def _site_pos(cap: Capsule, side: np.ndarray) -> np.ndarray:
    """On the capsule's surface at mid-length, towards `side` (on the cap if `side` runs along the axis)."""
    side = side / np.linalg.norm(side)
    seg = cap.end - cap.start
    length = np.linalg.norm(seg)
    if length < 1e-9:
        return cap.centre + cap.radius * side
    axis = seg / length
    perp = side - (side @ axis) * axis
    if np.linalg.norm(perp) > 1e-6:
        return cap.centre + cap.radius * perp / np.linalg.norm(perp)
    return (cap.end if side @ axis > 0 else cap.start) + cap.radius * side


def _xml(rest_joints: np.ndarray, capsules, parents, exclusions) -> str:
    children = {j: [c for c in range(NUM_JOINTS) if parents[c] == j] for j in range(NUM_JOINTS)}
    sites = {s.joint: s for s in IMU_SITES}
    root_quat = matrix_to_quaternion(WORLD_FROM_SMPL)
    lines = [
        '<mujoco model="lidarcap_humanoid">',
        '  <compiler angle="degree" autolimits="true"/>',
        f'  <option gravity="0 0 {-GRAVITY}" timestep="0.005"/>',
        '  <default>',
        '    <geom type="capsule" density="1000" contype="1" conaffinity="1" rgba="0.75 0.6 0.5 1"/>',
        '    <site size="0.015" rgba="0.1 0.4 0.9 1"/>',
        '  </default>',
        '  <worldbody>',
        '    <geom name="ground" type="plane" size="0 0 0.05" contype="0" conaffinity="0" rgba="0.8 0.8 0.8 1"/>',
    ]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        name = SMPL_JOINT_NAMES[j]
        if parents[j] < 0:
            lines.append(f'{pad}<body name="{name}" pos="{_fmt(WORLD_FROM_SMPL @ rest_joints[j])}" '
                         f'quat="{_fmt(root_quat)}">')
            lines.append(f'{pad}  <freejoint name="{name}"/>')
        else:
            lines.append(f'{pad}<body name="{name}" pos="{_fmt(rest_joints[j] - rest_joints[parents[j]])}">')
            cone = _cone_degrees(joint_limit(name))
            lines.append(f'{pad}  <joint name="{name}" type="ball" range="0 {cone:.6g}"/>')
        cap = capsules[j]
        lines.append(f'{pad}  <geom name="{name}" fromto="{_fmt(cap.start)} {_fmt(cap.end)}" '
                     f'size="{cap.radius:.6g}"/>')
        if name in sites:
            site = sites[name]
            lines.append(f'{pad}  <site name="imu_{site.name}" pos="{_fmt(_site_pos(cap, np.array(site.side)))}"/>')
        for c in children[j]:
            emit(c, depth + 1)
        lines.append(f"{pad}</body>")

    emit(0, 2)
    lines.append("  </worldbody>")
    if exclusions:
        lines.append("  <contact>")
        lines += [f"    <exclude body1={quoteattr(a)} body2={quoteattr(b)}/>" for a, b in exclusions]
        lines.append("  </contact>")
    lines.append("  <sensor>")
    for s in IMU_SITES:
        lines.append(f'    <accelerometer name="imu_{s.name}_acc" site="imu_{s.name}"/>')
        lines.append(f'    <gyro name="imu_{s.name}_gyro" site="imu_{s.name}"/>')
    lines.append("  </sensor>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def contact_pairs(model, data) -> list[tuple[str, str, float]]:
    """(body, body, penetration depth in m) of every capsule contact at data.qpos.

    The two names are SMPL joint names in SMPL order.
    """
    import mujoco
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    out = []
    for i in range(data.ncon):
        c = data.contact[i]
        names = sorted((mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
                        for g in (c.geom1, c.geom2)), key=SMPL_JOINT_NAMES.index)
        out.append((names[0], names[1], float(-c.dist)))
    return out


def build_humanoid(body, betas=None, radius_percentile: float = 50.0) -> Humanoid:
    """Fit the capsules for `betas`, write the MJCF and compile it."""
    import mujoco
    start = time.perf_counter()
    rest = body.rest_joints(betas)
    capsules = fit_capsules(body, betas, radius_percentile)
    parents = np.asarray(body.parents)
    # Capsules that already overlap in the T-pose are part of the body's shape, not
    # a glitch: compile once, find them, and exclude those pairs from collision.
    model = mujoco.MjModel.from_xml_string(_xml(rest, capsules, parents, ()))
    data = mujoco.MjData(model)
    touching = sorted({(a, b) for a, b, _ in contact_pairs(model, data)})
    xml = _xml(rest, capsules, parents, touching)
    if touching:
        model = mujoco.MjModel.from_xml_string(xml)
    jnt = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in SMPL_JOINT_NAMES]
    sensor_adr = np.array([[model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"imu_{s}_{k}")]
                            for k in ("acc", "gyro")] for s in IMU_NAMES])
    site_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"imu_{s}") for s in IMU_NAMES])
    return Humanoid(xml=xml, model=model, rest_joints=rest, capsules=capsules,
                    excluded_pairs=tuple(touching), qpos_adr=np.asarray(model.jnt_qposadr[jnt]),
                    sensor_adr=sensor_adr, site_ids=site_ids,
                    build_seconds=time.perf_counter() - start)


def clip_qpos(humanoid: Humanoid, pose: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """MuJoCo qpos (T, nq) for SMPL pose (T, 72) and trans (T, 3) in SMPL's Y-up frame."""
    T = pose.shape[0]
    rot = axis_angle_to_matrix(pose.reshape(T, NUM_JOINTS, 3))
    quats = matrix_to_quaternion(rot)
    quats[:, 0] = matrix_to_quaternion(WORLD_FROM_SMPL @ rot[:, 0])
    qpos = np.zeros((T, humanoid.model.nq))
    adr = humanoid.qpos_adr
    qpos[:, adr[0]:adr[0] + 3] = (trans + humanoid.rest_joints[0]) @ WORLD_FROM_SMPL.T
    qpos[:, adr[0] + 3:adr[0] + 7] = quats[:, 0]
    for j in range(1, NUM_JOINTS):
        qpos[:, adr[j]:adr[j] + 4] = quats[:, j]
    return qpos



def as_clip(clip) -> MotionClip:
    """A MotionClip from itself, an object with its attributes, or a mapping with its keys."""
    if isinstance(clip, MotionClip):
        return clip
    get = clip.get if isinstance(clip, dict) else (lambda key, default=None: getattr(clip, key, default))
    missing = [k for k in ("pose", "trans", "fps") if get(k) is None]
    if missing:
        raise InputError(f"clip: missing {', '.join(missing)}; a clip needs pose (T, 72), trans (T, 3) and fps")
    return MotionClip(pose=get("pose"), trans=get("trans"), fps=get("fps"), kind=get("kind", "") or "",
                      source=get("source", "") or "", betas=get("betas"))
