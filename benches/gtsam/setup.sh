#!/usr/bin/env bash
# Create benches/gtsam/.venv and install the GTSAM and g2o (g2opy) Python wheels plus numpy.
# Idempotent: does nothing when the venv already has the pinned versions.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="$HERE/.venv"
GTSAM_VERSION="4.3.0"
G2O_VERSION="2.3.0"

if [ ! -x "$VENV/bin/python" ]; then
    echo "setup: creating virtual environment at $VENV" >&2
    python3 -m venv "$VENV"
fi

PY="$VENV/bin/python"

if "$PY" - "$GTSAM_VERSION" "$G2O_VERSION" <<'PYEOF' 2>/dev/null
import sys
from importlib.metadata import version
import numpy  # noqa: F401
import gtsam  # noqa: F401
import g2opy  # noqa: F401
sys.exit(0 if (version("gtsam"), version("g2opy")) == (sys.argv[1], sys.argv[2]) else 1)
PYEOF
then
    echo "setup: gtsam $GTSAM_VERSION, g2opy $G2O_VERSION and numpy already installed in $VENV" >&2
    exit 0
fi

echo "setup: installing gtsam==$GTSAM_VERSION, g2opy==$G2O_VERSION and numpy into $VENV" >&2
"$PY" -m pip install --disable-pip-version-check --quiet --upgrade pip
"$PY" -m pip install --disable-pip-version-check --quiet "gtsam==$GTSAM_VERSION" "g2opy==$G2O_VERSION" numpy
"$PY" -c "import gtsam, g2opy, numpy; from importlib.metadata import version; print('setup: gtsam', version('gtsam'), 'g2opy', version('g2opy'), 'numpy', numpy.__version__)" >&2
