"""Skeleton naming conventions: find the body parts of a rig by its joint names.

Names are compared as *keys*: the part after any namespace (``mixamorig:``, ``rig|``), without
a prefix every joint shares (``Bip01 ``, ``m_avg_``, ``Character1_``), lower-cased, with spaces,
``_``, ``-`` and ``.`` removed; so ``mixamorig:LeftUpLeg``, ``Left_Up_Leg`` and ``leftupleg``
are one name. Each :class:`Convention` lists the names of the body parts the recipe needs
(:data:`PARTS`) or, for the rigs with a hand-tuned map, that map (:mod:`omni.io.bvh_maps`).
:func:`match_conventions` scores every convention on a file: it applies when all its required
names are there; the best score (share of the convention's names found) wins.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Mapping

from omni.io.bvh_maps import BANDAI_MAP, DAZ_MAP, SMPL_MAP, SMPLX_MAP, JointSpec, rename_sources, source_names
from omni.io.bvh_reader import Bvh

SIDED_PARTS: tuple[str, ...] = ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist")
CENTRAL_PARTS: tuple[str, ...] = ("neck", "head")
PARTS: tuple[str, ...] = SIDED_PARTS + CENTRAL_PARTS
OPTIONAL_PARTS: tuple[str, ...] = ("foot", "collar")  # the recipe can place these without a name

_NAMESPACE = re.compile(r"^.*[:|]")
_SEPARATORS = re.compile(r"[\s_\-.]+")
_FIRST_TOKEN = re.compile(r"^([^\s_\-.]+)[\s_\-.]+")


@lru_cache(maxsize=4096)
def name_key(name: str) -> str:
    """``"mixamorig:Left_UpLeg"`` -> ``"leftupleg"`` (namespace dropped, case and separators ignored)."""
    return _SEPARATORS.sub("", _NAMESPACE.sub("", name)).lower()


def shared_prefix(names: list[str]) -> str:
    """The prefix (whole tokens with their separators) every name starts with, e.g. ``"Bip01 "``.

    A name equal to the bare prefix token (the Biped root ``Bip01``) does not stop it. Needs at
    least three names; case-insensitive; returned as the first name spells it.
    """
    names = [_NAMESPACE.sub("", n) for n in names]
    if len(names) < 3:
        return ""
    prefix = ""
    while True:
        rest = [n[len(prefix):] for n in names]
        heads = [_FIRST_TOKEN.match(r) for r in rest]
        tokens = {h.group(1).lower() for h in heads if h is not None}
        if len(tokens) != 1:
            return prefix
        token = tokens.pop()
        bare = [r.lower() == token for r in rest]
        if sum(bare) > 1 or not all(b or (h is not None and h.group(1).lower() == token and len(r) > h.end())
                                    for b, h, r in zip(bare, heads, rest)):
            return prefix
        seps = {h.group(0).lower() for h in heads if h is not None}
        if len(seps) != 1:
            return prefix
        prefix += next(h.group(0) for h in heads if h is not None)


def file_keys(bvh: Bvh) -> dict[str, int]:
    """Key -> joint index for every joint (End Sites included) after stripping the shared prefix.

    When two joints share a key the first (closest to the root) keeps it.
    """
    prefix = shared_prefix([n for n, end in zip(bvh.joint_names, bvh.is_end_site) if not end])
    keys: dict[str, int] = {}
    for j, name in enumerate(bvh.joint_names):
        bare = _NAMESPACE.sub("", name)
        if prefix and bare.lower().startswith(prefix.lower()):
            bare = bare[len(prefix):]
        keys.setdefault(name_key(bare) or name_key(name), j)
    return keys


@dataclass(frozen=True)
class Convention:
    """One naming convention.

    ``parts``: body part -> name pattern (``{s}`` is the side token from ``sides``) for the
    recipe; ``explicit``: a complete hand-tuned joint map instead; ``typical``: other names of
    the convention that only raise its score (they tell Mixamo from CMU's MotionBuilder names).
    """
    name: str
    title: str
    sides: tuple[str, str] = ("Left", "Right")
    parts: Mapping[str, str] = field(default_factory=dict)
    typical: tuple[str, ...] = ()
    explicit: Mapping[str, JointSpec] | None = None

    def expand(self, pattern: str) -> list[str]:
        return [pattern.replace("{s}", s) for s in self.sides] if "{s}" in pattern else [pattern]

    def required(self) -> list[str]:
        if self.explicit is not None:
            return sorted({s for spec in self.explicit.values() for s in source_names(spec)})
        return [n for part, pat in self.parts.items() if part not in OPTIONAL_PARTS for n in self.expand(pat)]

    def optional(self) -> list[str]:
        if self.explicit is not None:
            return []
        return [n for part, pat in self.parts.items() if part in OPTIONAL_PARTS for n in self.expand(pat)]


def _limbs(leg: tuple[str, str, str, str], arm: tuple[str, str, str, str], neck: str = "Neck",
           head: str = "Head") -> dict[str, str]:
    return {"hip": leg[0], "knee": leg[1], "ankle": leg[2], "foot": leg[3], "collar": arm[0],
            "shoulder": arm[1], "elbow": arm[2], "wrist": arm[3], "neck": neck, "head": head}


_MB_ARM = ("{s}Shoulder", "{s}Arm", "{s}ForeArm", "{s}Hand")
CONVENTIONS: tuple[Convention, ...] = (
    Convention("bandai", "Bandai Namco Research Motion Dataset", explicit=BANDAI_MAP, typical=("joint_Root",)),
    Convention("daz", "DAZ / Poser (our CMU takes)", explicit=DAZ_MAP,
               typical=("leftEye", "rightEye", "lButtock", "rButtock")),
    Convention("smplx", "SMPL-X names (and our own BVH export)", explicit=SMPLX_MAP,
               typical=("jaw", "left_index1", "right_index1")),
    Convention("smpl", "SMPL / AMASS (Pelvis, L_Hip, ... and m_avg_*)", explicit=SMPL_MAP,
               typical=("L_Hand", "R_Hand", "root")),
    Convention("mixamo", "Mixamo (mixamorig:*)",
               parts=_limbs(("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase"), _MB_ARM),
               typical=("Hips", "Spine", "Spine1", "Spine2", "HeadTop_End", "{s}Toe_End", "{s}HandIndex1",
                        "{s}HandThumb1", "{s}HandMiddle1")),
    Convention("cmu_mb", "CMU, MotionBuilder-friendly BVH (Hips, LHipJoint, LeftUpLeg, ...)",
               parts=_limbs(("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase"), _MB_ARM),
               typical=("Hips", "LHipJoint", "RHipJoint", "LowerBack", "Spine", "Spine1", "Neck1", "{s}FingerBase",
                        "LThumb", "RThumb")),
    Convention("cmu_asf", "CMU, ASF/AMC-derived names (lhipjoint, lfemur, ltibia, ...)", sides=("l", "r"),
               parts=_limbs(("{s}femur", "{s}tibia", "{s}foot", "{s}toes"),
                            ("{s}clavicle", "{s}humerus", "{s}radius", "{s}wrist"), neck="lowerneck", head="head"),
               typical=("root", "hip", "{s}hipjoint", "lowerback", "upperback", "thorax", "upperneck", "{s}hand",
                        "{s}fingers", "{s}thumb")),
    Convention("lafan1", "LAFAN1 / Ubisoft La Forge",
               parts=_limbs(("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}Toe"), _MB_ARM),
               typical=("Hips", "Spine", "Spine1", "Spine2")),
    Convention("rokoko", "Rokoko (Smartsuit / Newton)",
               parts=_limbs(("{s}Thigh", "{s}Shin", "{s}Foot", "{s}Toe"), _MB_ARM),
               typical=("Hips", "Spine1", "Spine2", "Spine3", "Spine4", "{s}ToeTip", "{s}ToeEnd")),
    Convention("truebones", "Truebones / Motion Analysis (LeftHip, LeftKnee, LeftAnkle, ...)",
               parts=_limbs(("{s}Hip", "{s}Knee", "{s}Ankle", "{s}Toe"),
                            ("{s}Collar", "{s}Shoulder", "{s}Elbow", "{s}Wrist")),
               typical=("Hips", "Chest", "Chest2", "Chest3", "Chest4")),
    Convention("biovision", "Biovision (LeftUpLeg, LeftLowLeg, LeftUpArm, ...)",
               parts=_limbs(("{s}UpLeg", "{s}LowLeg", "{s}Foot", "{s}Toe"),
                            ("{s}Collar", "{s}UpArm", "{s}LowArm", "{s}Hand")),
               typical=("Hips", "Chest")),
    Convention("biped", "3ds Max Biped (Bip01 *)", sides=("L", "R"),
               parts=_limbs(("{s} Thigh", "{s} Calf", "{s} Foot", "{s} Toe0"),
                            ("{s} Clavicle", "{s} UpperArm", "{s} Forearm", "{s} Hand")),
               typical=("Pelvis", "Spine", "Spine1", "HeadNub", "{s} Toe0Nub", "{s} Finger0")),
    Convention("unreal", "Unreal Engine mannequin (pelvis, thigh_l, calf_l, ...)", sides=("l", "r"),
               parts=_limbs(("thigh_{s}", "calf_{s}", "foot_{s}", "ball_{s}"),
                            ("clavicle_{s}", "upperarm_{s}", "lowerarm_{s}", "hand_{s}"), neck="neck_01", head="head"),
               typical=("root", "pelvis", "spine_01", "spine_02", "spine_03", "ik_foot_root")),
    Convention("daz_genesis", "DAZ Genesis 3/8 (lThighBend, lShldrBend, ...)", sides=("l", "r"),
               parts=_limbs(("{s}ThighBend", "{s}Shin", "{s}Foot", "{s}Toe"),
                            ("{s}Collar", "{s}ShldrBend", "{s}ForearmBend", "{s}Hand"), neck="neckLower", head="head"),
               typical=("hip", "pelvis", "abdomenLower", "abdomenUpper", "chestLower", "chestUpper", "neckUpper")),
)
CONVENTION_NAMES: tuple[str, ...] = tuple(c.name for c in CONVENTIONS)


@dataclass(frozen=True)
class NameMatch:
    """A convention applied to one file.

    ``parts``: body part -> (left index, right index) or (index,) for the recipe (empty for an
    explicit map); ``mapping``: the explicit map with the file's own joint names (else None).
    """
    convention: Convention
    score: float
    found: int
    listed: int
    missing: tuple[str, ...]          # required names the file lacks (empty: the convention applies)
    parts: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    mapping: dict[str, JointSpec] | None = None
    body_names: int = 0               # required + optional names found (ranks before the score)

    @property
    def applies(self) -> bool:
        return not self.missing


_NAMES_CACHE: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {}


def _names(conv: Convention) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """(required, optional, typical) names of a convention (computed once)."""
    if conv.name not in _NAMES_CACHE:
        _NAMES_CACHE[conv.name] = (tuple(conv.required()), tuple(conv.optional()),
                                   tuple(n for pat in conv.typical for n in conv.expand(pat)))
    return _NAMES_CACHE[conv.name]


def _score(bvh: Bvh, keys: dict[str, int], conv: Convention) -> NameMatch:
    required, optional, typical = _names(conv)
    has = lambda n: name_key(n) in keys  # noqa: E731
    missing = tuple(n for n in required if not has(n))
    found = sum(map(has, required)) + sum(map(has, optional)) + sum(map(has, typical))
    listed = len(required) + len(optional) + len(typical)
    parts: dict[str, tuple[int, ...]] = {}
    mapping = None
    if not missing:
        if conv.explicit is not None:
            rename = {n: bvh.joint_names[keys[name_key(n)]] for n in required}
            mapping = {k: rename_sources(v, rename) for k, v in conv.explicit.items()}
        else:
            for part, pat in conv.parts.items():
                idx = tuple(keys.get(name_key(n), -1) for n in conv.expand(pat))
                if all(i >= 0 for i in idx):
                    parts[part] = idx
    return NameMatch(conv, found / max(listed, 1), found, listed, missing, parts, mapping,
                     sum(map(has, required)) + sum(map(has, optional)))


def match_conventions(bvh: Bvh) -> list[NameMatch]:
    """Every convention scored on ``bvh``, best first: applicable ones (all required names
    present) by how many body-part names they found, then by the share of all their names
    found; then the others by how few names they miss."""
    keys = file_keys(bvh)
    matches = [_score(bvh, keys, c) for c in CONVENTIONS]
    order = {c.name: i for i, c in enumerate(CONVENTIONS)}
    return sorted(matches, key=lambda m: (not m.applies, len(m.missing), -m.body_names, -m.score,
                                          order[m.convention.name]))


def convention(name: str) -> Convention:
    """The convention called ``name``; ValueError listing them otherwise."""
    for c in CONVENTIONS:
        if c.name == name:
            return c
    raise ValueError(f"joint_map: unknown convention {name!r}; built-in ones: {', '.join(CONVENTION_NAMES)}, topology")


def describe(match: NameMatch) -> dict[str, Any]:
    """JSON-able summary of a match for reports."""
    return {"convention": match.convention.name, "title": match.convention.title,
            "score": round(match.score, 3), "names_found": match.found, "names_listed": match.listed,
            "missing": list(match.missing)}
