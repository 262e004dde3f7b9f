"""A real clip's gait laid onto a sketched pelvis route (omni/path_warp.py): the route is met,
the pace follows the route, the body turns with it, and frame 0 stays where the model starts."""
from __future__ import annotations

import numpy as np
import pytest

from omni.motion import skeleton as sk
from omni.motion.representation import facing_yaw
from omni.path_warp import (MIN_PATH_M, RATE_LIMITS, TURN_IN_FRAMES, sample_frames, pelvis_path, speed_mismatch,
                            warp_onto_path)


def walking_clip(frames: int = 120, speed: float = 1.0, period: int = 20) -> np.ndarray:
    """A stiff figure facing +z that travels +z at ``speed`` m/s on alternating feet: each foot
    stands still for ``period`` frames, then swings to its next landing over ``period`` frames
    while the other stands: ``(frames, 22, 3)``."""
    from omni.motion.representation import TARGET_OFFSETS, forward_kinematics_np

    rest = forward_kinematics_np(np.tile([1.0, 0.0, 0.0, 0.0], (1, sk.NUM_JOINTS, 1)),
                                 np.array([[0.0, 0.93, 0.0]]), TARGET_OFFSETS)[0]
    t = np.arange(frames, dtype=np.float64)
    clip = np.repeat(rest[None], frames, 0)
    clip[:, :, 2] += (speed / sk.FPS * t)[:, None]
    for foot, phase in ((sk.JOINT_INDEX["left_foot"], 0), (sk.JOINT_INDEX["right_foot"], period)):
        tau = t + phase
        cycle, within = np.floor(tau / (2 * period)) * 2 * period, np.mod(tau, 2 * period)
        travelled = cycle + 2 * np.clip(within - period, 0, period) - phase     # stance, then a swing
        clip[:, foot, 2] = rest[foot, 2] + speed / sk.FPS * travelled
    return clip


def planted_share(joints: np.ndarray, below: float = 0.02) -> float:
    """Share of frames where some foot moves slower than ``below`` m/s horizontally."""
    feet = joints[:, [sk.JOINT_INDEX["left_foot"], sk.JOINT_INDEX["right_foot"]]][..., [0, 2]]
    speed = np.linalg.norm(np.diff(feet, axis=0), axis=-1) * sk.FPS
    return float((speed.min(-1) < below).mean())


def straight(frames: int, speed: float, direction=(0.0, 1.0)) -> np.ndarray:
    d = np.asarray(direction, dtype=np.float64)
    return (speed / sk.FPS * np.arange(frames))[:, None] * d / np.linalg.norm(d)


def test_pelvis_path_is_the_pinned_route_from_the_origin():
    target = np.zeros((60, 22, 3))
    mask = np.zeros((60, 22, 3), bool)
    assert pelvis_path(target, mask, 60) is None                        # nothing pinned
    mask[40, 0, [0, 2]], target[40, 0] = True, [0.0, 0.9, 2.0]
    path = pelvis_path(target, mask, 60)
    assert path.shape == (41, 2)
    assert np.allclose(path[0], 0) and np.allclose(path[40], [0.0, 2.0]) and np.allclose(path[20], [0.0, 1.0])
    only_height = np.zeros_like(mask)
    only_height[40, 0, 1] = True                                         # a height is not a route
    assert pelvis_path(target, only_height, 60) is None
    short = target.copy()
    short[40, 0] = [0.0, 0.9, MIN_PATH_M / 2]                            # a lean, not a walk
    assert pelvis_path(short, mask, 60) is None
    assert pelvis_path(target, mask, 30) is None                         # the key lies past the length


def test_warp_plays_the_clip_at_the_routes_pace():
    clip = walking_clip(160, speed=1.0)
    path = straight(81, speed=0.5)                                       # half the clip's pace, same way
    out = warp_onto_path(clip, 0, path, 100)
    assert out.shape == (100, 22, 3)
    assert np.allclose(out[:81, 0, [0, 2]], path, atol=1e-9)             # the pelvis is on the route
    # a foot stands on the floor at every frame, as in the clip, while the pelvis walks the route
    # (a body dragged along the route would glide: no foot ever still)
    assert planted_share(clip) > 0.9 and planted_share(out[10:70]) > 0.85
    glide = np.repeat(clip[:1], 81, 0) + np.pad(path, ((0, 0), (0, 1)))[:, None, [0, 2, 1]]
    assert planted_share(glide) == 0.0
    # past the route's end the clip goes on at its own pace
    assert np.diff(out[80:, 0, 2]).mean() == pytest.approx(1.0 / sk.FPS, rel=0.05)


def test_warp_keeps_its_rate_within_limits():
    clip = walking_clip(200, speed=1.0)
    out = warp_onto_path(clip, 0, straight(61, speed=4.0), 61)           # asks for 4x the clip's pace
    # the pelvis is on the route, but the clip is never played faster than the limit: the body
    # pose relative to the pelvis at frame 60 is the clip's at frame 60 * RATE_LIMITS[1]
    rel_out = out[60] - out[60, 0]
    rel_clip = sample_frames(clip, np.array([60 * RATE_LIMITS[1]]))[0]
    assert np.allclose(rel_out, rel_clip - rel_clip[0], atol=1e-6)


