"""Load test: many gradio_client users at once against the studio on 127.0.0.1 — nothing lost, nothing stuck.

    .venv/bin/python benchmarks/load.py                        # 16 users x 2 jobs, OMNI_CONCURRENCY 1 then 2
    .venv/bin/python benchmarks/load.py --users 8 --concurrency 2 --time-limit 300

Starts ``app.py`` (the shipped default model) as a server process per concurrency value, then
runs ``--users`` concurrent users, each with its own client (its own session), submitting mixed
presets (mostly ``fast``; some ``default``, one ``paper``) and mixed controls (gallery presets,
text only, random keyframes). Some users cancel mid-run (``job.cancel()``), some disconnect (a
client process killed mid-run). Reports jobs submitted / completed / cancelled / disconnected /
failed / lost, p50 / p95 latency and queue wait (submit → computing), the server's peak memory
(VmHWM), runs the server started vs stopped (from its one-line run log), and whether every
completed job's GLB passes the Khronos glTF validator (``.cache/node``; pygltflib otherwise).
Bounded: every job has a timeout and the whole run a deadline; it stops by itself.
Writes ``benchmarks/results/load.json`` (one entry per concurrency) and prints a table.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
VALIDATOR = ROOT / ".cache" / "node" / "node_modules" / "gltf-validator"
RESULTS = ROOT / "benchmarks" / "results"
GALLERY = ("kick_point", "lift_box", "pelvis_circle", "low_ceiling", "wave_right_hand", "inbetween", "spiral_walk")
TEXTS = ("a person walks forward", "a person waves with the right hand", "a person kicks", "a person jumps",
         "a person walks in a circle", "a person bows")
_VALIDATE_JS = """
const fs = require('fs');
const v = require(process.argv[2]);
(async () => { const out = {};
  for (const f of process.argv.slice(3)) {
    const r = await v.validateBytes(new Uint8Array(fs.readFileSync(f)), {maxIssues: 20});
    out[f] = [r.issues.numErrors, r.issues.numWarnings]; }
  console.log(JSON.stringify(out)); })().catch(e => { console.error(e); process.exit(2); });
"""
# A client that is killed mid-run: it prints RUNNING once the run computes, then waits to die.
_DISCONNECT_CLIENT = """
import json, sys, time
from gradio_client import Client
c = Client(sys.argv[1], verbose=False)
job = c.submit(*json.loads(sys.argv[2]), api_name="/generate")
while not job.done():
    outs = job.outputs()
    if outs and json.loads(outs[-1][2]).get("status") == "running":
        print("RUNNING", flush=True)
        break
    time.sleep(0.05)
