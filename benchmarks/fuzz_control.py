"""Fuzz every parser of user control data the studio and the API expose: only ValueError, never hangs.

    .venv/bin/python benchmarks/fuzz_control.py [--cases 10000] [--seed 0]

Parsers: ``ControlSpec.from_json`` (text and parsed objects), the studio / API check
(``ui.control_model.check_control_text`` = what ``/generate`` and ``/validate_control`` run),
``ui.runner.make_request`` (every ``/generate`` argument), the sketcher's browser payload
(``parse_sketch``), the keyframe table (``table_to_control``) and uploaded preset files
(``ui.presets.parse_preset``). Inputs are mutations of the real gallery files (byte flips,
truncation, junk, wrong types, huge / non-finite numbers, deep nesting, long strings) plus
random structures. A case passes when the parser returns or raises ``ValueError`` with a
message that names a field, within ``--time-limit`` seconds (SIGALRM) and under ``--mem-mb`` of
new allocations (tracemalloc). Prints a table and writes ``benchmarks/results/fuzz_control.json``.
"""
from __future__ import annotations

import argparse
import json
import random
import signal
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from omni.control import ControlSpec  # noqa: E402
from ui.control_model import check_control_text, parse_sketch, table_to_control  # noqa: E402
from ui.presets import parse_preset  # noqa: E402
from ui.runner import make_request  # noqa: E402

SEEDS = [json.loads(p.read_text()) for p in sorted((ROOT / "examples").glob("*.json"))]
WEIRD: list[Any] = [None, True, -1, 0, 1e308, -1e308, float("nan"), float("inf"), "NaN", "", "x" * 5000, [], {},
                    [[[]]], {"a": {}}, 2**70, -0.0, "pelvis", "\u0000", "\ud800", "😀" * 50, 3.7, "12", [0, 1, 2, 3]]


class Hang(Exception):
    pass


def _alarm(signum, frame):  # noqa: ARG001
    raise Hang()


def mutate_obj(obj: Any, rng: random.Random, depth: int = 0) -> Any:
    """Replace, drop or nest parts of a JSON value at random."""
    r = rng.random()
    if r < 0.08:
        return rng.choice(WEIRD)
    if r < 0.11 and depth < 3:
        return [mutate_obj(obj, rng, depth + 1)] * rng.randint(1, 3)
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if rng.random() < 0.07:
                continue
            key = k if rng.random() > 0.05 else rng.choice(["frame", "time", "x", "joints", "length", "nose", "", "0", "21", "22"])
            out[key] = mutate_obj(v, rng, depth + 1)
        if rng.random() < 0.05:
            out[rng.choice(["extra", "constraints", "meta", "settings", "control"])] = rng.choice(WEIRD)
        return out
    if isinstance(obj, list):
        items = [mutate_obj(v, rng, depth + 1) for v in obj if rng.random() > 0.05]
        if rng.random() < 0.05:
            items = items * rng.randint(2, 40)
        return items
    if isinstance(obj, (int, float)) and not isinstance(obj, bool):
        return rng.choice([obj, obj * 1000, -obj, obj + 0.5, int(obj) + rng.randint(-300, 300), rng.choice(WEIRD)])
    return obj


def mutate_text(text: str, rng: random.Random) -> str:
    r = rng.random()
    if r < 0.25:
        return text[: rng.randint(0, len(text))]
    if r < 0.5:
        chars = list(text)
        for _ in range(rng.randint(1, 8)):
            if chars:
                chars[rng.randrange(len(chars))] = rng.choice('{}[]",:0123456789.-eE \\nulltrue\x00\u2028')
        return "".join(chars)
    if r < 0.6:
        return "[" * rng.randint(100, 50_000) + "]" * rng.randint(0, 10)
    if r < 0.7:
        return bytes(rng.randrange(256) for _ in range(rng.randint(1, 2000))).decode("latin-1")
    return text


