"""MP4 / GIF of a motion, rendered on the server without a browser or a GPU.

Each frame is drawn with Pillow (2x supersampled, then downscaled for smooth lines): a floor grid
at y = 0, the skeleton's shadow, the trail of the controlled joints (the pelvis without control)
up to the current frame, the control targets (a ring; a filled dot around its keyframe) and the
stick skeleton coloured by body side (a target's ring is drawn over it while it applies). One
fixed perspective camera frames the whole take: from the front-right of the start pose, or across
the travel for a take that walks more than a metre. Timings: ``benchmarks/bench_exports.py``.

MP4: H.264 (yuv420p, playable in browsers and phones) through the ffmpeg binary that the
``imageio-ffmpeg`` wheel ships, 768 x 432 (16:9, so a walk has room to travel); T frames at ``fps``
last ``T / fps`` seconds. GIF: three quarters of that size, Pillow, one shared palette,
``1000 / fps`` ms per frame, looping. ``write_videos`` renders once for both; every file is
written atomically, and ``should_stop`` abandons a render between two frames (the studio renders
outside its compute slot and still cancels at once: ``ui.runner.export_result``).
"""
from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from omni.export.body_mesh import side_of
from omni.export.glb import atomic_path, validate_motion_inputs
from omni.motion.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS

_SS = 2                       # supersampling factor: lines are drawn at 2x and box-filtered down
_FOV_DEG = 40.0
_AZIMUTH_DEG = 35.0           # camera to the front-right of the start pose (HumanML3D faces +z)
_ELEVATION_DEG = 22.0
_GRID_STEP_M = 0.5
_PULSE_FRAMES = 4             # a target is drawn filled this many frames around its keyframe (as the GLB)
_TRACK_SPAN_M = 4.0           # a take whose pelvis ranges farther is followed by the camera ...
_TRACK_VIEW_M = 1.5           # ... which frames the body with this much floor around its pelvis
_TRACK_SMOOTH_FRAMES = 20.0   # ... and glides after the pelvis smoothed over this many frames (σ)
_COLORS = {                   # RGB, the studio's dark theme and the GLB's materials
    "background": (15, 23, 41), "grid": (58, 68, 88), "shadow": (9, 14, 26),
    "center": (242, 196, 77), "left": (66, 140, 242), "right": (237, 84, 84), "target": (51, 217, 115),
    "text": (226, 232, 240),
}
# Trails, one colour per controlled joint, apart from the body's three colours and the targets' green.
TRAIL_COLORS = [(34, 211, 238), (244, 114, 182), (251, 146, 60), (190, 242, 100), (167, 139, 250), (241, 245, 249)]


class RenderCancelled(RuntimeError):
    """``write_videos(should_stop=...)`` asked to stop: nothing was written."""


@dataclass(frozen=True)
class _Camera:
    """A pinhole camera: ``project`` maps world points (..., 3) to pixels (..., 2) and depth (...)."""
    eye: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    focal: float
    centre: tuple[float, float]

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = pts - self.eye
        depth = np.maximum(d @ self.forward, 1e-3)   # the fit keeps everything in front; never divide by 0
        u = self.centre[0] + self.focal * (d @ self.right) / depth
        v = self.centre[1] - self.focal * (d @ self.up) / depth
        return np.stack([u, v], -1), depth


def _camera_azimuth(pelvis: np.ndarray) -> float:
    """Camera azimuth (radians about +y, 0 = on +z) for a pelvis path (T, 3).

    The front-right view of the start pose, unless the take travels (> 1 m): then a view across
    the travel, on the side nearer the front-right, so the path spans the picture's width
    instead of running into its depth (where the figure would shrink with distance).
    """
    default = np.deg2rad(_AZIMUTH_DEG)
    travel = pelvis[-1, [0, 2]] - pelvis[0, [0, 2]]
    if np.linalg.norm(travel) < 1.0:
        return float(default)
    across = np.array([-travel[1], travel[0]])                       # (x, z) perpendicular to the travel
    if across @ [np.sin(default), np.cos(default)] < 0:
        across = -across
    return float(np.arctan2(across[0], across[1]))


