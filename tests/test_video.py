"""MP4 / GIF renders (omni.export.video): frame count and duration decoded back with the ffmpeg binary
of imageio-ffmpeg, GIF frames and timing, what a frame shows, input validation, and the three ways out:
``python -m omni generate`` (and ``--no-video``), the studio's downloads and the ``/video`` API."""
from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from omni.export.video import TRAIL_COLORS, RenderCancelled, render_frames, write_gif, write_mp4, write_videos
from test_glb import _motion, _targets


def _probe_duration(path: Path) -> float:
    """The container's duration as ffmpeg reports it (``Duration: HH:MM:SS.ss``)."""
    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                         capture_output=True, text=True, timeout=30)
    h, m, s = re.search(r"Duration: (\d+):(\d+):([\d.]+)", out.stderr).groups()
    return int(h) * 3600 + int(m) * 60 + float(s)


def test_mp4_and_gif_have_one_frame_per_motion_frame(tmp_path: Path) -> None:
    T, fps = 120, 20                                              # a 6 s take
    joints = _motion(T)
    target, mask = _targets(T)
    mp4, gif = write_videos(joints, target, mask, fps=fps, mp4=tmp_path / "m.mp4", gif=tmp_path / "m.gif",
                            title="a person walks")
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(mp4))   # decodes every frame
    assert frames == T and seconds == pytest.approx(T / fps, abs=0.01)
    assert _probe_duration(mp4) == pytest.approx(T / fps, abs=0.06)
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    assert meta["size"] == (768, 432) and meta["fps"] == pytest.approx(fps)
    reader.close()
    with Image.open(gif) as im:
        assert im.n_frames == T and im.size == (576, 324)
        durations = []
        for i in range(im.n_frames):
            im.seek(i)
            durations.append(im.info["duration"])
        assert durations == [1000 / fps] * T and im.info.get("loop") == 0
    assert not list(tmp_path.glob("*.tmp"))                       # written atomically, nothing left over


def test_a_frame_shows_the_skeleton_targets_and_trail() -> None:
    T = 40
    joints = _motion(T)
    target, mask = _targets(T)
    frames = list(render_frames(joints, target, mask, width=320, height=240))
    assert len(frames) == T and frames[0].shape == (240, 320, 3) and frames[0].dtype == np.uint8

    def share(frame: np.ndarray, rgb: tuple[int, int, int]) -> float:
        return float((np.abs(frame.astype(int) - rgb).sum(-1) < 60).mean())

    left_blue, right_red, target_green, pelvis_trail = (66, 140, 242), (237, 84, 84), (51, 217, 115), TRAIL_COLORS[0]
    assert share(frames[10], left_blue) > 1e-3 and share(frames[10], right_red) > 1e-3
    # Targets are drawn (rings), and a target is a filled dot around its keyframe (head, frame 39).
    bare = list(render_frames(joints, width=320, height=240))
    assert share(bare[20], target_green) == 0 < share(frames[20], target_green)
    assert share(frames[37], target_green) > 1.5 * share(frames[20], target_green)
    # The pelvis's trail (first controlled joint) grows with time.
    assert share(frames[35], pelvis_trail) > max(2 * share(frames[5], pelvis_trail), 1e-3)
    assert not np.array_equal(frames[0], frames[1])


