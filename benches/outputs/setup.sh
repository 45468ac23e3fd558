#!/usr/bin/env bash
# The Python readers of flatsam's outputs, in benches/outputs/.venv: mcap + mcap-ros2-support
# (check_mcap.py) and rerun-sdk at the version flatsam records with (check_rrd.py).
set -euo pipefail
cd "$(dirname "$0")"
python3 -m venv .venv
.venv/bin/pip install --quiet --upgrade pip
.venv/bin/pip install --quiet "mcap>=1.1,<2" "mcap-ros2-support>=0.5,<1" "rerun-sdk==0.36.3"
echo "ready: benches/outputs/.venv/bin/python benches/outputs/check_mcap.py BAG.mcap"
echo "       benches/outputs/.venv/bin/python benches/outputs/check_rrd.py FILE.rrd"
