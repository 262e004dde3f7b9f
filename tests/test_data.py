"""Dataset builder, captions and loader on REAL mocap (a handful of takes built into a temp dir)."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from omni.data.build import assign_splits, build_dataset, clip_windows, discover_takes
from omni.data.captions import captions_for, pos_tokens, swap_sides
from omni.io.bvh import load_bvh_joints
from omni.data.loader import BucketBatchSampler, MotionDataset, collate, iterate_eval, keyframe_count, load_split_ids, make_loader
from omni.motion import skeleton as sk
from omni.motion.normalization import FeatureNorm, HintNorm, compute_feature_stats
from omni.motion.representation import features_to_joints, mirror_joints

GROUPS = ("dataset-1/walk-left", "dataset-2/wave-left-hand", "cmu/walk")
TOO_SHORT = "dataset-1_dash_normal_001"  # 20 frames at 30 fps -> 13 at 20 fps: no 24-frame clip
LONG = "dataset-1_slash_normal_002"      # 15.9 s: cut into overlapping 196-frame windows


def _chosen_takes(mocap: Path) -> dict[str, tuple[str, str]]:
    """For each group, its first train take and its first test take: take -> (group, split)."""
    takes = discover_takes(mocap)
    chosen: dict[str, tuple[str, str]] = {}
    for t, s in zip(takes, assign_splits(takes, seed=0)):
        group = f"{t['dataset']}/{t['content']}"
        if group in GROUPS and s in ("train", "test") and (group, s) not in chosen.values():
            chosen[t["take"]] = (group, s)
    assert len(chosen) == 2 * len(GROUPS)
    return chosen


@pytest.fixture(scope="module")
def built(tmp_path_factory, mocap_dir):
    chosen = _chosen_takes(mocap_dir)
    names = [t.replace("cmu_", "") for t in chosen] + [TOO_SHORT, LONG]
    out = tmp_path_factory.mktemp("ds") / "omni_small"
    summary = build_dataset(mocap_dir, out, workers=2, match=names, progress=False)
    return out, summary, chosen


def _meta(root: Path) -> dict:
    return json.loads((root / "meta.json").read_text())


# ----------------------------------------------------------------------------- builder
def test_layout_shapes_and_joint_consistency(built):
    root, summary, _ = built
    for name in ("Mean.npy", "Std.npy", "Mean_raw.npy", "Std_raw.npy", "train.txt", "val.txt", "test.txt",
                 "meta.json", "summary.json"):
        assert (root / name).is_file(), name
    assert not root.with_name(root.name + ".tmp").exists()
    ids = sorted(p.stem for p in (root / "new_joint_vecs").glob("*.npy"))
    assert ids == sorted(p.stem for p in (root / "new_joints").glob("*.npy"))
    assert ids == sorted(p.stem for p in (root / "texts").glob("*.txt"))
    assert len(ids) == summary["clips"] > 0
    for i in ids:
        f = np.load(root / "new_joint_vecs" / f"{i}.npy")
        j = np.load(root / "new_joints" / f"{i}.npy")
        assert f.dtype == np.float32 and j.dtype == np.float32
        assert f.ndim == 2 and f.shape[1] == 263 and sk.MIN_FRAMES <= f.shape[0] <= sk.MAX_FRAMES
        assert j.shape == (f.shape[0], 22, 3)
        np.testing.assert_allclose(j, features_to_joints(f), atol=1e-6)
        assert np.abs(j[0, 0, [0, 2]]).max() < 1e-6        # each clip re-origined
        assert -0.05 < j[..., 1].min() < 0.05               # on the floor
        assert 0.7 < j[0, 0, 1] < 1.2                       # pelvis height of a standing adult


def test_long_take_windows_and_mirrors(built, mocap_dir):
    root, _, _ = built
    meta = _meta(root)
    for cid, m in meta.items():
        assert m["mirrored"] == cid.startswith("M")
        twin = cid[1:] if m["mirrored"] else "M" + cid
        assert twin in meta and meta[twin]["start"] == m["start"] and meta[twin]["take"] == m["take"]
    # a mirrored clip is the mirror image of its original (same floor, origin and +z facing); not
    # exactly: both are retargeted to the slightly asymmetric HumanML3D target skeleton, and the
    # root path is scaled by the *right* leg's length ratio (HumanML3D), i.e. by the other leg.
    for orig in sorted(c for c in meta if not c.startswith("M"))[::3]:
        a = mirror_joints(np.load(root / "new_joints" / f"{orig}.npy"))
        b = np.load(root / "new_joints" / f"M{orig}.npy")
        xz = np.array([1.0, 0.0, 1.0], dtype=np.float32)
        pose_err = np.abs((a - a[:, :1] * xz) - (b - b[:, :1] * xz))
        assert pose_err.max() < 0.05 and pose_err.mean() < 0.01, (orig, pose_err.max())
        path = np.linalg.norm(np.diff(a[:, 0, [0, 2]], axis=0), axis=1).sum()
        assert np.abs(a[:, 0, [0, 2]] - b[:, 0, [0, 2]]).max() < 0.02 + 0.05 * path
    # windows: 197 raw frames, stride 98, the tail aligned to the end
    assert clip_windows(150) == [0]
    assert clip_windows(197) == [0]
    assert clip_windows(400) == [0, 98, 196, 203]
    assert clip_windows(393) == [0, 98, 196]
    long_clips = sorted((m["start"], m["length"]) for m in meta.values() if m["take"] == LONG and not m["mirrored"])
    n_raw = load_bvh_joints(mocap_dir / "bandai" / "dataset-1" / "data" / f"{LONG}.bvh.gz").shape[0]
    assert [s for s, _ in long_clips] == clip_windows(n_raw) and len(long_clips) >= 3
    assert all(n == 196 for _, n in long_clips) and long_clips[-1][0] + 197 == n_raw


def test_captions_in_texts(built):
    root, _, _ = built
    meta = _meta(root)
    line_re = re.compile(r"^[^#]+#(\S+/[A-Z]+)( \S+/[A-Z]+)*#0\.0#0\.0$")
    for cid, m in meta.items():
        lines = (root / "texts" / f"{cid}.txt").read_text().splitlines()
        assert len(lines) >= 3 and len(set(lines)) == len(lines)
        assert all(line_re.match(line) for line in lines), lines
        words = " ".join(line.split("#")[0] for line in lines)
        if m["content"] == "wave-left-hand":
            side, other = ("right", "left") if m["mirrored"] else ("left", "right")
            assert all(side in line.split("#")[0] for line in lines)
            assert other not in words
            assert "wave" in words
        if m["style"] == "elderly":
            assert re.search(r"old|elderly", words)


def test_captions_api():
    caps = captions_for("walk", "happy", "dataset-1")
    assert len(caps) >= 5 and len(set(caps)) == len(caps)
    assert all(re.search(r"walk|stroll|step", c) for c in caps)
    assert all(re.search(r"happ|cheer|joy", c) for c in caps)
    turn = captions_for("walk-turn-left", "normal", "dataset-2", mirrored=True)
    assert all("right" in c and "left" not in c for c in turn)
    assert captions_for("walk-turn-left", "normal", "dataset-2", mirrored=True) == turn  # deterministic
    assert all(re.search(r"jog", c) for c in captions_for("run/jog", None, "cmu"))
    assert all(re.search(r"walk|stroll|stride|step", c) for c in captions_for("walk, exaggerated stride", None, "cmu"))
    assert any(c.startswith("a man") for c in captions_for("walk", "masculine", "dataset-2", n=12))
    assert swap_sides("Left hand, then right.") == "Right hand, then left."
    assert pos_tokens("a man waves his left hand.") == ["a/DET", "man/NOUN", "wave/VERB", "his/DET", "left/ADJ",
                                                         "hand/NOUN"]
    with pytest.raises(ValueError, match="content"):
        captions_for("moonwalk", "happy", "dataset-1")
    with pytest.raises(ValueError, match="style"):
        captions_for("walk", "sleepy", "dataset-2")
    with pytest.raises(ValueError, match="dataset"):
        captions_for("walk", "happy", "dataset-9")


def test_splits_by_take(built):
    root, summary, chosen = built
    meta = _meta(root)
    split_ids = {s: set(load_split_ids(root, s)) for s in ("train", "val", "test")}
    assert not (split_ids["train"] & split_ids["test"]) and not (split_ids["train"] & split_ids["val"])
    assert set().union(*split_ids.values()) == set(meta)
    take_split: dict[str, set] = {}
    for cid, m in meta.items():
        assert cid in split_ids[m["split"]]
        take_split.setdefault(m["take"], set()).add(m["split"])
    assert all(len(s) == 1 for s in take_split.values())
    for take, (_, split) in chosen.items():
        assert take_split[take] == {split}
    counts = {s: sum(v == {s} for v in take_split.values()) for s in ("test", "train")}
    assert summary["split_takes"] == counts and counts["test"] == len(GROUPS)


def test_split_proportions(mocap_dir):
    takes = discover_takes(mocap_dir)
    # every file on disk (1,571 Bandai: dataset-2 holds 1,397, not the nominal 1,400; 43 CMU)
    assert sum(t["dataset"] != "cmu" for t in takes) == len(list(mocap_dir.glob("bandai/*/data/*.bvh.gz"))) == 1571
    assert sum(t["dataset"] == "cmu" for t in takes) == 43
    splits = assign_splits(takes, seed=0)
    assert splits == assign_splits(takes, seed=0) and splits != assign_splits(takes, seed=1)
    frac = {s: splits.count(s) / len(splits) for s in ("train", "val", "test")}
    assert 0.76 < frac["train"] < 0.84 and 0.03 < frac["val"] < 0.07 and 0.13 < frac["test"] < 0.18
    groups: dict[str, list[str]] = {}
    for t, s in zip(takes, splits):
        groups.setdefault(f"{t['dataset']}/{t['content']}", []).append(s)
    for g, ss in groups.items():
        if len(ss) >= 2:
            assert "test" in ss and "train" in ss, g


def test_stats(built):
    root, _, _ = built
    mean, std = np.load(root / "Mean.npy"), np.load(root / "Std.npy")
    assert mean.shape == std.shape == (263,) and mean.dtype == std.dtype == np.float32
    for _, sl in sk.FEATURE_GROUPS:
        assert np.unique(std[sl]).size == 1
    assert np.unique(std).size == 7
    train = [np.load(root / "new_joint_vecs" / f"{i}.npy") for i in load_split_ids(root, "train")]
    m2, s2 = compute_feature_stats(train)
    np.testing.assert_allclose(mean, m2, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(std, s2, rtol=1e-5)
    mr, sr = np.load(root / "Mean_raw.npy"), np.load(root / "Std_raw.npy")
    assert mr.shape == sr.shape == (66,) and (sr > 0).all()
    assert 0.7 < mr[1] < 1.1  # mean pelvis height


def test_summary(built):
    root, summary, _ = built
    assert summary == json.loads((root / "summary.json").read_text())
    assert summary["takes"] == 8 and summary["takes_ok"] == 7 and summary["takes_failed"] == 0
    assert summary["failures"] == [] and summary["takes_skipped"] == 1
    assert TOO_SHORT in summary["skipped"][0]["file"]
    assert summary["clips_mirrored"] * 2 == summary["clips"]
    assert sum(summary["per_content"].values()) == summary["clips"]
    assert set(summary["per_content"]) == set(GROUPS) | {"dataset-1/slash"}
    frames = sum(np.load(p, mmap_mode="r").shape[0] for p in (root / "new_joint_vecs").glob("*.npy"))
    assert summary["frames"] == frames
    assert summary["hours"] == pytest.approx(frames / 20 / 3600, abs=1e-4)


def test_builder_bad_input(built, mocap_dir, tmp_path):
    root, _, _ = built
    with pytest.raises(ValueError, match="not empty"):
        build_dataset(mocap_dir, root, workers=1, match=["07_01"], progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        build_dataset(tmp_path / "nope", tmp_path / "out", progress=False)
    with pytest.raises(ValueError, match="match"):
        build_dataset(mocap_dir, tmp_path / "out", match=["no-such-take"], progress=False)
    with pytest.raises(ValueError, match="workers"):
        build_dataset(mocap_dir, tmp_path / "out", workers=0, progress=False)


# ----------------------------------------------------------------------------- loader
def test_loader_batches(built):
    root, _, _ = built
    ds = MotionDataset(root, "train", seed=0)
    batch = next(iter(make_loader(ds, batch_size=4, seed=0)))
    b, t = batch["features"].shape[:2]
    assert set(batch) == {"features", "frame_mask", "lengths", "text", "hint", "hint_mask"}
    assert batch["features"].shape == (b, t, 263) and batch["features"].dtype == torch.float32
    assert batch["hint"].shape == batch["hint_mask"].shape == (b, t, 22, 3)
    assert batch["hint"].dtype == torch.float32 and batch["hint_mask"].dtype == torch.bool
    assert batch["frame_mask"].shape == (b, t) and batch["lengths"].dtype == torch.long
    assert len(batch["text"]) == b and all(isinstance(x, str) and x for x in batch["text"])
    assert t == int(batch["lengths"].max())
    pad = ~batch["frame_mask"]
    assert (batch["frame_mask"].sum(1) == batch["lengths"]).all()
    assert (batch["features"][pad] == 0).all() and (batch["hint"][pad] == 0).all() and not batch["hint_mask"][pad].any()
    assert (batch["hint"][~batch["hint_mask"]] == 0).all()
    for i, n in enumerate(batch["lengths"].tolist()):
        assert n % 4 == 0 and n >= 24
        controlled = batch["hint_mask"][i].any(-1).any(0).nonzero().flatten().tolist()
        assert len(controlled) == 1 and controlled[0] in sk.CONTROLLABLE_JOINTS
        j = controlled[0]
        assert (batch["hint_mask"][i, :, j].all(-1) == batch["hint_mask"][i, :, j].any(-1)).all()  # all 3 axes
        assert 1 <= int(batch["hint_mask"][i, :, j, 0].sum()) <= n - 1
    padded = collate([ds[0], ds[1]], pad_to=196)
    assert padded["features"].shape == (2, 196, 263)


def test_hint_denormalises_to_ground_truth(built):
    root, _, _ = built
    ds = MotionDataset(root, "test", mode="eval", eval_joints=sk.CONTROLLABLE_JOINTS, density=100, seed=3)
    hn, fn = HintNorm.from_dir(root), FeatureNorm.from_dir(root)
    for i in range(len(ds)):
        it = ds[i]
        gt = features_to_joints(fn.denormalize(it["features"]))  # the crop's own frame
        m = it["hint_mask"]
        assert m[:, list(sk.CONTROLLABLE_JOINTS)].all() and m.sum() == it["length"] * 6 * 3
        np.testing.assert_allclose(hn.denormalize(it["hint"])[m], gt[m], atol=1e-5)
        np.testing.assert_allclose(it["joints"], gt, atol=1e-5)
        assert np.abs(gt[0, 0, [0, 2]]).max() < 1e-6  # re-origined at the crop start


@pytest.mark.parametrize("density", [1, 2, 5, 25, 100])
def test_eval_density_exact(built, density):
    root, _, _ = built
    ds = MotionDataset(root, "test", mode="eval", eval_joints=["left_wrist", "right_foot"], density=density, seed=7)
    for i in range(len(ds)):
        it = ds[i]
        n = it["length"]
        want = density if density in (1, 2, 5) else int(n * density / 100)
        per_joint = it["hint_mask"][..., 0].sum(0)
        assert per_joint[sk.JOINT_INDEX["left_wrist"]] == want and per_joint[sk.JOINT_INDEX["right_foot"]] == want
        assert per_joint.sum() == 2 * want
    assert keyframe_count(25, 196) == 49 and keyframe_count(100, 196) == 196 and keyframe_count(5, 60) == 5


def test_determinism_and_sampling_modes(built):
    root, _, _ = built
    a = MotionDataset(root, "train", mode="eval", eval_joints=[0], density=25, seed=11)
    b = MotionDataset(root, "train", mode="eval", eval_joints=[0], density=25, seed=11)
    c = MotionDataset(root, "train", mode="eval", eval_joints=[0], density=25, seed=12)
    same = all(np.array_equal(a[i]["hint_mask"], b[i]["hint_mask"]) and a[i]["text"] == b[i]["text"]
               and a[i]["start"] == b[i]["start"] for i in range(len(a)))
    assert same
    assert any(not np.array_equal(a[i]["hint_mask"], c[i]["hint_mask"]) for i in range(len(a)))
    multi = MotionDataset(root, "train", joint_sampling="multi", seed=1)
    sizes = {int(multi[i]["hint_mask"].any((0, 2)).sum()) for i in range(len(multi))}
    joints = {j for i in range(len(multi)) for j in multi[i]["hint_mask"].any((0, 2)).nonzero()[0].tolist()}
    assert joints <= set(sk.CONTROLLABLE_JOINTS) and max(sizes) > 1 and min(sizes) >= 1
    anyj = MotionDataset(root, "train", joint_sampling="any", seed=2)
    picked = set()
    for epoch in range(6):
        anyj.set_epoch(epoch)
        picked |= {int(anyj[i]["hint_mask"].any((0, 2)).nonzero()[0][0]) for i in range(len(anyj))}
    assert len(picked - set(sk.CONTROLLABLE_JOINTS)) > 0


def test_zero_valued_keyframe_stays_masked(built):
    root, _, _ = built
    ds = MotionDataset(root, "test", mode="eval", eval_joints=["pelvis"], density=100, seed=5)
    gt = ds[0]["joints"]
    # statistics whose mean is exactly the pelvis position of frame 0: its normalised value is 0
    mean = np.load(root / "Mean_raw.npy").reshape(22, 3).copy()
    mean[0] = gt[0, 0]
    zero = MotionDataset(root, "test", mode="eval", eval_joints=["pelvis"], density=100, seed=5,
                         hint_norm=HintNorm(mean, np.load(root / "Std_raw.npy")))
    it = zero[0]
    assert (it["hint"][0, 0] == 0).all() and it["hint_mask"][0, 0].all()
    batch = collate([it])
    assert batch["hint_mask"][0, 0, 0].all() and (batch["hint"][0, 0, 0] == 0).all()


def test_bucketing_and_eval_iterator(built):
    root, _, _ = built
    ds = MotionDataset(root, "train", seed=0)
    loader = make_loader(ds, batch_size=3, shuffle=True, seed=4)
    sampler = loader.batch_sampler
    e1, e2 = list(sampler), list(sampler)
    assert sorted(i for b in e1 for i in b) == list(range(len(ds))) and e1 != e2
    lengths = ds.lengths
    waste = sum(lengths[b].max() * len(b) - lengths[b].sum() for b in e1)
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(ds))
    rand_waste = sum(lengths[perm[s:s + 3]].max() * len(perm[s:s + 3]) - lengths[perm[s:s + 3]].sum()
                     for s in range(0, len(ds), 3))
    assert waste <= rand_waste
    ev = MotionDataset(root, "test", mode="eval", eval_joints=[0], density=2)
    batches = list(iterate_eval(ev, batch_size=4))
    assert sum(len(b["ids"]) for b in batches) == len(ev)
    assert batches[0]["joints"].shape == batches[0]["hint"].shape


def test_kind_balancing_repeats_rare_kinds(built):
    """Repeat-factor sampling (TrainConfig.balance_kinds): an item is repeated max(1, sqrt(T / f))
    times an epoch, f its kind's share of the items; the sampler draws whole and fractional
    repeats, deterministically for a seed."""
    from omni.data.captions import motion_kind

    root, _, _ = built
    ds = MotionDataset(root, "train", seed=0)
    meta = _meta(root)
    kinds = [motion_kind(meta[e.motion_id], bool(meta[e.motion_id].get("mirrored"))) for e in ds.entries]
    assert all(kinds)
    share = np.array([kinds.count(k) for k in kinds]) / len(kinds)
    r = ds.kind_repeats(0.5)
    assert np.allclose(r, np.maximum(1.0, np.sqrt(0.5 / share)))
    assert r.max() > 1.0 and np.allclose(ds.kind_repeats(1e-6), 1.0)   # a tiny threshold repeats nothing
    sampler = BucketBatchSampler(ds.lengths, 1, shuffle=True, seed=3, repeats=r)
    seen = np.bincount([b[0] for b in sampler], minlength=len(ds))
    assert ((seen == np.floor(r)) | (seen == np.floor(r) + 1)).all()
    again = BucketBatchSampler(ds.lengths, 1, shuffle=True, seed=3, repeats=r)
    assert len(again) == seen.sum() and list(again) == list(BucketBatchSampler(ds.lengths, 1, seed=3, repeats=r))
    with pytest.raises(ValueError, match="repeats"):
        BucketBatchSampler(ds.lengths, 2, repeats=np.full(len(ds), 0.5))


def test_real_humanml3d_layout(reference_dir, tmp_path):
    """The loader reads the real HumanML3D layout: from/to sub-clips, humanml_spatial_norm/ stats."""
    root = tmp_path / "HumanML3D"
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    (root / "humanml_spatial_norm").mkdir()
    ref = reference_dir
    shutil.copy(ref / "humanml3d" / "new_joint_vecs_012314.npy", root / "new_joint_vecs" / "012314.npy")
    for f in ("Mean.npy", "Std.npy"):
        shutil.copy(ref / "humanml3d" / f, root / f)
    for f in ("Mean_raw.npy", "Std_raw.npy"):
        shutil.copy(ref / "omnicontrol" / f, root / "humanml_spatial_norm" / f)
    (root / "texts" / "012314.txt").write_text(
        "a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0\n"
        "a man walks.#a/DET man/NOUN walk/VERB#0.0#nan\n"
        "the person turns.#the/DET person/NOUN turn/VERB#2.0#5.0\n"
        "too short.#too/ADV short/ADJ#1.0#1.5\n")
    (root / "train.txt").write_text("012314\nmissing_id\n")
    ds = MotionDataset(root, "train", mode="eval", eval_joints=[0], density=100)
    assert [(e.start, e.end, len(e.captions)) for e in ds.entries] == [(40, 100, 1), (0, 170, 2)]
    assert ds.skipped == {"missing": 1, "too_short": 1, "no_text": 0}
    it = ds[0]
    assert it["text"] == "the person turns." and it["length"] in (56, 60)
    ref_joints = np.load(ref / "humanml3d" / "new_joints_012314.npy")
    # the sub-clip's hint is the reference motion re-origined at the crop start (same shape, pelvis y)
    s = it["start"]
    np.testing.assert_allclose(it["joints"][:, 0, 1], ref_joints[s:s + it["length"], 0, 1], atol=1e-5)
    np.testing.assert_allclose(HintNorm.from_dir(root / "humanml_spatial_norm").denormalize(it["hint"])[it["hint_mask"]],
                               it["joints"][it["hint_mask"]], atol=1e-5)


def test_loader_bad_input(built, tmp_path):
    root, _, _ = built
    with pytest.raises(ValueError, match="does not exist"):
        MotionDataset(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="split"):
        MotionDataset(root, "training")
    with pytest.raises(ValueError, match="mode"):
        MotionDataset(root, mode="sample")
    for bad in (0, 150, -5, "25"):
        with pytest.raises(ValueError, match="density"):
            MotionDataset(root, "test", mode="eval", density=bad)
    with pytest.raises(ValueError, match="joint"):
        MotionDataset(root, "test", mode="eval", eval_joints=["left_tail"])
    with pytest.raises(ValueError, match="joint_sampling"):
        MotionDataset(root, joint_sampling="random")
    with pytest.raises(ValueError, match="min_len"):
        MotionDataset(root, min_len=200)
    empty = tmp_path / "empty"
    (empty / "new_joint_vecs").mkdir(parents=True)
    with pytest.raises(ValueError, match="Mean.npy"):
        MotionDataset(empty)
    for f in ("Mean.npy", "Std.npy", "Mean_raw.npy", "Std_raw.npy"):
        shutil.copy(root / f, empty / f)
    with pytest.raises(ValueError, match="train.txt"):
        MotionDataset(empty)
    (empty / "train.txt").write_text("")
    with pytest.raises(ValueError, match="no motion"):
        MotionDataset(empty)
    with pytest.raises(ValueError, match="pad_to"):
        collate([MotionDataset(root, "train", seed=0)[0]], pad_to=8)