def test_the_camera_follows_a_long_run() -> None:
    """A 24 m run: the camera follows the pelvis, so the figure stays as large as in a short
    take (a fixed camera shrank it to a few pixels) and in the picture, start to end."""
    T = 196
    short = _motion(T)
    run = short.copy()
    run[..., 2] += np.linspace(0.0, 24.0, T)[:, None]                 # 2.5 m/s forward

    def body_rows(frame: np.ndarray) -> int:
        ys = np.flatnonzero((np.abs(frame.astype(int) - (66, 140, 242)).sum(-1) < 60).any(1))   # the left side
        return int(ys.max() - ys.min()) if len(ys) else 0

    still = list(render_frames(short, width=320, height=240))
    moving = list(render_frames(run, width=320, height=240))
    for t in (0, T // 2, T - 1):
        assert body_rows(moving[t]) > 0.6 * body_rows(still[t]) > 0, t


def test_bad_input_names_the_field(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="joints must have shape"):
        write_mp4(tmp_path / "a.mp4", np.zeros((10, 21, 3)))
    bad = _motion(5)
    bad[2, 3, 1] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        write_gif(tmp_path / "a.gif", bad)
    with pytest.raises(ValueError, match="fps"):
        write_mp4(tmp_path / "a.mp4", _motion(5), fps=-1)
    with pytest.raises(ValueError, match="width"):
        list(render_frames(_motion(5), width=100))
    with pytest.raises(ValueError, match="title"):
        list(render_frames(_motion(5), title=3))
    with pytest.raises(ValueError, match="mp4 / gif"):
        write_videos(_motion(5))
    assert not list(tmp_path.iterdir())                           # nothing half-written


@pytest.mark.parametrize("stop_after", [3, 40, 41])     # while drawing, before the MP4, before the GIF
def test_should_stop_abandons_the_render_and_leaves_no_file(tmp_path: Path, stop_after: int) -> None:
    asked = []

    def should_stop() -> bool:
        asked.append(1)
        return len(asked) > stop_after

    with pytest.raises(RenderCancelled):
        write_videos(_motion(40), fps=20, mp4=tmp_path / "m.mp4", gif=tmp_path / "m.gif", should_stop=should_stop)
    assert len(asked) == stop_after + 1 and not list(tmp_path.iterdir())
    # Asked once per frame and once before each file: never stopping writes both.
    stop_after = 10**9                                        # should_stop now never says stop
    asked.clear()
    write_videos(_motion(40), fps=20, mp4=tmp_path / "m.mp4", gif=tmp_path / "m.gif", should_stop=should_stop)
    assert len(asked) == 42 and sorted(p.name for p in tmp_path.iterdir()) == ["m.gif", "m.mp4"]


def test_cli_writes_videos_beside_glb_and_bvh_and_skips_them(tmp_path: Path) -> None:
    from omni.__main__ import main

    base = ["generate", "--text", "a person walks", "--length", "30", "--random-init", "tiny", "--steps", "2"]
    assert main([*base, "--out", str(tmp_path / "with")]) == 0
    for name in ("sample_0.glb", "sample_0.bvh", "sample_0.mp4", "sample_0.gif"):
        assert (tmp_path / "with" / name).is_file(), name
    assert imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "with" / "sample_0.mp4"))[0] == 30
    assert main([*base, "--out", str(tmp_path / "without"), "--no-video"]) == 0
    assert (tmp_path / "without" / "sample_0.glb").is_file()
    assert not list((tmp_path / "without").glob("sample_0.mp4")) and not list((tmp_path / "without").glob("*.gif"))


def test_studio_offers_videos_and_the_video_api() -> None:
    from gradio_client import Client

    from test_app import studio

    _, url = studio()
    client = Client(url, verbose=False, download_files=True)
    glb, _, metrics = client.predict("a person walks", "", 1.5, 0, "fast", api_name="/generate")
    run_id = json.loads(metrics)["run_id"]
    mp4, gif = client.predict(run_id, 1, api_name="/video")
    assert Path(mp4).name == "motion_1.mp4" and Path(gif).name == "motion_1.gif"
    assert imageio_ffmpeg.count_frames_and_secs(mp4) == (30, pytest.approx(1.5, abs=0.01))
    with Image.open(gif) as im:
        assert im.n_frames == 30
    for bad, field in ((("../../etc", 1), "run_id"), (("run_20000101_000000_deadbeef", 1), "run_id"),
                       ((run_id, 2), "variation"), ((run_id, 9), "variation")):
        with pytest.raises(Exception) as info:
            client.predict(*bad, api_name="/video")
        assert field in str(info.value), (bad, str(info.value))
