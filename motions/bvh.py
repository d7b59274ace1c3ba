"""BVH motion files: parsing, forward kinematics and retargeting onto the 24 SMPL joints.

A BVH file is a joint hierarchy (OFFSET per joint, CHANNELS in a per-joint order)
followed by one line of channel values per frame (formats.md §10). Local rotation =
product of the elementary rotations in the listed channel order, so
`Zrotation Yrotation Xrotation` gives R = Rz·Ry·Rx; a joint's global transform is
its parent's global transform times [R | OFFSET + position channels].

Retargeting matches global rotations (body_and_motions.md §3.2): with G_b the global
rotation of BVH bone b, and A_b the minimal rotation taking that bone's rest
direction onto the target body's rest direction (for the joints listed in the map's
`align`), the SMPL joint j mapped to b gets the global rotation Q_j = G_b·A_bᵀ and the
local rotation R_j = Q_parent(j)ᵀ·Q_j. Intermediate BVH joints (LHipJoint, the lower
neck) drop out because G is global; an unmapped SMPL joint follows its parent
(identity local rotation). Two refinements keep local rotations anatomical without
changing any bone direction: a hinge's measured bending axis is turned onto SMPL's
(CMU elbows bend about a tilted axis of the T-pose frame, which SMPL would read as a
sideways elbow bend), and unaligned bones inherit their ancestor's A.

Joint-map YAML schema (`configs/joint_maps/*.yaml` hold the two CMU releases):

    name: my_skeleton          # a label
    units: 0.01                # metres per BVH length unit
    up: y                      # the file's up axis: y, or z (turned to Y up)
    skip_frames: 0             # leading frames to drop (e.g. an added T-pose)
    joints:                    # SMPL joint name -> BVH joint name; pelvis is required
      pelvis: Hips
      left_hip: LeftUpLeg
      ...
    align: [left_hip, ...]     # SMPL joints whose bone direction at rest is aligned
                               # with the target's (joints whose BVH rest differs
                               # from SMPL's T-pose, e.g. abducted thighs, A-pose arms)
    hinges: [left_elbow, ...]  # knees/elbows (in align, with their parents) whose bending
                               # axis is measured from the data and turned onto SMPL's
    detect: []                 # optional: extra BVH names that must exist for
                               # auto-detection (the mapped names always must)

The BVH's zero-rotation pose must face +Z (after the `up` conversion) as SMPL's
T-pose does; bones not listed in `align` must already point as in the T-pose.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from common.config import ConfigError, choice, load_config, rng
from common.errors import InputError
from motions.ik import frame_from, minimal_rotation
from motions.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from motions.smpl_file import SMPL_JOINT_NAMES, SMPL_PARENTS

CMU_UNITS_M = 0.0564444  # 1/0.45 inch per cgspeed BVH unit
_AXES = {"x": 0, "y": 1, "z": 2}
# The rotation taking a Z-up world (facing −Y at rest) to SMPL's Y-up world (facing +Z).
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
# Frame rates a motion file may declare: motion capture runs at tens to a few thousand Hz;
# beyond these bounds a typo (a frame time of 1e-300 s) would ask for absurd clip lengths.
FRAME_RATE_RANGE_HZ = (0.1, 10000.0)
_MAX_DEPTH = 200  # human skeletons nest some 10-30 joints; deeper would exhaust the parser's stack
_MAX_ROTATION_DEG = 1e4  # unwrapped angles pass 360, but not by orders of magnitude


@dataclasses.dataclass(frozen=True)
class Skeleton:
    names: tuple[str, ...]
    parents: np.ndarray               # (J,), parents[0] = −1; parents precede children
    offsets: np.ndarray               # (J, 3) rest offsets from the parent, file units
    channels: tuple[tuple[str, ...], ...]  # per joint, as listed (e.g. "Zrotation")
    end_sites: dict[int, np.ndarray]  # joint index -> End Site offset

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclasses.dataclass(frozen=True)
class BVH:
    skeleton: Skeleton
    values: np.ndarray    # (N, C) channel values per frame, degrees and file units
    frame_time: float     # seconds
    path: str = ""

    @property
    def fps(self) -> float:
        """Frames per second; a truncated header (.0083333 for 1/120) snaps to the integer rate."""
        fps = 1.0 / self.frame_time
        return float(round(fps)) if abs(fps - round(fps)) < 1e-4 * fps else fps

    @property
    def num_frames(self) -> int:
        return self.values.shape[0]


def read_bvh(path: str | Path) -> BVH:
    """Parse a BVH file (LF or CRLF); malformed files raise InputError naming the line."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read BVH file ({exc.strerror})") from None
    lines = text.splitlines()
    motion_at = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    if motion_at is None:
        raise InputError(f"{path}: no MOTION section; a BVH file needs HIERARCHY then MOTION")
    skeleton = _parse_hierarchy(lines[:motion_at], path)
    values, frame_time = _parse_motion(lines, motion_at, skeleton, path)
    return BVH(skeleton, values, frame_time, str(path))


