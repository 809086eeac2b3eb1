#!/usr/bin/env bash
# Installs LIGGGHTS-PUBLIC 3.8 (Debian's `liggghts`) and Open MPI's `mpirun` for the LIGGGHTS
# backend's tests (tests/liggghts.rs, docs/liggghts.md). Idempotent: does nothing when both
# are on the PATH. Never fails the build: where it cannot install (no root, no sudo, no
# apt-get, no network), it says so and exits 0, and the backend's integration test skips
# itself with a message.
set -u

if command -v liggghts >/dev/null 2>&1 && command -v mpirun >/dev/null 2>&1; then
  echo "install-liggghts: liggghts and mpirun are installed ($(command -v liggghts))"
  exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
  echo "install-liggghts: no apt-get here; install LIGGGHTS-PUBLIC 3.8 and mpirun by hand" \
       "(the LIGGGHTS integration test will be skipped)"
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
  SUDO=""
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  SUDO="sudo -n"
else
  echo "install-liggghts: not root and no password-less sudo; cannot install liggghts" \
       "(the LIGGGHTS integration test will be skipped)"
  exit 0
fi

export DEBIAN_FRONTEND=noninteractive
echo "install-liggghts: apt-get install liggghts openmpi-bin"
if $SUDO apt-get install -y --no-install-recommends liggghts openmpi-bin >/tmp/install-liggghts.log 2>&1 \
   || { $SUDO apt-get update >>/tmp/install-liggghts.log 2>&1 \
        && $SUDO apt-get install -y --no-install-recommends liggghts openmpi-bin >>/tmp/install-liggghts.log 2>&1; }; then
  echo "install-liggghts: installed ($(command -v liggghts))"
else
  echo "install-liggghts: apt-get failed (see /tmp/install-liggghts.log);" \
       "the LIGGGHTS integration test will be skipped"
fi
exit 0
