"""ControlSpec JSON format: parsing, every validation error names its field, round trip, builders."""
from __future__ import annotations

import json

import numpy as np
import pytest

from omni.control import ControlSpec, circle, combine, hold, inbetween, line, spiral, validate_control
from omni.pipeline import default_norms

EXAMPLE = {"length": 196, "joints": {
    "pelvis": [[0, 0.0, 0.9, 0.0], [60, 0.5, 0.9, 2.0]],
    "right_wrist": [{"time": 6.0, "y": 1.2}, {"frame": 30, "x": 0.1, "z": 0.5}],
    "15": [[10, 0.0, 1.6, 0.3]]},
    "text": "a person walks", "meta": {"source": "test"}}


def test_parse_targets_and_hint(tmp_path):
    spec = ControlSpec.from_json(EXAMPLE)
    assert set(spec.joints) == {"pelvis", "right_wrist", "head"}
    assert [k.frame for k in spec.joints["right_wrist"]] == [30, 120]   # time 6 s -> frame 120, sorted
    target, mask = spec.to_targets()
    assert target.shape == mask.shape == (196, 22, 3) and mask.dtype == bool
    assert mask.sum() == 3 + 3 + 1 + 2 + 3
    assert mask[120, 21].tolist() == [False, True, False] and target[120, 21, 1] == pytest.approx(1.2)
    assert mask[30, 21].tolist() == [True, False, True]
    np.testing.assert_allclose(target[60, 0], [0.5, 0.9, 2.0])
    fn, hn = default_norms()
    hint, hmask = spec.to_hint(hn)
    assert np.array_equal(hmask, mask) and (hint[~mask] == 0).all()
    np.testing.assert_allclose(hint[60, 0], (target[60, 0] - hn.mean[0]) / hn.std[0], rtol=1e-5)
    rows = spec.keyframes()
    assert {"joint": "right_wrist", "joint_index": 21, "frame": 120, "axes": "y",
            "target": [None, 1.2, None]} in rows
    # every input form gives the same spec
    path = tmp_path / "c.json"
    path.write_text(json.dumps(EXAMPLE))
    assert ControlSpec.from_json(path) == ControlSpec.from_json(str(path)) == ControlSpec.from_json(json.dumps(EXAMPLE)) == spec


def test_round_trip():
    spec = ControlSpec.from_json(EXAMPLE)
    again = ControlSpec.from_json(spec.to_json())
    assert again == spec and again.to_dict() == spec.to_dict()
    assert again.text == "a person walks" and again.meta == {"source": "test"}


def _err(joints=None, **top):
    data = {"length": 196, "joints": joints if joints is not None else {"pelvis": [[0, 0, 0.9, 0]]}, **top}
    return data


@pytest.mark.parametrize("data, field", [
    (_err({"elbow": [[1, 0, 1, 0]]}), "joints.elbow: unknown joint"),
    (_err({"pelvis": [[196, 0, 1, 0]]}), "joints.pelvis[0].frame: 196 is outside"),
    (_err({"pelvis": [[-1, 0, 1, 0]]}), "joints.pelvis[0].frame: -1 is outside"),
    (_err({"right_wrist": [[1, 0, 1, 0], [2, 0, 1, 0], {"time": 12.0, "y": 1.0}]}),
     "joints.right_wrist[2].time: 12.0 s is beyond the motion (length 196 frames = 9.8 s)"),
    (_err({"pelvis": [[1, float("nan"), 1, 0]]}), "joints.pelvis[0].x: nan is not finite"),
    (_err({"pelvis": [[1, 0, float("inf"), 0]]}), "joints.pelvis[0].y: inf is not finite"),
    (_err({"pelvis": [[1, "a", 1, 0]]}), "joints.pelvis[0].x: must be a number"),
    (_err({"pelvis": [[1, 25.0, 1, 0]]}), "joints.pelvis[0].x: 25.0 m is beyond"),
    (_err({"pelvis": [[1, 0, 1, -21]]}), "joints.pelvis[0].z: -21.0 m is beyond"),
    (_err({"pelvis": [[1, 0, 3.5, 0]]}), "joints.pelvis[0].y: 3.5 m is outside [-1, 3]"),
    (_err({"pelvis": [[1, 0, -1.5, 0]]}), "joints.pelvis[0].y: -1.5 m is outside"),
    (_err(length=300), "length: 300 frames is outside 24..196"),
    (_err(length=10), "length: 10 frames is outside"),
    (_err(length="long"), "length: must be an integer"),
    (_err({"pelvis": []}), "joints.pelvis: has no keyframes"),
    (_err({"pelvis": [[5, 0, 1, 0], [5, 0, 1, 1]]}), "joints.pelvis[1].frame: duplicate frame 5"),
    (_err({"pelvis": [{"frame": 5}]}), "joints.pelvis[0]: has no axis"),
    (_err({"pelvis": [[5, 0, 1]]}), "joints.pelvis[0]: a list keyframe must be [frame, x, y, z]"),
    (_err({"pelvis": [{"frame": 5, "time": 0.25, "y": 1}]}), "joints.pelvis[0]: give exactly one of"),
    (_err({"pelvis": [{"frame": 2.5, "y": 1}]}), "joints.pelvis[0].frame: 2.5 is not a whole frame"),
    (_err({"pelvis": [[1, 0, 1, 0]], "0": [[2, 0, 1, 0]]}), "joints.0: joint 'pelvis' is given twice"),
    (_err(colour="red"), "colour: unknown field"),
    ("", "control: empty JSON"),
    ("{\"length\": 196,", "control: malformed JSON"),
    ("[1, 2]", "control: expected a JSON object"),
    ("no_such_file.json", "is neither JSON nor an existing file"),
])
def test_validation_errors_name_the_field(data, field):
    with pytest.raises(ValueError) as info:
        ControlSpec.from_json(data)
    assert field in str(info.value)
    assert any(field in e for e in validate_control(data))


