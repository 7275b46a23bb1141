#!/usr/bin/env bash
# Installs what the tests' independent readers need: python3 with the `mcap` and `protobuf` packages
# (tests/recording_python.rs reads a recording back with them) and `websockets` (the live-view
# client). Installs only what is missing.
set -euo pipefail
if ! command -v python3 >/dev/null; then
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq python3 python3-pip >/dev/null
fi
if ! python3 -c "import mcap, google.protobuf, websockets" 2>/dev/null; then
  echo "setup-tests: installing the python packages mcap, protobuf, websockets" >&2
  python3 -m pip install --quiet --disable-pip-version-check mcap protobuf websockets \
    || python3 -m pip install --quiet --disable-pip-version-check --break-system-packages \
      mcap protobuf websockets
fi
