"""Packaging for a Hugging Face Space (issue 10, Packaging): the README front matter, Git LFS for
every binary or large file, requirements that declare exactly what is imported, and the studio
working with no ``../shared`` at all."""
from __future__ import annotations

import ast
import importlib.metadata as md
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

from conftest import ROOT, SHARED

RUNTIME_SOURCES = ["omni", "ui", "app.py"]
DEV_SOURCES = ["tests", "benchmarks", "scripts"]
LOCAL = {"omni", "ui", "app", "conftest"}
# imported by test helpers that run inside Blender's own Python (tests/blender_import.py)
BLENDER_ONLY = {"bpy", "io_anim_bvh", "mathutils"}
HF_BINARY_LIMIT = 10 * 1024 * 1024


def front_matter() -> dict[str, str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.match(r"^---\n(.*?)\n---\n", text, re.S)
    assert m, "README.md must start with the Space's YAML front matter"
    out = {}
    for line in m.group(1).splitlines():
        key, _, value = line.partition(":")
        out[key.strip()] = value.strip().strip('"')
    return out


def requirements(name: str) -> dict[str, str]:
    """``{normalised distribution name: specifier}`` of a requirements file (``-r`` lines skipped)."""
    out = {}
    for line in (ROOT / name).read_text().splitlines():
        line = line.split("#")[0].strip()
        if not line or line.startswith("-"):
            continue
        m = re.match(r"^([A-Za-z0-9_.\-]+)\s*(.*)$", line)
        out[_norm(m.group(1))] = m.group(2)
    return out


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def imported_modules(sources: list[str]) -> set[str]:
    """Top-level modules imported anywhere in ``sources`` (absolute imports only)."""
    names: set[str] = set()
    files = [p for s in sources for p in ((ROOT / s).rglob("*.py") if (ROOT / s).is_dir() else [ROOT / s])]
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - LOCAL


def distributions(modules: set[str]) -> dict[str, str]:
    """``{module: normalised distribution}`` for third-party modules (from the installed metadata)."""
    owners = md.packages_distributions()
    return {m: _norm(owners[m][0]) for m in modules if m in owners}


# ----------------------------------------------------------------------------- front matter
def test_readme_front_matter_is_a_gradio_space() -> None:
    fm = front_matter()
    for key in ("title", "sdk", "sdk_version", "python_version", "app_file", "license", "short_description"):
        assert fm.get(key), f"front matter: {key} is missing"
    assert fm["sdk"] == "gradio" and (ROOT / fm["app_file"]).is_file()
    assert len(fm["short_description"]) <= 60                      # the Hub's limit
    # the Space runs the Gradio version the tests run: requirements.txt pins exactly it
    spec = requirements("requirements.txt")["gradio"]
    assert spec.replace(" ", "") == f"=={fm['sdk_version']}", (fm["sdk_version"], spec)
    assert md.version("gradio") == fm["sdk_version"]
    assert fm["python_version"] == f"{sys.version_info.major}.{sys.version_info.minor}"


# ----------------------------------------------------------------------------- Git LFS
def test_every_binary_or_large_file_is_stored_with_lfs() -> None:
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    paths = [p for p in tracked.decode().split("\0") if p and (ROOT / p).is_file()]
    need = []
    for p in paths:
        f = ROOT / p
        with open(f, "rb") as fh:
            binary = b"\0" in fh.read(8000)
        if binary or f.stat().st_size > HF_BINARY_LIMIT or p.startswith("omni/weights/"):
            need.append(p)
    assert "omni/weights/default/model.safetensors" in need
    assert "omni/weights/default/retrieval_bank.safetensors" in need
    out = subprocess.run(["git", "check-attr", "filter", "--stdin"], cwd=ROOT, input="\n".join(need),
                         capture_output=True, text=True, check=True).stdout
    missing = [line.split(":")[0] for line in out.splitlines() if not line.endswith(": lfs")]
    # small text files of a model folder (config, card, stats) may stay plain
    missing = [p for p in missing if not (p.startswith("omni/weights/") and p.endswith((".json", ".md"))
                                          and not p.endswith("retrieval_bank.json"))]
    assert not missing, f"not stored with Git LFS (.gitattributes): {missing}"


# ----------------------------------------------------------------------------- requirements
def test_requirements_declare_what_is_imported() -> None:
    runtime = requirements("requirements.txt")
    dev = requirements("requirements-dev.txt")
    assert "-r requirements.txt" in (ROOT / "requirements-dev.txt").read_text()
    assert not set(runtime) & set(dev), "a requirement listed twice"
    used = distributions(imported_modules(RUNTIME_SOURCES))
    undeclared = {m: d for m, d in used.items() if d not in runtime}
    assert not undeclared, f"imported by omni/ ui/ app.py but not in requirements.txt: {undeclared}"
    unused = set(runtime) - set(used.values())
    assert not unused, f"in requirements.txt but never imported by the studio or library: {unused}"
    dev_used = distributions(imported_modules(DEV_SOURCES) - BLENDER_ONLY)
    undeclared = {m: d for m, d in dev_used.items() if d not in runtime and d not in dev}
    assert not undeclared, f"imported by tests / benchmarks / scripts but not declared: {undeclared}"
    for tool in ("pytest", "playwright"):
        assert tool in dev and tool not in runtime
    helpers = {f.stem for d in DEV_SOURCES for f in (ROOT / d).glob("*.py")}      # sys.path-local modules
    unknown = imported_modules(RUNTIME_SOURCES + DEV_SOURCES) - BLENDER_ONLY - helpers - set(md.packages_distributions())
    assert not unknown, f"imported, but no installed distribution provides it: {unknown}"
    assert "--dev" in (ROOT / "scripts/test.sh").read_text()
    assert "requirements-dev.txt" in (ROOT / "scripts/setup_env.sh").read_text()


# ----------------------------------------------------------------------------- no ../shared
_NO_SHARED = textwrap.dedent('''
    import os, sys
    shared = sys.argv[1]
    def refuse(event, args):
        if event in ("open", "os.listdir", "os.scandir") and args and isinstance(args[0], (str, bytes, os.PathLike)):
            path = os.path.abspath(os.fsdecode(args[0]))
            if path == shared or path.startswith(shared + os.sep):
                raise PermissionError(f"the studio read {path}")
    sys.addaudithook(refuse)
    if os.path.isdir(shared):          # the hook works: ../shared is unreadable from here on
        try:
            os.listdir(shared)
            sys.exit(3)
        except PermissionError:
            pass
    sys.path.insert(0, sys.argv[2])
    import json, torch
    torch.set_num_threads(1)
    import app
    from gradio_client import Client
    demo = app.create_app(app.load_pipeline(), steps=4)
    _, url, _ = app.launch(demo, port=int(sys.argv[3]), prevent_thread_lock=True, quiet=True)
    c = Client(url, verbose=False)
    glb, bvh, metrics = c.predict("a person walks forward", '{"joints": {"pelvis": [[39, 0, 0.9, 1.5]]}}',
                                  2.0, 0, "fast", api_name="/generate")
    print("RESULT", json.dumps({"glb": os.path.getsize(glb), "metrics": str(metrics)}), flush=True)
    demo.close()
''')


def test_studio_runs_without_shared(tmp_path) -> None:
    """The shipped model, the studio and a generation through its API, with every open / listing of
    a path under ../shared refused by an audit hook (what a Space has: no ../shared)."""
    from test_app import free_port

    env = {**os.environ, "GRADIO_ANALYTICS_ENABLED": "False", "OMP_NUM_THREADS": "1",
           "OMNI_OUTPUTS": str(tmp_path / "outputs")}
    env.pop("OMNI_SHARED", None)
    proc = subprocess.run([sys.executable, "-c", _NO_SHARED, str(SHARED), str(ROOT), str(free_port())],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "the studio read" not in proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, proc.stdout[-3000:]
    assert json.loads(lines[0][len("RESULT "):])["glb"] > 1000