def _parse_hierarchy(lines: list[str], path: Path) -> Skeleton:
    tokens: list[tuple[str, int]] = []
    for lineno, line in enumerate(lines, start=1):
        for tok in line.replace("{", " { ").replace("}", " } ").split():
            tokens.append((tok, lineno))
    pos = 0

    def fail(msg: str) -> InputError:
        where = tokens[min(pos, len(tokens) - 1)][1] if tokens else 1
        return InputError(f"{path}:{where}: {msg}")

    def take(expected: str | None = None) -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise fail(f"hierarchy ends early (expected {expected or 'more tokens'})")
        tok = tokens[pos][0]
        if expected is not None and tok.upper() != expected.upper():
            raise fail(f"expected '{expected}', got '{tok}'")
        pos += 1
        return tok

    def numbers(n: int, what: str) -> list[float]:
        nonlocal pos
        out = []
        for _ in range(n):
            tok = take()
            try:
                value = float(tok)
                problem = "" if math.isfinite(value) else "expected a finite number"
            except ValueError:
                problem = "expected a number"
            if problem:
                pos -= 1  # the error names the line of the bad token, not of the next one
                raise fail(f"{what}: {problem}, got '{tok}'")
            out.append(value)
        return out

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, np.ndarray] = {}
    name_lines: dict[str, int] = {}

    def joint(parent: int, depth: int) -> None:
        if depth > _MAX_DEPTH:
            raise fail(f"joints nested more than {_MAX_DEPTH} deep; expected a body skeleton")
        me = len(names)
        name_tokens = []
        while pos < len(tokens) and tokens[pos][0] != "{":
            name_tokens.append(take())
        name = " ".join(name_tokens) or f"joint{me}"
        lineno = tokens[pos - 1][1] if name_tokens else tokens[min(pos, len(tokens) - 1)][1]
        # Joint maps and `Skeleton.index` look joints up by name: a repeated one is ambiguous.
        if name in name_lines:
            raise InputError(f"{path}:{lineno}: joint name '{name}' is used twice (first at line "
                             f"{name_lines[name]}); joint names must be unique")
        name_lines[name] = lineno
        names.append(name)
        parents.append(parent)
        take("{")
        take("OFFSET")
        offsets.append(numbers(3, f"OFFSET of {names[me]}"))
        chans: tuple[str, ...] = ()
        if pos < len(tokens) and tokens[pos][0].upper() == "CHANNELS":
            take()
            count_tok = take()
            if not count_tok.isdigit():
                raise fail(f"CHANNELS of {names[me]}: expected a count, got '{count_tok}'")
            chans = tuple(take() for _ in range(int(count_tok)))
            for c in chans:
                if c[:1].lower() not in _AXES or c[1:].lower() not in ("rotation", "position"):
                    raise fail(f"CHANNELS of {names[me]}: unknown channel '{c}' (expected "
                               "Xposition..Zposition, Xrotation..Zrotation)")
        channels.append(chans)
        while True:
            tok = take()
            key = tok.upper()
            if key == "}":
                return
            if key == "JOINT":
                joint(me, depth + 1)
            elif key == "END":
                take("Site")
                take("{")
                take("OFFSET")
                end_sites[me] = np.array(numbers(3, f"End Site OFFSET of {names[me]}"))
                take("}")
            else:
                raise fail(f"unexpected '{tok}' inside joint {names[me]}")

    take("HIERARCHY")
    take("ROOT")
    joint(-1, 0)
    if pos != len(tokens):
        raise fail(f"unexpected '{tokens[pos][0]}' after the root joint (one ROOT per file)")
    return Skeleton(tuple(names), np.array(parents), np.array(offsets, dtype=np.float64),
                    tuple(channels), end_sites)