def case(rng: random.Random, kind: int | None = None) -> tuple[str, Callable[[], Any]]:
    """One (parser name, call) pair; ``kind`` 0..6 picks the parser (None: at random)."""
    seed = rng.choice(SEEDS)
    control = seed.get("control") or {"joints": {"pelvis": [[0, 0, 0.9, 0]]}}
    kind = rng.randrange(7) if kind is None else kind
    if kind == 0:
        text = mutate_text(json.dumps(mutate_obj(control, rng)), rng)
        return "ControlSpec.from_json(text)", lambda: ControlSpec.from_json(text if text.strip()[:1] in "{[" else "{" + text)
    if kind == 1:
        obj = mutate_obj(control, rng)
        return "ControlSpec.from_json(dict)", lambda: ControlSpec.from_json(obj if isinstance(obj, dict) else {"joints": obj})
    if kind == 2:
        text = mutate_text(json.dumps(mutate_obj(control, rng)), rng)
        length = rng.choice([None, 24, 120, 196])

        def run():
            control_, errors = check_control_text(text, length)
            if errors:
                raise ValueError("; ".join(errors))
            return control_
        return "/generate + /validate_control (check_control_text)", run
    if kind == 3:
        args = mutate_obj(["a person walks", json.dumps(control), seed["settings"]["length_seconds"],
                           seed["settings"].get("seed", 0), "fast", 1, {"cfg_scale": "2", "steps": "5"}], rng)
        args = (args + [None] * 7)[:7] if isinstance(args, list) else [args] * 7
        return "make_request (/generate arguments)", lambda: make_request(*args)
    if kind == 4:
        sketch = {"version": 1, "length": 120, "fps": 20, "active": next(iter(control.get("joints", {"pelvis": 0}))),
                  "joints": {k: [{"frame": k2[0], "x": k2[1], "y": k2[2], "z": k2[3]} if isinstance(k2, list) else k2
                                 for k2 in v] for k, v in control.get("joints", {}).items() if isinstance(v, list)}}
        text = mutate_text(json.dumps(mutate_obj(sketch, rng)), rng)
        return "parse_sketch (browser payload)", lambda: parse_sketch(text, 120)
    if kind == 5:
        rows = mutate_obj([["pelvis", 3, None, 0.1, 0.9, 0.2], ["head", 10, 0.5, None, 1.5, None]], rng)
        unit = rng.choice(["frame", "seconds", "minutes"])
        return "table_to_control (keyframe table)", lambda: table_to_control(rows, 120, unit)
    preset = mutate_obj(seed, rng)
    return "parse_preset (uploaded preset file)", lambda: parse_preset(preset, "upload.json")


def fuzz(cases: int, seed: int = 0, time_limit: float = 2.0, mem_mb: float = 64.0) -> dict[str, Any]:
    rng = random.Random(seed)
    per: dict[str, dict[str, Any]] = {}
    signal.signal(signal.SIGALRM, _alarm)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        for i in range(cases):
            name, call = case(rng, i % 7)          # the parsers in turn: each gets cases / 7
            row = per.setdefault(name, {"cases": 0, "accepted": 0, "value_errors": 0, "crashes": 0, "hangs": 0,
                                        "over_memory": 0, "unnamed_errors": 0, "examples": []})
            row["cases"] += 1
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
            cpu0 = time.process_time()
            signal.setitimer(signal.ITIMER_REAL, time_limit)
            try:
                call()
                row["accepted"] += 1
            except ValueError as e:
                row["value_errors"] += 1
                if not any(c in str(e) for c in ".:") or len(str(e)) < 8:   # "field: problem" or "a.b[0]..."
                    row["unnamed_errors"] += 1
                    if len(row["examples"]) < 3:
                        row["examples"].append(f"unnamed: {str(e)[:120]}")
            except Hang:
                row["hangs"] += 1
                if len(row["examples"]) < 3:
                    row["examples"].append(f"hang (> {time_limit:g} s wall clock, "
                                           f"{time.process_time() - cpu0:.2f} s of CPU)")
            except Exception as e:  # noqa: BLE001 - what the fuzzer is looking for
                row["crashes"] += 1
                if len(row["examples"]) < 3:
                    row["examples"].append(f"{type(e).__name__}: {str(e)[:120]}")
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            if (tracemalloc.get_traced_memory()[1] - base) / 2**20 > mem_mb:
                row["over_memory"] += 1
    finally:
        tracemalloc.stop()
    return {"cases": cases, "seed": seed, "seconds": round(time.perf_counter() - t0, 1),
            "time_limit_s": time_limit, "mem_limit_mb": mem_mb, "parsers": per}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=2.0)
    ap.add_argument("--mem-mb", type=float, default=64.0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "fuzz_control.json")
    args = ap.parse_args()
    rep = fuzz(args.cases, args.seed, args.time_limit, args.mem_mb)
    print("parser | cases | accepted | ValueError | crashes | hangs | over memory | unnamed")
    for name, r in rep["parsers"].items():
        print(f"{name} | {r['cases']} | {r['accepted']} | {r['value_errors']} | {r['crashes']} | {r['hangs']} | "
              f"{r['over_memory']} | {r['unnamed_errors']}")
        for ex in r["examples"]:
            print(f"    {ex}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python benchmarks/fuzz_control.py " + " ".join(sys.argv[1:]), **rep},
                                   indent=1))
    bad = sum(r["crashes"] + r["hangs"] + r["over_memory"] for r in rep["parsers"].values())
    print(f"{rep['cases']} cases in {rep['seconds']} s; crashes + hangs + over memory: {bad}; wrote {args.out}")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
