#!/usr/bin/env bash
# Installs what agvd needs to build on Debian 12 / Ubuntu 24.04: OpenCV 4 headers and libraries, and
# clang + libclang for the opencv crate's binding generator. Installs only what is missing.
set -euo pipefail
pkgs=(libopencv-dev clang libclang-dev pkg-config)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
  echo "setup: installing ${missing[*]}" >&2
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
fi
if ! command -v cargo >/dev/null; then
  echo "setup: cargo not found: install the Rust toolchain first (https://rustup.rs)" >&2
  exit 1
fi