def _parse_motion(lines: list[str], motion_at: int, skeleton: Skeleton, path: Path) -> tuple[np.ndarray, float]:
    num_channels = skeleton.num_channels
    body = [(i + 1, ln.strip()) for i, ln in enumerate(lines) if i > motion_at and ln.strip()]
    if len(body) < 2:
        raise InputError(f"{path}: MOTION section needs 'Frames:' and 'Frame Time:' lines")

    def header(entry: tuple[int, str], label: str) -> str:
        lineno, text = entry
        if not text.lower().startswith(label.lower()):
            raise InputError(f"{path}:{lineno}: expected '{label} ...', got '{text[:40]}'")
        return text[len(label):].strip()

    n_tok = header(body[0], "Frames:")
    dt_tok = header(body[1], "Frame Time:")
    try:
        n_frames = int(n_tok)
        frame_time = float(dt_tok)
    except ValueError:
        raise InputError(f"{path}:{body[0][0]}: bad 'Frames:'/'Frame Time:' values "
                         f"({n_tok!r}, {dt_tok!r})") from None
    lo, hi = FRAME_RATE_RANGE_HZ
    if not 1.0 / hi <= frame_time <= 1.0 / lo:
        raise InputError(f"{path}:{body[1][0]}: Frame Time {frame_time:g} s is out of range; expected "
                         f"{1.0 / hi:g} to {1.0 / lo:g} s (a frame rate of {lo:g} to {hi:g} Hz)")
    data = body[2:]
    if len(data) != n_frames:
        raise InputError(f"{path}: header says Frames: {n_frames} but {len(data)} motion lines follow")
    if n_frames == 0:
        raise InputError(f"{path}: the MOTION section has no frames")
    values = np.empty((n_frames, num_channels))
    for k, (lineno, text) in enumerate(data):
        parts = text.split()
        if len(parts) != num_channels:
            raise InputError(f"{path}:{lineno}: {len(parts)} values on motion line {k} but the "
                             f"hierarchy declares {num_channels} channels")
        try:
            values[k] = [float(p) for p in parts]
        except ValueError:
            raise InputError(f"{path}:{lineno}: motion line {k} holds a non-number") from None
    if not np.all(np.isfinite(values)):
        k = int(np.argwhere(~np.isfinite(values))[0][0])
        raise InputError(f"{path}:{data[k][0]}: motion line {k} holds NaN or inf")
    rotation = np.array([c[1:].lower() == "rotation" for chans in skeleton.channels for c in chans], bool)
    big = np.abs(values[:, rotation]) > _MAX_ROTATION_DEG
    if np.any(big):
        k = int(np.argwhere(big)[0][0])
        raise InputError(f"{path}:{data[k][0]}: motion line {k} has a rotation beyond "
                         f"{_MAX_ROTATION_DEG:g} degrees; expected angles in degrees")
    return values, frame_time


def local_transforms(bvh: BVH) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local rotations (N, J, 3, 3) and translations (N, J, 3), file units."""
    sk = bvh.skeleton
    N, J = bvh.num_frames, len(sk.names)
    rot = np.broadcast_to(np.eye(3), (N, J, 3, 3)).copy()
    trans = np.broadcast_to(sk.offsets, (N, J, 3)).copy()
    col = 0
    for j, chans in enumerate(sk.channels):
        for c in chans:
            axis = _AXES[c[0].lower()]
            v = bvh.values[:, col]
            if c[1:].lower() == "position":
                trans[:, j, axis] += v
            else:
                aa = np.zeros((N, 3))
                aa[:, axis] = np.deg2rad(v)
                rot[:, j] = rot[:, j] @ axis_angle_to_matrix(aa)
            col += 1
    return rot, trans


def forward_kinematics(bvh: BVH) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations (N, J, 3, 3) and joint positions (N, J, 3) in file units."""
    rot, trans = local_transforms(bvh)
    G = np.empty_like(rot)
    P = np.empty_like(trans)
    for j, p in enumerate(bvh.skeleton.parents):
        if p < 0:
            G[:, j], P[:, j] = rot[:, j], trans[:, j]
        else:
            G[:, j] = G[:, p] @ rot[:, j]
            P[:, j] = P[:, p] + np.einsum("nab,nb->na", G[:, p], trans[:, j])
    return G, P


