#!/usr/bin/env bash
# The Python MCAP readers (mcap, mcap-ros2-support) in benches/mcap/.venv, for check.py.
set -euo pipefail
cd "$(dirname "$0")"
python3 -m venv .venv
.venv/bin/pip install --quiet --upgrade pip
.venv/bin/pip install --quiet "mcap>=1.1,<2" "mcap-ros2-support>=0.5,<1"
echo "ready: benches/mcap/.venv/bin/python benches/mcap/check.py BAG.mcap"
