"""Read the JSON meta file of a saved artefact folder (checkpoint config, evaluator config,
retrieval bank meta) with one clear ``ValueError`` per problem, naming the artefact and the file."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["read_meta_json"]


def read_meta_json(path: Path, what: str, expected_format: str) -> dict[str, Any]:
    """The object in ``path``, whose ``"format"`` must be ``expected_format``; ``what`` names the
    artefact in the messages (``"retrieval bank"``). The caller checks the file exists, since
    each artefact says differently how to make one."""
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{what}: {path} is not valid JSON ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{what}: {path} holds a JSON {type(meta).__name__}, expected an object")
    if meta.get("format") != expected_format:
        raise ValueError(f"{what}: {path} has format {meta.get('format')!r}, expected {expected_format!r}")
    return meta