def rest_positions(skeleton: Skeleton) -> np.ndarray:
    """Joint positions (J, 3) with every channel at zero."""
    P = np.zeros((len(skeleton.names), 3))
    for j, p in enumerate(skeleton.parents):
        P[j] = skeleton.offsets[j] + (P[p] if p >= 0 else 0.0)
    return P


@dataclasses.dataclass(frozen=True)
class JointMap:
    """How a BVH skeleton maps onto SMPL's 24 joints (schema in the module docstring)."""

    joints: dict[str, str]
    name: str = ""
    units: float = dataclasses.field(default=1.0, metadata=rng(0.0, None, lo_open=True))
    up: str = dataclasses.field(default="y", metadata=choice("y", "z"))
    skip_frames: int = dataclasses.field(default=0, metadata=rng(0, None))
    align: tuple[str, ...] = ()
    hinges: tuple[str, ...] = ()
    detect: tuple[str, ...] = ()

    def validate(self) -> None:
        unknown = sorted(set(self.joints) - set(SMPL_JOINT_NAMES))
        if unknown:
            raise ConfigError(f"key 'joints': unknown SMPL joint(s) {unknown}; expected names from "
                              f"{list(SMPL_JOINT_NAMES)}")
        if "pelvis" not in self.joints:
            raise ConfigError("key 'joints': the pelvis must be mapped")
        for j in self.align:
            if j not in self.joints:
                raise ConfigError(f"key 'align': '{j}' is not mapped in 'joints'")
            kids = _smpl_children(SMPL_JOINT_NAMES.index(j))
            if len(kids) != 1 or SMPL_JOINT_NAMES[kids[0]] not in self.joints:
                raise ConfigError(f"key 'align': '{j}' needs exactly one mapped SMPL child joint")
        for h in self.hinges:
            parent = SMPL_JOINT_NAMES[SMPL_PARENTS[SMPL_JOINT_NAMES.index(h)]] if h in SMPL_JOINT_NAMES else ""
            if h not in _HINGE_AXES or h not in self.align or parent not in self.align:
                raise ConfigError(f"key 'hinges': '{h}' must be a knee or elbow listed in 'align' with "
                                  f"its parent joint; expected names from {list(_HINGE_AXES)}")


def _smpl_children(j: int) -> list[int]:
    return [c for c in range(len(SMPL_PARENTS)) if SMPL_PARENTS[c] == j]


_LIMBS = ("left_hip", "right_hip", "left_knee", "right_knee",
          "left_shoulder", "right_shoulder", "left_elbow", "right_elbow")

_HINGES = ("left_knee", "right_knee", "left_elbow", "right_elbow")
CMU_MOTIONBUILDER = JointMap(
    name="cmu_motionbuilder", units=CMU_UNITS_M, up="y", skip_frames=1, align=_LIMBS, hinges=_HINGES,
    joints={
        "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "LowerBack",
        "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine",
        "left_ankle": "LeftFoot", "right_ankle": "RightFoot", "spine3": "Spine1",
        "left_foot": "LeftToeBase", "right_foot": "RightToeBase", "neck": "Neck1",
        "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
        "left_shoulder": "LeftArm", "right_shoulder": "RightArm",
        "left_elbow": "LeftForeArm", "right_elbow": "RightForeArm",
        "left_wrist": "LeftHand", "right_wrist": "RightHand",
    })
CMU_3DSMAX = JointMap(
    name="cmu_3dsmax", units=CMU_UNITS_M, up="y", skip_frames=0, align=_LIMBS, hinges=_HINGES,
    joints={
        "pelvis": "Hips", "left_hip": "LeftHip", "right_hip": "RightHip", "spine1": "lowerback",
        "left_knee": "LeftKnee", "right_knee": "RightKnee", "spine2": "Chest",
        "left_ankle": "LeftAnkle", "right_ankle": "RightAnkle", "spine3": "Chest2",
        "left_foot": "LeftToe", "right_foot": "RightToe", "neck": "Neck",
        "left_collar": "LeftCollar", "right_collar": "RightCollar", "head": "Head",
        "left_shoulder": "LeftShoulder", "right_shoulder": "RightShoulder",
        "left_elbow": "LeftElbow", "right_elbow": "RightElbow",
        "left_wrist": "LeftWrist", "right_wrist": "RightWrist",
    })
