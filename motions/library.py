"""The built-in motion library: procedural daily motions and the shipped CMU clips.

    from motions.library import list_kinds, make_clip
    clip = make_clip("walking", seconds=6, fps=30, seed=3, speed=1.2, turning=20)

Style keywords (all optional):
- speed: tempo factor (> 0; 1 = a natural pace, e.g. walking ≈ 1.3 m/s);
- amplitude: size of the motion (≥ 0; 1 = typical; bow depth, squat depth, wave size, ...);
- handedness: 'right' or 'left' (left mirrors the whole motion); default drawn from the seed;
- turning: degrees per second of heading change, for walking, jogging, running and
  turning_around (whose default is about 110°/s);
- heading: initial facing, degrees about +Y (0 faces +Z);
- body: the body the clip is made for ('free', a model path or a BodyModel); the feet
  are solved on its skeleton, so play the clip on the same body; betas: its shape.
CMU kinds (`cmu:<name>`) take speed, handedness and heading; they are the recording
(retargeted, resampled), a seeded window of it when the recording is longer than asked,
and the whole recording — shorter than asked — when it is not.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.errors import InputError
from motions.clips import MotionClip, load_clip
from motions.kinds import GENERATORS, LOCOMOTION
from motions.posing import Ctx
from motions.rig import Rig

CMU_DIR = Path(__file__).resolve().parent / "assets" / "cmu"
ALIASES = {
    "swimming_arm_strokes": "swimming", "swim": "swimming", "phone": "phoning", "bow": "bowing",
    "wave": "waving", "jump": "jumping", "squat": "squatting", "stretch": "stretching", "kick": "kicking",
    "clap": "clapping", "turn_around": "turning_around", "look_around": "looking_around",
    "sitting_down_standing_up": "sit_stand", "sitting_down": "sit_stand", "standing_up": "sit_stand",
    "sitting": "sit_stand", "pick_up": "picking_up", "dance": "dancing", "cross_arms": "crossing_arms",
    "drink": "drinking", "walk": "walking", "run": "running", "jog": "jogging",
}
STYLE_KEYS = ("speed", "amplitude", "handedness", "turning", "heading", "body", "betas")
CMU_STYLE_KEYS = ("speed", "handedness", "heading", "body", "betas")


def _cmu_files() -> dict[str, Path]:
    return {"cmu:" + p.stem.removeprefix("cmu_"): p for p in sorted(CMU_DIR.glob("*.bvh"))}


def list_kinds() -> list[str]:
    """Procedural kinds, then the CMU clips as `cmu:<name>`."""
    return list(GENERATORS) + list(_cmu_files())


def canonical_kind(kind: str) -> str:
    key = str(kind).strip()
    if key.lower().startswith("cmu:"):
        if key not in _cmu_files():
            raise InputError(f"kind {kind!r}: no such CMU clip; expected one of {list(_cmu_files())}")
        return key
    key = key.lower().replace(" ", "_").replace("-", "_").replace("/", "_")
    key = ALIASES.get(key, key)
    if key not in GENERATORS:
        raise InputError(f"kind {kind!r}: unknown motion kind; expected one of {list_kinds()}")
    return key


def named_clip(name: str, body, seconds: float = 4.0, fps: float | None = None, seed: int = 0,
               **style) -> MotionClip:
    """The clip `name` stands for: a clip file (resampled to `fps` if given), else a library
    kind generated on `body`, `seconds` long at `fps` (default 30), from `seed` and the style."""
    path = Path(name)
    if path.is_file():
        return load_clip(path, fps=fps, body=body)
    try:
        canonical_kind(name)
    except InputError:
        raise InputError(f"{name}: neither a clip file nor a library kind; "
                         f"kinds: {', '.join(list_kinds())}") from None
    return make_clip(name, seconds=seconds, fps=fps or 30.0, seed=seed, body=body, **style)


def make_clip(kind: str, seconds: float = 4.0, fps: float = 30.0, seed: int = 0, **style) -> MotionClip:
    """A clip of `kind`, `seconds` long at `fps`, fully determined by `seed` and the style."""
    kind = canonical_kind(kind)
    cmu = kind.startswith("cmu:")
    allowed = CMU_STYLE_KEYS if cmu else STYLE_KEYS
    unknown = sorted(set(style) - set(allowed))
    if unknown:
        raise InputError(f"style {unknown} not supported by kind {kind!r}; expected keys {list(allowed)}")
    seconds, fps = float(seconds), float(fps)
    if not (np.isfinite(seconds) and seconds > 0):
        raise InputError(f"seconds: expected a positive number, got {seconds}")
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps: expected a positive number, got {fps}")
    speed = _number(style, "speed", 1.0, lo=0.05, hi=5.0)
    heading = _number(style, "heading", 0.0)
    hand_seq, motion_seq = np.random.SeedSequence(int(seed)).spawn(2)
    handedness = style.get("handedness")
    if handedness is None:
        handedness = "left" if np.random.default_rng(hand_seq).uniform() < 0.12 else "right"
    if handedness not in ("left", "right"):
        raise InputError(f"handedness: expected 'left' or 'right', got {handedness!r}")
    body = _body(style.get("body", "free"))
    betas = style.get("betas")
    rng = np.random.default_rng(motion_seq)
    if cmu:
        clip, j0 = _cmu_clip(kind, seconds, fps, speed, rng, body, betas)
    else:
        turning = _number(style, "turning", 0.0, lo=-720.0, hi=720.0)
        if turning and kind not in LOCOMOTION:
            raise InputError(f"turning: only {list(LOCOMOTION)} turn; kind {kind!r} stays in place")
        amplitude = _number(style, "amplitude", 1.0, lo=0.0, hi=3.0)
        rig = Rig(body, betas)
        T = max(2, int(round(seconds * fps)))
        # A left-handed clip is the mirror image, so its turns are generated the other way round.
        ctx = Ctx(t=np.arange(T) / fps, seconds=seconds, fps=fps, rng=rng, rig=rig, speed=speed,
                  amplitude=amplitude, turning=-turning if handedness == "left" else turning)
        clip = GENERATORS[kind](ctx)
        j0 = rig.J[0]
    if handedness == "left":
        clip = clip.mirrored(pelvis_rest=j0)
    if heading:
        clip = clip.turned(heading, pelvis_rest=j0)
    # A recording played on another body drifts up and down with the pose; procedural
    # clips are placed on this body already and need one shift at most.
    clip = clip.ground(body, "contact" if cmu else "clip")
    desc = ", ".join(f"{k}={v}" for k, v in sorted(style.items()) if k not in ("body", "betas"))
    return clip.replace(kind=kind, source=f"motions.library seed={seed}" + (f" {desc}" if desc else ""))


def _cmu_clip(kind, seconds, fps, speed, rng, body, betas):
    from motions.bvh import read_bvh, retarget
    rest = body.rest_joints(betas)
    bvh = read_bvh(_cmu_files()[kind])
    pose, pelvis, src_fps = retarget(bvh, rest_joints=rest, scale_root=True)
    # Playing at `speed` is the same samples at a faster clock.
    clip = MotionClip(pose, pelvis - rest[0], src_fps * speed, kind=kind, source=bvh.path,
                      betas=None if betas is None else np.asarray(betas, float))
    need = int(round(seconds * clip.fps))
    if clip.num_frames > need:
        start = int(rng.integers(0, clip.num_frames - need + 1))
        clip = clip.segment(start, start + need)
    return clip.resample(fps), rest[0]


def _number(style: dict, key: str, default: float, lo: float | None = None, hi: float | None = None) -> float:
    value = style.get(key, default)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{key}: expected a number, got {value!r}") from None
    if not np.isfinite(value) or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise InputError(f"{key}: {value} is out of range [{lo}, {hi}]")
    return value


def _body(body):
    if hasattr(body, "forward"):
        return body
    from motions.body import load_body_model
    return load_body_model(body)
