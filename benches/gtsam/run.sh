#!/usr/bin/env bash
# Side-by-side benchmark of flatsam against GTSAM 4.3.0 (Python wheel).
# Usage, from the repo root:  bash benches/gtsam/run.sh [compare.py args]
#   e.g. bash benches/gtsam/run.sh --datasets intel,ring --repeats 3 --json-out gtsam.json
# With --gtsam-only the cargo build is skipped; SKIP_BUILD=1 skips it too.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
cd "$ROOT"

bash "$HERE/setup.sh"

need_build=1
for arg in "$@"; do
    [ "$arg" = "--gtsam-only" ] && need_build=0
done
[ "${SKIP_BUILD:-0}" = "1" ] && need_build=0
if [ "$need_build" = "1" ]; then
    echo "run: cargo build --release --bin flatsam" >&2
    cargo build --release --bin flatsam
fi

exec "$HERE/.venv/bin/python" "$HERE/compare.py" "$@"
