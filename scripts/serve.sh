#!/usr/bin/env bash
# Sets up everything (scripts/setup.sh) and starts DITTO Studio: API + web UI on
# http://127.0.0.1:8000, the 3D viewer on its own port, embedded SQLite under ./ditto-data and a
# bundled sample demonstration. Extra arguments go to `ditto serve` (e.g. --port 8080).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
VENV="${DITTO_VENV:-$HOME/.local/share/ditto-studio/venv}"
export PATH="$VENV/bin:$PATH"
# The checkout being run wins over whatever editable install the shared venv holds.
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
exec ditto serve "$@"