def test_warp_turns_the_body_onto_the_route_and_starts_facing_plus_z():
    clip = walking_clip(200, speed=1.0)
    path = straight(121, speed=1.0, direction=(1.0, 0.0))                # the route goes +x
    out = warp_onto_path(clip, 0, path, 121)
    yaw = np.degrees(facing_yaw(out))
    assert abs(yaw[0]) < 1.0                                             # frame 0 faces +z, as the model starts
    assert np.allclose(out[0, 0, [0, 2]], 0.0)
    assert np.abs(yaw[TURN_IN_FRAMES + 15:] - 90.0).max() < 3.0           # then walks facing its route
    body = [j for j in range(1, sk.NUM_JOINTS) if j not in (sk.JOINT_INDEX["left_foot"], sk.JOINT_INDEX["right_foot"])]
    bones = np.linalg.norm(out[:, body] - out[:, [sk.PARENTS[j] for j in body]], axis=-1)
    assert np.abs(bones - bones[:1]).max() < 1e-6                        # a rigid turn: no bone stretches


def test_speed_mismatch_prefers_a_walk_at_the_routes_pace():
    path = straight(81, speed=1.0)
    same, _ = speed_mismatch(walking_clip(120, 1.0)[:, 0, [0, 2]], path)
    fast, _ = speed_mismatch(walking_clip(200, 2.0)[:, 0, [0, 2]], path)   # slowed down 2x: slow motion
    still = np.zeros((120, 2))
    assert same < 0.01 < fast < 0.5
    assert speed_mismatch(still, path)[0] > 1.0
    assert speed_mismatch(walking_clip(30, 1.0)[:, 0, [0, 2]], path)[0] == np.inf   # too short to walk it


def test_a_route_that_mostly_stands_is_not_walked():
    """Walk up to a chair in 2 s, then sit still for 6 s: a place to be, not a way to walk."""
    target = np.zeros((160, 22, 3))
    mask = np.zeros((160, 22, 3), bool)
    for f in range(40, 160, 5):
        mask[f, 0, [0, 2]], target[f, 0] = True, [0.0, 0.5, 1.5]
    assert pelvis_path(target, mask, 160) is None
    assert pelvis_path(target, mask, 60) is not None          # the approach alone is a route



def test_a_one_off_action_that_ends_at_rest_is_held_not_looped():
    """omni.retrieval.extend: a bow (down and up again, then still) brought to 3x its length plays
    once and holds its last pose (looped, it bowed three times); a gait that ends at rest still
    loops, and a clip that ends moving loops."""
    from omni.retrieval import REST_FRAMES, ends_at_rest, extend

    bow = walking_clip(45, 0.0)
    head = sk.JOINT_INDEX["head"]
    dip = np.clip(np.sin(np.arange(45) * np.pi / 30), 0, None)          # down and up over 30 frames, then still
    bow[:, head, 2] += 0.3 * dip
    bow[:, head, 1] -= 0.2 * dip
    assert ends_at_rest(bow)
    out, how = extend(bow, 135, np.random.default_rng(0))
    assert how == "held 45 -> 135 frames (its last pose from frame 44)" and out.shape == (135, sk.NUM_JOINTS, 3)
    assert np.array_equal(out[:45], bow) and np.allclose(out[45:], bow[-1])
    drops = np.flatnonzero(np.diff((out[:, head, 1] < bow[0, head, 1] - 0.1).astype(int)) == 1)
    assert len(drops) == 1                                              # one bow
    moving = bow.copy()
    moving[-REST_FRAMES - 1:, :, 2] += np.linspace(0, 0.2, REST_FRAMES + 1)[:, None]   # still moving at its end
    assert not ends_at_rest(moving) and extend(moving, 135)[1].startswith("looped")
    run = walking_clip(70, 2.5, period=8)
    stopped = np.concatenate([run, np.repeat(run[-1:], REST_FRAMES + 1, 0)])     # a run that stops
    assert ends_at_rest(stopped) and extend(stopped, 197)[1].startswith("looped")

def test_a_short_clip_loops_at_its_own_pace():
    """omni.retrieval.extend: a 70-frame run (2.5 m/s) brought to 197 frames loops at its pace
    (stretched, it would play at 0.9 m/s) with no jump at the seams and its feet still planted
    as often, from a random point of the loop when given a generator (a clip that stays in
    place from its start); a clip at most MAX_STRETCH shorter is time-stretched."""
    from omni.retrieval import MAX_STRETCH, extend

    run = walking_clip(70, 2.5, period=8)
    out, how = extend(run, 197)
    assert how.startswith("looped 70 -> 197 frames") and out.shape == (197, sk.NUM_JOINTS, 3)
    speed = np.linalg.norm(np.diff(out[:, 0, [0, 2]], axis=0), axis=-1) * sk.FPS
    assert speed.mean() == pytest.approx(2.5, rel=0.05) and speed.min() > 2.0
    travel = np.linalg.norm(np.diff(out, axis=0), axis=-1).max()
    assert travel <= np.linalg.norm(np.diff(run, axis=0), axis=-1).max() + 0.01
    assert planted_share(out) == pytest.approx(planted_share(run), abs=0.1)
    # a random point of the loop to start from: another phase, the same pace
    other, how = extend(run, 197, np.random.default_rng(3))
    skip = int(how.rsplit("from frame ", 1)[1].rstrip(")"))
    assert skip > 0 and np.allclose(other[0, 1:] - other[0, :1], out[skip, 1:] - out[skip, :1], atol=1e-6)
    assert np.linalg.norm(np.diff(other[:, 0, [0, 2]], axis=0), axis=-1).mean() * sk.FPS == pytest.approx(2.5, rel=0.05)
    # a clip that stays in place and moves to its end (swaying, dancing) starts where its action starts
    sway = walking_clip(40, 0.0)
    sway[..., 0] += 0.05 * np.sin(np.arange(40) * 2 * np.pi * 1.5 / sk.FPS)[:, None]   # 1.5 Hz, to the last frame
    assert extend(sway, 197, np.random.default_rng(3))[1].endswith("from frame 0)")
    near, how = extend(walking_clip(160), int(160 * MAX_STRETCH))
    assert how.startswith("stretched") and len(near) == int(160 * MAX_STRETCH)