def _fit_camera(points: np.ndarray, width: int, height: int, azimuth: float) -> _Camera:
    """The nearest camera at ``azimuth``, slightly above, that sees every point (N, 3)."""
    lo, hi = points.min(0), points.max(0)
    centre = (lo + hi) / 2
    az, el = azimuth, np.deg2rad(_ELEVATION_DEG)
    back = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    forward = -back
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_v = np.tan(np.deg2rad(_FOV_DEG) / 2)
    tan_h = tan_v * width / height
    rel = points - centre
    # A point at (x, y, z) in camera axes around the centre is in view from distance d when
    # |x| <= tan_h * (d + z) * margin (same for y): the smallest d that satisfies every point.
    margin = 0.9
    need = np.maximum(np.abs(rel @ right) / (tan_h * margin), np.abs(rel @ up) / (tan_v * margin)) - rel @ forward
    dist = max(float(need.max()), 1.5)
    focal = (height / 2) / tan_v
    return _Camera(centre - forward * dist, right, up, forward, float(focal), (width / 2, height / 2))


def _cameras(joints: np.ndarray, key_pos: np.ndarray, width: int, height: int) -> list[_Camera]:
    """One camera for the whole take ``joints (T, 22, 3)`` (and its targets ``(K, 3)``), or
    one per frame following the pelvis when the take ranges farther than ``_TRACK_SPAN_M``: a
    fixed camera had to back off so far for a 24 m run that the figure shrank to a few pixels.
    The follower keeps the fixed camera's view direction (across the travel), sized for the
    body within ``_TRACK_VIEW_M`` of its pelvis, and glides after the pelvis smoothed over
    about a second."""
    pelvis = joints[:, 0]
    azimuth = _camera_azimuth(pelvis)
    if np.ptp(pelvis[:, [0, 2]], axis=0).max() <= _TRACK_SPAN_M:
        body = np.concatenate([joints.reshape(-1, 3), key_pos])
        ground = body.copy()
        ground[:, 1] = 0.0
        return [_fit_camera(np.concatenate([body, ground]), width, height, azimuth)]
    from omni.path_warp import smooth_track

    follow = smooth_track(pelvis, _TRACK_SMOOTH_FRAMES)     # ends padded by point reflection: no lag
    follow[:, 1] = 0.0
    rel = (joints - follow[:, None]).reshape(-1, 3)
    box = np.array([[x, 0.0, z] for x in (-_TRACK_VIEW_M, _TRACK_VIEW_M) for z in (-_TRACK_VIEW_M, _TRACK_VIEW_M)])
    ground = rel.copy()
    ground[:, 1] = 0.0
    cam = _fit_camera(np.concatenate([rel, ground, box]), width, height, azimuth)
    return [_Camera(cam.eye + f, cam.right, cam.up, cam.forward, cam.focal, cam.centre) for f in follow]


def _font(size: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):   # a Pillow without FreeType: the small bitmap font
        return ImageFont.load_default()


def _check_size(width: int, height: int) -> None:
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 64 <= v <= 1920 or v % 16:
            raise ValueError(f"{name} must be a whole number of pixels in 64..1920 divisible by 16 "
                             f"(H.264 macroblocks), got {v!r}")


