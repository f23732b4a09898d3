# Sourced by serve.sh and test.sh after set-up: the venv first on PATH, this checkout first on
# PYTHONPATH (it wins over whatever editable install the shared venv holds), headless rendering.
VENV="${DITTO_VENV:-$HOME/.local/share/ditto-studio/venv}"
export PATH="$VENV/bin:$PATH"
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