def test_validate_returns_all_errors():
    errors = validate_control({"length": 500, "joints": {"elbow": [], "pelvis": [[1, 99, 9, 0]]}})
    assert len(errors) == 4  # length, unknown joint, x, y
    assert validate_control(EXAMPLE) == []


def test_length_resolution():
    spec = ControlSpec.from_json({"length": 100, "joints": {"pelvis": [[80, 0, 0.9, 1]]}})
    assert spec.resolve_length() == 100 and spec.resolve_length(100) == 100
    with pytest.raises(ValueError, match="length: 120 frames conflicts with control.length 100"):
        spec.resolve_length(120)
    free = ControlSpec.from_json({"joints": {"pelvis": [[80, 0, 0.9, 1]]}})
    assert free.length is None and free.resolve_length() == 196 and free.resolve_length(90) == 90
    with pytest.raises(ValueError, match="too short"):
        free.resolve_length(50)


def test_builders():
    c = circle("pelvis", radius=0.8, height=0.8)
    t, m = c.to_targets()
    assert m[:, 0].all() and not m[:, 1:].any()
    np.testing.assert_allclose(t[0, 0], [0, 0.8, 0], atol=1e-6)          # starts at the origin
    np.testing.assert_allclose(np.linalg.norm(t[:, 0, [0, 2]] - [0, 0.8], axis=-1), 0.8, atol=1e-5)
    ln = line("head", (0, 1.5, 0), (0, 1.5, 5), every=5)
    t, m = ln.to_targets()
    assert m[:, 15].any(-1).sum() == 40 and t[195, 15, 2] == pytest.approx(5.0)
    sp = spiral(length=120)
    t, _ = sp.to_targets()
    assert sp.length == 120 and t[119, 0, 2] == pytest.approx(119 * 0.02, abs=1e-5)
    h = hold("left_foot", (0, 1.0, 1.0), 20, 40)
    frames = [k.frame for k in h.joints["left_foot"]]
    assert frames == list(range(20, 40))
    floor = hold("pelvis", (None, 0.4, None), 50, 60)                    # per-axis: height only
    assert floor.joints["pelvis"][0].axes == ("y",)
    motion = np.random.default_rng(0).normal(size=(80, 22, 3)) * 0.3 + [0, 1, 0]
    ib = inbetween(motion)
    assert ib.length == 80 and ib.num_keyframes == 12
    t, m = ib.to_targets()
    np.testing.assert_allclose(t[79, 21], motion[79, 21], atol=1e-5)
    both = combine(circle(every=49), h, floor)
    assert set(both.joints) == {"pelvis", "left_foot"} and both.num_keyframes == 4 + 20 + 10
    with pytest.raises(ValueError, match="two values"):
        combine(hold("pelvis", (0, 1, 0), 0, 2), hold("pelvis", (0, 0.5, 0), 0, 2))
    with pytest.raises(ValueError, match="different lengths"):
        combine(circle(length=100), circle(length=120))
    with pytest.raises(ValueError, match="joints_motion"):
        inbetween(np.zeros((80, 21, 3)))