time.sleep(600)
"""


@dataclass
class Job:
    user: int
    index: int
    behaviour: str             # complete | cancel | disconnect
    preset: str
    args: list[Any]            # prompt, control, length_seconds, seed, preset
    outcome: str = "lost"      # completed | cancelled | disconnected | failed | lost
    submitted: float = 0.0
    computing: float | None = None
    finished: float | None = None
    error: str = ""
    glb: str | None = None
    server_queued_s: float | None = None

    @property
    def latency(self) -> float | None:
        return None if self.finished is None or self.outcome != "completed" else self.finished - self.submitted

    @property
    def queue_wait(self) -> float | None:
        return None if self.computing is None else self.computing - self.submitted


def make_plan(users: int, jobs_per_user: int, seed: int = 0, paper: bool = True,
              interrupt_preset: str = "default") -> list[Job]:
    """Deterministic mix: ~1 in 5 users cancels its first job, ~1 in 7 disconnects during it (those
    jobs run ``interrupt_preset`` with a gallery control, long enough to be interrupted; user 3's is
    ``paper`` when ``paper``); of the other jobs ~1 in 5 uses ``default``, the rest ``fast``, with
    gallery controls, text only or random keyframes in turn."""
    rng = random.Random(seed)
    plan = []
    for u in range(users):
        behaviour = "cancel" if u % 5 == 3 else "disconnect" if u % 7 == 5 else "complete"
        for k in range(jobs_per_user):
            n = u * jobs_per_user + k
            b = behaviour if k == 0 else "complete"          # one cancel / disconnect per such user
            preset = "default" if n % 5 == 2 else "fast"
            kind = 0 if b != "complete" else n % 3
            if kind == 0:
                name = GALLERY[n % len(GALLERY)]
                d = json.loads((ROOT / "examples" / f"{name}.json").read_text())
                control, seconds, text = json.dumps(d["control"]), d["settings"]["length_seconds"], d["prompt"]
            elif kind == 1:
                control, seconds, text = "", rng.choice([2.0, 3.0, 4.0]), rng.choice(TEXTS)
            else:
                seconds = rng.choice([3.0, 4.0, 5.0])
                frames = sorted(rng.sample(range(1, int(seconds * 20)), 3))
                joint = rng.choice(["pelvis", "right_wrist", "left_foot", "head"])
                keys = [[f, round(rng.uniform(-1, 1), 2), round(rng.uniform(0.2, 1.6), 2), round(rng.uniform(0, 2), 2)]
                        for f in frames]
                control, text = json.dumps({"joints": {joint: keys}}), rng.choice(TEXTS)
            if b != "complete":
                preset = "paper" if (paper and u == 3) else interrupt_preset
            plan.append(Job(u, k, b, preset, [text, control, seconds, n, preset]))
    return plan


def _status(out: Any) -> dict[str, Any]:
    try:
        return json.loads(out[2])
    except (TypeError, ValueError, IndexError):
        return {}


def run_job(client: Any, job: Job, url: str, deadline: float, job_timeout: float) -> None:
    job.submitted = time.monotonic()
    if job.behaviour == "disconnect":
        return _run_disconnect(job, url, min(deadline, job.submitted + job_timeout))
    from gradio_client.exceptions import AppError

    handle = client.submit(*job.args, api_name="/generate")
    cancel_at = None
    end = min(deadline, job.submitted + job_timeout)
    while not handle.done() and time.monotonic() < end:
        outs = handle.outputs()
        if job.computing is None and outs and _status(outs[-1]).get("status") == "running":
            job.computing = time.monotonic()
            if job.behaviour == "cancel":
                cancel_at = job.computing + random.Random(job.user).uniform(0.2, 1.0)
        if cancel_at is not None and time.monotonic() >= cancel_at:
            handle.cancel()
            job.outcome, job.finished = "cancelled", time.monotonic()
            return
        time.sleep(0.02)
    if not handle.done():
        handle.cancel()            # past the deadline: counted as lost (outcome stays "lost")
        job.error = "timed out"
        return
    try:
        glb, _, metrics = handle.result(timeout=5)
        m = json.loads(metrics)
        job.outcome, job.glb, job.server_queued_s = "completed", glb, m.get("queued_s")
        if job.computing is None:
            job.computing = job.submitted + (m.get("queued_s") or 0.0)
    except AppError as e:
        job.outcome, job.error = "failed", str(e)[:200]
    except Exception as e:  # noqa: BLE001 - anything else is a lost job, reported
        job.error = f"{type(e).__name__}: {e}"[:200]
    job.finished = time.monotonic()


def _run_disconnect(job: Job, url: str, end: float) -> None:
    proc = subprocess.Popen([sys.executable, "-c", _DISCONNECT_CLIENT, url, json.dumps(job.args)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = ""
        while time.monotonic() < end:
            line = proc.stdout.readline()
            if line.startswith("RUNNING") or proc.poll() is not None:
                break
        if line.startswith("RUNNING"):
            job.computing = time.monotonic()
            time.sleep(random.Random(job.user).uniform(0.1, 0.6))
            job.outcome = "disconnected"
        else:
            job.error = "the disconnecting client never saw its run start"
    finally:
        proc.kill()
        proc.wait()
        job.finished = time.monotonic()


def run_load(url: str, plan: list[Job], download_dir: Path, time_limit: float = 900.0,
             job_timeout: float = 300.0) -> float:
    """Run every user of ``plan`` concurrently (one thread and one client each); returns wall seconds."""
    from gradio_client import Client

    deadline = time.monotonic() + time_limit
    by_user: dict[int, list[Job]] = {}
    for j in plan:
        by_user.setdefault(j.user, []).append(j)

    def user(jobs: list[Job]) -> None:
        client = Client(url, verbose=False, download_files=str(download_dir / f"user{jobs[0].user}"))
        for j in jobs:
            if time.monotonic() < deadline:
                run_job(client, j, url, deadline, job_timeout)

    t0 = time.monotonic()
    threads = [threading.Thread(target=user, args=(jobs,), daemon=True) for jobs in by_user.values()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(max(1.0, deadline - time.monotonic() + job_timeout))
    return time.monotonic() - t0


def validate_glbs(paths: list[str]) -> dict[str, Any]:
    """Khronos glTF validator on every file (errors / warnings), or pygltflib when it is missing."""
    node = shutil.which("node")
    if node and VALIDATOR.is_dir() and paths:
        with tempfile.NamedTemporaryFile("w", suffix=".js", delete=False) as f:
            f.write(_VALIDATE_JS)
        try:
            out = subprocess.run([node, f.name, str(VALIDATOR), *paths], capture_output=True, text=True,
                                 timeout=600, check=True)
        finally:
            os.unlink(f.name)
        res = json.loads(out.stdout)
        bad = {p: v for p, v in res.items() if v[0] or v[1]}
        return {"validator": "khronos gltf-validator", "files": len(res), "with_errors_or_warnings": len(bad),
                "ok": not bad and len(res) == len(paths)}
    import pygltflib

    bad = 0
    for p in paths:
        try:
            g = pygltflib.GLTF2().load(p)
            bad += not (g.animations and g.nodes)
        except Exception:  # noqa: BLE001
            bad += 1
    return {"validator": "pygltflib (structure only)", "files": len(paths), "with_errors_or_warnings": bad,
            "ok": bad == 0}


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    v = sorted(values)
    k = (len(v) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(v) - 1)
    return round(v[lo] + (v[hi] - v[lo]) * (k - lo), 3)


def summarize(plan: list[Job], wall_s: float, glb_report: dict[str, Any]) -> dict[str, Any]:
    counts = {k: sum(j.outcome == k for j in plan) for k in ("completed", "cancelled", "disconnected", "failed", "lost")}
    lat = [j.latency for j in plan if j.latency is not None]
    wait = [j.queue_wait for j in plan if j.queue_wait is not None]
    return {"users": len({j.user for j in plan}), "submitted": len(plan), **counts,
            "presets": {p: sum(j.preset == p for j in plan) for p in sorted({j.preset for j in plan})},
            "latency_p50_s": _pct(lat, 0.5), "latency_p95_s": _pct(lat, 0.95),
            "queue_wait_p50_s": _pct(wait, 0.5), "queue_wait_p95_s": _pct(wait, 0.95),
            "wall_s": round(wall_s, 1), "glb": glb_report,
            "errors": sorted({j.error for j in plan if j.error})[:10]}


# ---------------------------------------------------------------------- server process
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


RUN_LINE = re.compile(r"omni\.studio: run (\w+) · (\w+) · preset (\w+)")


class Server:
    """``app.py`` in its own process; its log is collected to count the runs it started and stopped."""

    def __init__(self, concurrency: int, outputs: Path) -> None:
        self.port = _free_port()
        env = {**os.environ, "PORT": str(self.port), "OMNI_CONCURRENCY": str(concurrency), "OMNI_OUTPUTS": str(outputs),
               "OMNI_QUEUE_SIZE": "128", "GRADIO_ANALYTICS_ENABLED": "False", "OMP_NUM_THREADS": "1",
               "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, str(ROOT / "app.py")], cwd=ROOT, env=env, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self.lines: list[str] = []
        self.peak_kb = 0
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._sampler = threading.Thread(target=self._sample, daemon=True)
        self._sampler.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def _sample(self) -> None:
        while self.proc.poll() is None:
            self.peak_kb = max(self.peak_kb, self.memory_kb("VmHWM"))
            time.sleep(0.5)

    def memory_kb(self, key: str = "VmHWM") -> int:
        try:
            for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
                if line.startswith(key + ":"):
                    return int(line.split()[1])
        except OSError:
            pass
        return 0

    def wait_ready(self, timeout: float = 300.0) -> None:
        import urllib.request

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError("the studio exited:\n" + "\n".join(self.lines[-30:]))
            try:
                urllib.request.urlopen(self.url, timeout=2).read(100)
                return
            except OSError:
                time.sleep(1.0)
        raise RuntimeError("the studio did not start in time")

    def runs(self) -> dict[str, int]:
        phases: dict[str, int] = {}
        for line in self.lines:
            m = RUN_LINE.search(line)
            if m:
                phases[m.group(2)] = phases.get(m.group(2), 0) + 1
        return phases

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def bench(concurrency: int, users: int, jobs_per_user: int, time_limit: float, job_timeout: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="omni-load-") as tmp:
        tmp = Path(tmp)
        server = Server(concurrency, tmp / "outputs")
        try:
            server.wait_ready()
            idle_kb = server.memory_kb("VmRSS")
            plan = make_plan(users, jobs_per_user)
            wall = run_load(server.url, plan, tmp / "downloads", time_limit, job_timeout)
            time.sleep(3.0)                       # let the server log the last cancelled / disconnected runs
            glb = validate_glbs([j.glb for j in plan if j.outcome == "completed" and j.glb])
            result = summarize(plan, wall, glb)
            runs = server.runs()
            result.update({"concurrency": concurrency, "server_runs": runs,
                           "server_runs_started": sum(runs.values()),
                           "server_peak_rss_mb": round(server.peak_kb / 1024, 1),
                           "server_idle_rss_mb": round(idle_kb / 1024, 1)})
            return result
        finally:
            server.stop()


def print_table(rows: list[dict[str, Any]]) -> None:
    cols = [("concurrency", "conc."), ("users", "users"), ("submitted", "submitted"), ("completed", "completed"),
            ("cancelled", "cancelled"), ("disconnected", "disconn."), ("failed", "failed"), ("lost", "lost"),
            ("latency_p50_s", "p50 s"), ("latency_p95_s", "p95 s"), ("queue_wait_p50_s", "wait p50"),
            ("queue_wait_p95_s", "wait p95"), ("server_peak_rss_mb", "peak MB"), ("wall_s", "wall s")]
    print(" | ".join(h for _, h in cols) + " | GLB valid")
    for r in rows:
        print(" | ".join(str(r.get(k)) for k, _ in cols) + f" | {r['glb']['files'] - r['glb']['with_errors_or_warnings']}"
              f"/{r['glb']['files']} ({r['glb']['validator']})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--users", type=int, default=16)
    ap.add_argument("--jobs-per-user", type=int, default=2)
    ap.add_argument("--concurrency", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--time-limit", type=float, default=900.0, help="seconds for all users of one concurrency")
    ap.add_argument("--job-timeout", type=float, default=400.0)
    ap.add_argument("--out", type=Path, default=RESULTS / "load.json")
    args = ap.parse_args()
    load_before = os.getloadavg()
    rows = [bench(c, args.users, args.jobs_per_user, args.time_limit, args.job_timeout) for c in args.concurrency]
    print_table(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python benchmarks/load.py " + " ".join(sys.argv[1:]),
                                    "machine": f"{os.cpu_count()} CPU cores",
                                    # other work on the machine while it ran (1-minute load average)
                                    "load_average_before": round(load_before[0], 2),
                                    "load_average_after": round(os.getloadavg()[0], 2),
                                    "model": "omni/weights/default (shipped)", "runs": rows}, indent=1))
    print(f"wrote {args.out}")
    return 0 if all(r["lost"] == 0 for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
