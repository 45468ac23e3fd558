#!/usr/bin/env bash
# Create benches/gtsam/.venv and install the GTSAM Python wheel plus numpy.
# Idempotent: does nothing when the venv already has the pinned versions.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="$HERE/.venv"
GTSAM_VERSION="4.3.0"

if [ ! -x "$VENV/bin/python" ]; then
    echo "setup: creating virtual environment at $VENV" >&2
    python3 -m venv "$VENV"
fi

PY="$VENV/bin/python"

if "$PY" - "$GTSAM_VERSION" <<'PYEOF' 2>/dev/null
import sys
from importlib.metadata import version
import numpy  # noqa: F401
import gtsam  # noqa: F401
sys.exit(0 if version("gtsam") == sys.argv[1] else 1)
PYEOF
then
    echo "setup: gtsam $GTSAM_VERSION and numpy already installed in $VENV" >&2
    exit 0
fi

echo "setup: installing gtsam==$GTSAM_VERSION and numpy into $VENV" >&2
"$PY" -m pip install --disable-pip-version-check --quiet --upgrade pip
"$PY" -m pip install --disable-pip-version-check --quiet "gtsam==$GTSAM_VERSION" numpy
"$PY" -c "import gtsam, numpy; from importlib.metadata import version; print('setup: gtsam', version('gtsam'), 'numpy', numpy.__version__)" >&2
