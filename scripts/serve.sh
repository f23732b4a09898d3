#!/usr/bin/env bash
# Sets up everything (scripts/setup.sh) and starts DITTO Studio: API + web UI on
# http://127.0.0.1:8000, the 3D viewer on its own port, embedded SQLite under ./ditto-data and a
# bundled sample demonstration. Extra arguments go to `ditto serve` (e.g. --port 8080).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"
exec ditto serve "$@"
