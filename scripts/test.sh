#!/usr/bin/env bash
# Install whatever is missing (venv, Chromium for the browser test, the glTF validator) and run the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh --dev
if [ ! -x /usr/bin/chromium ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "warning: could not install chromium; the browser tests will skip (and fail with CI=true)"
fi
# Blender checks the studio's GLB / BVH downloads with its own importers (tests/test_blender.py);
# its glTF add-on needs numpy from the system Python.
if { ! command -v blender >/dev/null || ! /usr/bin/python3 -c "import numpy" 2>/dev/null; } \
    && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq blender python3-numpy >/dev/null) \
    || echo "warning: could not install blender; the Blender import test will skip (and fail with CI=true)"
fi
if command -v npm >/dev/null && [ ! -d .cache/node/node_modules/gltf-validator ]; then
  npm install -s --no-audit --no-fund --prefix .cache/node gltf-validator >/dev/null \
    || echo "warning: could not install gltf-validator; the validator test will skip (and fail with CI=true)"
fi
export GRADIO_ANALYTICS_ENABLED=False HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1
exec .venv/bin/python -m pytest "$@"
