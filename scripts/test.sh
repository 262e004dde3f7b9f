#!/usr/bin/env bash
# Install whatever is missing (venv, Chromium for the browser test, the glTF validator) and run the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
if [ ! -x /usr/bin/chromium ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "warning: could not install chromium; the browser test will be skipped"
fi
if command -v npm >/dev/null && [ ! -d .cache/node/node_modules/gltf-validator ]; then
  npm install -s --no-audit --no-fund --prefix .cache/node gltf-validator >/dev/null \
    || echo "warning: could not install gltf-validator; the validator test will be skipped"
fi
export GRADIO_ANALYTICS_ENABLED=False HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1
exec .venv/bin/python -m pytest "$@"
