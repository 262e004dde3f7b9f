"""The studio's motion card and API: upload a BVH, see what was detected, follow it, edit it.

gradio_client drives ``/import_motion``, ``/motion_control`` and ``/use_motion`` on the shared
test studio (``test_app.studio``: a random tiny model, few steps); one headless-chromium test
uploads a file through the page and uses it.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from omni.control import edit_motion
from omni.io import load_motion
from synthetic_rigs import RIGS, write_rig
from test_app import studio
from test_browser import CHROMIUM, browser, open_page  # noqa: F401  (the browser fixture)


@pytest.fixture(scope="module")
def take(tmp_path_factory, reference_dir: Path) -> Path:
    """A Mixamo-named BVH of a real HumanML3D clip (30 fps, cm)."""
    clip = np.load(reference_dir / "humanml3d/new_joints_012314.npy")
    path = tmp_path_factory.mktemp("upload") / "dance_mixamo.bvh"
    write_rig(path, RIGS["mixamo"](), clip)
    return path


@pytest.fixture(scope="module")
def client():
    from gradio_client import Client

    _, url = studio()
    return Client(url, verbose=False, download_files=True)


def test_import_motion_endpoint_reports_what_it_found(client, take: Path) -> None:
    from gradio_client import handle_file

    glb, report = client.predict(handle_file(str(take)), "", api_name="/import_motion")
    r = json.loads(report)
    assert r["joint_map"] == "mixamo" and r["units"] == "cm" and r["up_axis"] == "+y" and r["fps_in"] == 30
    assert r["source"] == "dance_mixamo.bvh" and r["frames"] == 169
    assert "/tmp" not in report and "gradio" not in report           # never a server path
    assert Path(glb).read_bytes()[:4] == b"glTF"
    _, forced = client.predict(handle_file(str(take)), "topology", api_name="/import_motion")
    assert json.loads(forced)["joint_map"] == "topology"


def test_motion_control_endpoint_gives_a_valid_control(client, take: Path) -> None:
    from gradio_client import handle_file

    use = {"use": "follow", "joints": ["pelvis"], "axes": "xz", "end": 6.0, "every": 10}
    control = client.predict(handle_file(str(take)), json.dumps(use), api_name="/motion_control")
    spec = json.loads(control)
    assert spec["length"] == 121 and len(spec["joints"]["pelvis"]) == 13 and spec["meta"]["source"] == "dance_mixamo.bvh"
    report = json.loads(client.predict(control, 121 / 20, api_name="/validate_control"))
    assert report["ok"], report


def test_use_motion_endpoint_edits_the_upload(client, take: Path) -> None:
    from gradio_client import handle_file

    use = {"use": "edit", "end": 6.0, "window": [2.0, 3.5]}
    glb, bvh, metrics = client.predict(handle_file(str(take)), json.dumps(use), "a person jumps", 3, "fast",
                                       api_name="/use_motion")
    m = json.loads(metrics)
    assert m["status"] == "done" and m["length_frames"] == 121
    edit_report = m["settings"]["motion_edit"]
    assert edit_report["regenerated_frames"] == 31 and len(edit_report["joins"]) == 2
    edited = load_motion(bvh).joints
    expected = edit_motion(load_motion(take), window=(40, 70), end=120)
    np.testing.assert_allclose(edited[:40], expected.original[:40], atol=1e-4)   # kept part: the upload's
    np.testing.assert_allclose(edited[71:], expected.original[71:], atol=1e-4)
    assert Path(glb).read_bytes()[:4] == b"glTF"


def test_bad_uploads_name_the_file_and_problem(client, tmp_path: Path, reference_dir: Path) -> None:
    from gradio_client import handle_file

    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n")
    with pytest.raises(Exception, match=r"broken.bvh: no MOTION section"):
        client.predict(handle_file(str(bad)), "", api_name="/import_motion")
    clip = tmp_path / "clip.npy"
    np.save(clip, np.load(reference_dir / "humanml3d/new_joints_012314.npy")[:60])
    with pytest.raises(Exception, match=r"motion_use.use: must be one of"):
        client.predict(handle_file(str(clip)), json.dumps({"use": "dance"}), api_name="/motion_control")
    with pytest.raises(Exception, match=r"motion_use.end: 5 s is beyond the motion \(2.95 s\)"):
        client.predict(handle_file(str(clip)), json.dumps({"use": "follow", "end": 5.0}), api_name="/motion_control")
    assert json.loads(client.predict("{}", api_name="/validate_control"))["ok"]   # the server keeps serving


def test_upload_size_limit_and_bad_map(tmp_path: Path) -> None:
    from ui.motion_import import MAX_MOTION_BYTES, import_upload
    from ui.outputs import OutputStore

    store = OutputStore(tmp_path / "out")
    big = tmp_path / "huge.bvh"
    with open(big, "wb") as fh:
        fh.truncate(MAX_MOTION_BYTES + 1)            # sparse: no 16 MB written
    with pytest.raises(ValueError, match=r"huge.bvh: 16.0 MB is more than the 16 MB limit"):
        import_upload(big, "", store)
    small = tmp_path / "small.bvh"
    small.write_text("HIERARCHY\n")
    with pytest.raises(ValueError, match="joint map: malformed JSON"):
        import_upload(small, "{bad", store)
    with pytest.raises(ValueError, match="upload a .bvh"):
        import_upload(None, "", store)


@pytest.mark.skipif(not CHROMIUM.exists(), reason="chromium not installed: apt-get install -y chromium")
def test_upload_follow_and_edit_in_the_page(browser, take: Path) -> None:  # noqa: F811
    from playwright.sync_api import expect

    pg = open_page(browser)
    try:
        pg.locator("#omni-motion-upload input[type=file]").set_input_files(str(take))
        expect(pg.locator("#omni-motion-report")).to_contain_text("mixamo", timeout=30_000)
        expect(pg.locator("#omni-motion-report")).to_contain_text("dance_mixamo.bvh")
        pg.locator("#omni-motion-preview").scroll_into_view_if_needed()
        pg.wait_for_selector("#omni-motion-preview canvas", timeout=30_000)       # the 3D preview of the upload
        pg.locator("#omni-motion-follow").click()
        # 169 frames, a pelvis key every 5 frames and the last one: 35 keyframes, the length follows.
        expect(pg.locator("#omni-control-status")).to_contain_text("follow of dance_mixamo.bvh: 35 keyframe(s)",
                                                                   timeout=15_000)
        expect(pg.locator("#omni-length input[type=number]").first).to_have_value("8.45")
        assert "pelvis" in pg.locator("#omni-table").inner_text()
        pg.get_by_role("tab", name="Edit it").click()
        for elem, value in (("omni-motion-clip-to", 6), ("omni-motion-window-from", 2), ("omni-motion-window-to", 3.5)):
            box = pg.locator(f"#{elem} :is(input, textarea)").first
            box.fill(str(value))
            box.press("Tab")
        pg.locator("#omni-motion-edit").click()
        expect(pg.locator("#omni-motion-edit-progress")).to_contain_text("done", timeout=90_000)
        expect(pg.locator("#omni-motion-edit-report")).to_contain_text("regenerated 31", timeout=10_000)
        pg.locator("#omni-motion-edit-model").scroll_into_view_if_needed()
        pg.wait_for_selector("#omni-motion-edit-model canvas", timeout=30_000)
        assert not pg.errors, pg.errors
        pg.screenshot(path=str(take.parent / "motion_card.png"), full_page=True)
    finally:
        pg.context.close()
