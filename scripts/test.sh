#!/usr/bin/env bash
# Sets up everything (scripts/setup.sh) and runs the checks: ruff, mypy, the pytest suite.
# A redis-server is started on a loopback port for the distributed job-backend tests.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"

echo "[test] ruff"
ruff check ditto_core storage server tests
echo "[test] mypy"
mypy ditto_core storage server

REDIS_PORT="${DITTO_TEST_REDIS_PORT:-6391}"
REDIS_DIR="$(mktemp -d)"
cleanup() {
  if [ -f "$REDIS_DIR/redis.pid" ]; then kill "$(cat "$REDIS_DIR/redis.pid")" 2>/dev/null || true; fi
  rm -rf "$REDIS_DIR"
}
trap cleanup EXIT
if command -v redis-server >/dev/null 2>&1; then
  redis-server --port "$REDIS_PORT" --bind 127.0.0.1 --save "" --appendonly no --daemonize yes \
      --pidfile "$REDIS_DIR/redis.pid" --dir "$REDIS_DIR" >/dev/null
  export DITTO_TEST_REDIS_URL="redis://127.0.0.1:$REDIS_PORT/0"
fi

echo "[test] pytest"
python -m pytest -q -p no:cacheprovider "$@"
