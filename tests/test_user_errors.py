"""Issue 10 defect 12, checked the way it was found: the server's own stderr over a session of user
errors. Each user error is one log line on ``omni.studio`` and no traceback (gradio prints those
to stderr, which an in-process log capture does not see); the page names the model, never a
server path."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from conftest import ROOT

SESSION = textwrap.dedent('''
    import json, logging, sys, urllib.request
    sys.path.insert(0, sys.argv[1])
    import torch
    torch.set_num_threads(1)
    import app
    from gradio_client import Client
    from omni.pipeline import OmniControlPipeline
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    pipe = OmniControlPipeline.random_init("tiny")
    pipe.meta["checkpoint"] = sys.argv[1] + "/omni/weights/default"     # a checkpoint path, as a real one has
    pipe.meta.pop("random_init", None)
    demo = app.create_app(pipe, steps=2)
    _, url, _ = app.launch(demo, port=int(sys.argv[2]), prevent_thread_lock=True, quiet=True)
    c = Client(url, verbose=False)
    bad = [("walk", '{"joints": {"nose": [[0, 0, 1, 0]]}}', 6.0, 0, "fast"),
           ("walk", '{"joints": {"pelvis": [[150, 0, 0.9, 1.0]]}}', 6.0, 0, "fast"),
           ("walk", "{not json", 6.0, 0, "fast"),
           ("walk", "", 60.0, 0, "fast"),
           ("walk", "", 6.0, -3, "fast")]
    refused = 0
    for args in bad:
        try:
            c.predict(*args, api_name="/generate")
        except Exception as e:
            refused += 1
            print("CLIENT", type(e).__name__, str(e)[:120], flush=True)
    page = urllib.request.urlopen(url + "config", timeout=30).read().decode()
    print("RESULT", json.dumps({"refused": refused, "path_in_page": sys.argv[1] in page,
                                "model_named": "Model: default" in page}), flush=True)
    demo.close()
''')


def test_user_errors_log_one_line_each_and_no_traceback(tmp_path) -> None:
    import json

    from test_app import free_port

    env = {**os.environ, "GRADIO_ANALYTICS_ENABLED": "False", "OMP_NUM_THREADS": "1",
           "OMNI_OUTPUTS": str(tmp_path / "outputs")}
    proc = subprocess.run([sys.executable, "-c", SESSION, str(ROOT), str(free_port())], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(next(line for line in proc.stdout.splitlines() if line.startswith("RESULT "))[7:])
    assert result["refused"] == 5, proc.stdout
    server = proc.stderr
    assert "Traceback" not in server, server[-3000:]
    errors = [line for line in server.splitlines() if "omni.studio: user error" in line]
    assert len(errors) == 5, "\n".join(errors) or server[-3000:]
    assert any("joints.nose" in line for line in errors) and any("150" in line for line in errors)
    assert not result["path_in_page"] and result["model_named"], result
