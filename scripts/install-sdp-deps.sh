#!/usr/bin/env bash
# System libraries for the optional `sdp` feature (clarabel's PSD cone needs LAPACK/BLAS):
# Debian's OpenBLAS and the gfortran runtime it links against. Idempotent.
set -euo pipefail
need=()
for p in libopenblas-dev libgfortran-12-dev; do
  dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