BUILTIN_MAPS = (CMU_MOTIONBUILDER, CMU_3DSMAX)

# SMPL T-pose bone directions, used when no target body is given.
_CANONICAL_DIRECTIONS = {
    "left_hip": (0, -1, 0), "right_hip": (0, -1, 0), "left_knee": (0, -1, 0), "right_knee": (0, -1, 0),
    "left_shoulder": (1, 0, 0), "left_elbow": (1, 0, 0), "right_shoulder": (-1, 0, 0), "right_elbow": (-1, 0, 0),
}


def load_joint_map(path: str | Path) -> JointMap:
    return load_config(JointMap, path)


def detect_joint_map(skeleton: Skeleton, path: str = "") -> JointMap:
    """The built-in map whose joint names all occur in the skeleton (the CMU releases)."""
    names = set(skeleton.names)
    for jm in BUILTIN_MAPS:
        if set(jm.joints.values()) <= names and set(jm.detect) <= names:
            return jm
    raise InputError(f"{path or 'BVH'}: skeleton not recognised as a CMU cgspeed release "
                     f"(joints: {', '.join(skeleton.names[:8])}, ...); pass a joint-map YAML "
                     "(see configs/joint_maps/)")


def retarget(bvh: BVH, joint_map: JointMap | None = None, rest_joints: np.ndarray | None = None,
             scale_root: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """SMPL pose (N, 72) and pelvis positions (N, 3, metres, Y up) of a BVH, and its fps.

    `rest_joints` (24, 3) are the target body's T-pose joints: aligned bones then
    reproduce the BVH's bone directions exactly on that body. Without them the ideal
    T-pose directions (legs −Y, arms ±X) are used. `scale_root` (needs rest_joints)
    scales the root path by the ratio of the two skeletons' leg lengths (hip to ankle),
    (pelvis height over the ankles with straight legs), so a shorter-legged body takes
    shorter steps and its feet stay where the actor's were. `skip_frames` frames are
    dropped.
    """
    jm = joint_map or detect_joint_map(bvh.skeleton, bvh.path)
    sk = bvh.skeleton
    missing = [b for b in jm.joints.values() if b not in sk.names]
    if missing:
        raise InputError(f"{bvh.path or 'BVH'}: joint map '{jm.name}' names BVH joint(s) {missing} "
                         "that the file does not have")
    if bvh.num_frames <= jm.skip_frames:
        raise InputError(f"{bvh.path or 'BVH'}: {bvh.num_frames} frame(s), but the joint map skips "
                         f"the first {jm.skip_frames}")
    G, P = forward_kinematics(bvh)
    G, P = G[jm.skip_frames:], P[jm.skip_frames:]
    rest = rest_positions(sk)
    if jm.up == "z":
        C = Z_UP_TO_Y_UP
        G = C @ G @ C.T
        P = P @ C.T
        rest = rest @ C.T
    bone = {name: sk.index(b) for name, b in jm.joints.items()}
    A = _alignments(jm, G, rest, bone, rest_joints)
    N = G.shape[0]
    Q = np.empty((N, 24, 3, 3))
    for j, smpl_name in enumerate(SMPL_JOINT_NAMES):
        if smpl_name in bone:
            Q[:, j] = G[:, bone[smpl_name]] @ A[j].T
        else:
            Q[:, j] = Q[:, SMPL_PARENTS[j]] if j > 0 else np.eye(3)
    R = np.empty_like(Q)
    R[:, 0] = Q[:, 0]
    for j in range(1, 24):
        R[:, j] = np.swapaxes(Q[:, SMPL_PARENTS[j]], -1, -2) @ Q[:, j]
    pose = matrix_to_axis_angle(R).reshape(N, 72)
    pelvis = P[:, bone["pelvis"]] * jm.units
    if scale_root:
        if rest_joints is None:
            raise InputError("retarget: scale_root needs the target body's rest joints")
        legs = [("pelvis", s + "_hip", s + "_knee", s + "_ankle") for s in ("left", "right")]
        if not all(n in bone for leg in legs for n in leg):
            raise InputError(f"joint map '{jm.name}': scaling the root needs both legs mapped (hips, knees, ankles)")
        target = np.mean([_leg_height(np.asarray(rest_joints, float), [SMPL_JOINT_NAMES.index(n) for n in leg])
                          for leg in legs])
        source = np.mean([_leg_height(rest, [bone[n] for n in leg]) for leg in legs]) * jm.units
        pelvis = pelvis * (target / source)
    return pose, pelvis, bvh.fps


def _leg_height(points: np.ndarray, chain: list[int]) -> float:
    """Pelvis height over the ankle with the leg straight down: hip drop, thigh, shin."""
    pelvis, hip, knee, ankle = (points[i] for i in chain)
    return float(abs(pelvis[1] - hip[1]) + np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))