def render_frames(joints: np.ndarray, target: np.ndarray | None = None, target_mask: np.ndarray | None = None,
                  fps: float = 20, width: int = 768, height: int = 432, title: str | None = None
                  ) -> Iterator[np.ndarray]:
    """Yield the video's frames, one per motion frame: (height, width, 3) uint8 RGB.

    joints (T, 22, 3) metres, y up; target (T, 22, 3) metres and target_mask (T, 22, 3) bool as
    for the GLB (free axes of a keyframe take the generated joint's value). ``title``: a caption
    (the prompt), drawn on every frame. ValueError naming the field for bad input.
    """
    joints, target, target_mask = validate_motion_inputs(joints, target, target_mask, fps)
    _check_size(width, height)
    if title is not None and not isinstance(title, str):
        raise ValueError(f"title must be text, got {type(title).__name__}")
    T = joints.shape[0]
    W, H = width * _SS, height * _SS
    keys = np.argwhere(target_mask.any(-1)) if target_mask is not None else np.zeros((0, 2), int)  # (K, 2)
    key_pos = np.array([np.where(target_mask[f, j], target[f, j], joints[f, j]) for f, j in keys]).reshape(-1, 3)
    trail_joints = sorted(set(keys[:, 1].tolist())) or [0]

    # The floor: a grid over the take's footprint (and the targets') plus a margin, snapped to the step.
    foot = np.concatenate([joints[..., [0, 2]].reshape(-1, 2), key_pos[:, [0, 2]]])
    lo = np.floor((foot.min(0) - 0.75) / _GRID_STEP_M) * _GRID_STEP_M
    hi = np.ceil((foot.max(0) + 0.75) / _GRID_STEP_M) * _GRID_STEP_M
    # The camera frames the body and the targets (the grid may run off the picture), and the
    # floor under the body, so the figure is as large as a fixed camera allows (or follows it).
    cams = _cameras(joints.astype(np.float64), key_pos, W, H)
    camera_at = (lambda t: cams[0]) if len(cams) == 1 else (lambda t: cams[t])

    def backdrop(cam: _Camera) -> tuple[Image.Image, np.ndarray, np.ndarray]:
        """Background, grid and target rings seen by ``cam``; the targets' pixels and radii."""
        img = Image.new("RGB", (W, H), _COLORS["background"])
        draw = ImageDraw.Draw(img)
        for x in np.arange(lo[0], hi[0] + 1e-6, _GRID_STEP_M):
            (a, b), _ = cam.project(np.array([[x, 0.0, lo[1]], [x, 0.0, hi[1]]]))
            draw.line([tuple(a), tuple(b)], fill=_COLORS["grid"], width=_SS)
        for z in np.arange(lo[1], hi[1] + 1e-6, _GRID_STEP_M):
            (a, b), _ = cam.project(np.array([[lo[0], 0.0, z], [hi[0], 0.0, z]]))
            draw.line([tuple(a), tuple(b)], fill=_COLORS["grid"], width=_SS)
        k_px, k_depth = cam.project(key_pos) if len(key_pos) else (np.zeros((0, 2)), np.zeros(0))
        k_r = cam.focal * 0.055 / np.maximum(k_depth, 1e-3)        # the GLB's 5.5 cm marker, in pixels
        for (u, v), r in zip(k_px, k_r):
            draw.ellipse([u - r, v - r, u + r, v + r], outline=_COLORS["target"], width=2 * _SS)
        return img, k_px, k_r

    # Everything static is drawn once (with a camera that follows the body, once per frame).
    fixed = backdrop(cams[0]) if len(cams) == 1 else None
    world = joints.astype(np.float64)
    shadow = world.copy()
    shadow[..., 1] = 0.0
    bones = [(PARENTS[c], c) for c in range(1, NUM_JOINTS)]
    bone_color = [_COLORS[side_of(JOINT_NAMES[c])] for _, c in bones]
    joint_color = [_COLORS[side_of(n)] for n in JOINT_NAMES]
    seen = [camera_at(t).project(world[t]) for t in range(T)]        # per frame: (22, 2) pixels, (22,) depth
    px_all = np.stack([p for p, _ in seen])                           # (T, 22, 2)
    bone_width = max(1, int(round(cams[0].focal * 0.03 / float(np.median([d for _, d in seen])))))   # ~3 cm thick
    font = _font(16 * _SS)

    for t in range(T):
        cam = camera_at(t)
        base, key_px, key_r = fixed or backdrop(cam)
        img = base.copy()
        draw = ImageDraw.Draw(img)
        px, depth = seen[t]
        shadow_px = cam.project(shadow[t])[0]
        for p, c in bones:
            draw.line([tuple(shadow_px[p]), tuple(shadow_px[c])], fill=_COLORS["shadow"], width=bone_width)
        for i, j in enumerate(trail_joints):
            if t > 0:
                # a following camera sees the path walked so far from where it is now
                trail = px_all[: t + 1, j] if fixed is not None else cam.project(world[: t + 1, j])[0]
                draw.line([tuple(q) for q in trail], fill=TRAIL_COLORS[i % len(TRAIL_COLORS)],
                          width=max(2 * _SS, bone_width * 2 // 3), joint="curve")
        for (u, v), r, (f, _) in zip(key_px, key_r, keys):
            if abs(t - f) <= _PULSE_FRAMES:
                draw.ellipse([u - r, v - r, u + r, v + r], fill=_COLORS["target"])
        # Far bones first, so the near side of the body is drawn over the far side.
        order = np.argsort([-(depth[p] + depth[c]) for p, c in bones])
        for k in order:
            p, c = bones[k]
            draw.line([tuple(px[p]), tuple(px[c])], fill=bone_color[k], width=bone_width)
        r = bone_width * 0.75
        for j in np.argsort(-depth):
            u, v = px[j]
            draw.ellipse([u - r, v - r, u + r, v + r], fill=joint_color[j])
        # A target's ring again on top while it applies: a met target sits on its joint and the
        # body would hide it otherwise.
        for (u, v), rk, (f, _) in zip(key_px, key_r, keys):
            if abs(t - f) <= _PULSE_FRAMES:
                draw.ellipse([u - rk, v - rk, u + rk, v + rk], outline=_COLORS["target"], width=2 * _SS)
        caption = f"{t / fps:5.2f} s"
        if title:
            caption = f"{title[:80]}   {caption}"
        draw.text((10 * _SS, 8 * _SS), caption, fill=_COLORS["text"], font=font)
        yield np.asarray(img.reduce(_SS))


def _encode_mp4(path: Path, frames: list[np.ndarray], fps: float) -> None:
    import imageio_ffmpeg

    height, width = frames[0].shape[:2]
    # The temporary name ends in .tmp, so the container is named explicitly; faststart puts the
    # index first so browsers start playing before the whole file arrived.
    writer = imageio_ffmpeg.write_frames(
        str(path), (width, height), fps=fps, codec="libx264", quality=None, ffmpeg_log_level="error",
        output_params=["-crf", "23", "-preset", "veryfast", "-movflags", "+faststart", "-f", "mp4"])
    writer.send(None)               # starts the ffmpeg process
    try:
        for frame in frames:
            writer.send(frame)
    finally:
        writer.close()


def _encode_gif(path: Path, frames: list[np.ndarray], fps: float) -> None:
    height, width = frames[0].shape[:2]
    small = (width * 3 // 4, height * 3 // 4)   # GIFs are for chat and slides: three quarters is plenty
    images = [Image.fromarray(f).resize(small, Image.Resampling.BOX) for f in frames]
    # One palette for the whole clip (from the middle frame, which has trails and the body): no
    # colour flicker between frames, and one quantisation instead of one per frame. The caption's
    # clock changes every frame, so Pillow never merges two frames into one.
    palette = images[len(images) // 2].quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    indexed = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    indexed[0].save(path, format="GIF", save_all=True, append_images=indexed[1:],
                    duration=1000.0 / fps, loop=0, optimize=False)


def write_videos(joints: np.ndarray, target: np.ndarray | None = None, target_mask: np.ndarray | None = None,
                 fps: float = 20, mp4: str | os.PathLike | None = None, gif: str | os.PathLike | None = None,
                 title: str | None = None, width: int = 768, height: int = 432,
                 should_stop: Callable[[], bool] | None = None) -> list[Path]:
    """Render the motion once (:func:`render_frames`) and write it as an MP4 and / or a GIF.

    mp4: H.264, ``width`` x ``height``, T frames lasting T / fps seconds. gif: three quarters of
    that size, one frame per motion frame, 1000 / fps ms each, looping. Each file is written
    atomically; returns the paths written (MP4 first). ``should_stop()`` is asked before every
    frame and before each file is encoded (each takes under a second even for 196 frames): True
    raises :class:`RenderCancelled` and leaves none of this call's files behind.
    """
    if mp4 is None and gif is None:
        raise ValueError("mp4 / gif: give at least one output path")

    def check() -> None:
        if should_stop is not None and should_stop():
            raise RenderCancelled("video rendering cancelled")

    frames = []
    for frame in render_frames(joints, target, target_mask, fps, width, height, title):
        check()
        frames.append(frame)
    written: list[Path] = []
    try:
        for out, encode in ((mp4, _encode_mp4), (gif, _encode_gif)):
            if out is not None:
                check()
                with atomic_path(out) as tmp:
                    encode(tmp, frames, fps)
                written.append(Path(out))
    except RenderCancelled:
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return written


def write_mp4(path: str | os.PathLike, joints: np.ndarray, target: np.ndarray | None = None,
              target_mask: np.ndarray | None = None, fps: float = 20, title: str | None = None) -> Path:
    """An H.264 MP4 of the motion (see :func:`write_videos`)."""
    return write_videos(joints, target, target_mask, fps, mp4=path, title=title)[0]


def write_gif(path: str | os.PathLike, joints: np.ndarray, target: np.ndarray | None = None,
              target_mask: np.ndarray | None = None, fps: float = 20, title: str | None = None) -> Path:
    """A looping GIF of the motion (see :func:`write_videos`)."""
    return write_videos(joints, target, target_mask, fps, gif=path, title=title)[0]