# SMPL's hinge axes: flexion is a positive rotation about these (T-pose frame).
_HINGE_AXES = {"left_knee": (1, 0, 0), "right_knee": (1, 0, 0), "left_elbow": (0, -1, 0), "right_elbow": (0, 1, 0)}
_MIN_HINGE_DEG = 5.0  # a hinge bent less than this on average gives no reliable axis


def _alignments(jm: JointMap, G: np.ndarray, rest: np.ndarray, bone: dict[str, int],
                rest_joints: np.ndarray | None) -> dict[int, np.ndarray]:
    """Per SMPL joint, the rotation A taking the BVH bone's rest frame onto the target's.

    Aligned bones turn their rest direction onto the target's; for a bone above a hinge
    in `hinges`, and the hinge's own bone, the hinge axis measured from the data (the
    dominant axis of its local rotations) is turned onto SMPL's too, so the knee or
    elbow bends about its own axis instead of sideways. Other mapped bones inherit the
    alignment of their nearest mapped ancestor, which keeps their local rotations
    anatomical (conjugated, not offset).
    """
    axes = {h: _hinge_axis(G, bone[SMPL_JOINT_NAMES[SMPL_PARENTS[SMPL_JOINT_NAMES.index(h)]]], bone[h])
            for h in jm.hinges}
    A: dict[int, np.ndarray] = {}
    for j, smpl_name in enumerate(SMPL_JOINT_NAMES):
        parent = SMPL_PARENTS[j]
        if smpl_name not in jm.align:
            A[j] = A[parent] if j > 0 else np.eye(3)
            continue
        child = _smpl_children(j)[0]
        d = rest[bone[SMPL_JOINT_NAMES[child]]] - rest[bone[smpl_name]]
        if rest_joints is not None:
            s = np.asarray(rest_joints, float)[child] - np.asarray(rest_joints, float)[j]
        elif smpl_name in _CANONICAL_DIRECTIONS:
            s = np.array(_CANONICAL_DIRECTIONS[smpl_name], float)
        else:
            raise InputError(f"joint map '{jm.name}': aligning '{smpl_name}' needs the target "
                             "body's rest joints")
        hinge = next((h for h in (SMPL_JOINT_NAMES[child], smpl_name) if axes.get(h) is not None), None)
        if hinge is None:
            A[j] = minimal_rotation(d, s)
        else:
            A[j] = frame_from(s, np.array(_HINGE_AXES[hinge], float)) @ frame_from(d, axes[hinge]).T
    return A


def _hinge_axis(G: np.ndarray, parent_bone: int, hinge_bone: int) -> np.ndarray | None:
    """The dominant rotation axis of a hinge's local rotations (sign: the usual bend positive)."""
    local = np.swapaxes(G[:, parent_bone], -1, -2) @ G[:, hinge_bone]
    r = matrix_to_axis_angle(local)
    if np.degrees(np.sqrt(np.mean(np.sum(r * r, axis=1)))) < _MIN_HINGE_DEG:
        return None
    _, vecs = np.linalg.eigh(r.T @ r)
    h = vecs[:, -1]
    return h if np.sum(r @ h) >= 0 else -h
