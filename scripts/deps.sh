#!/usr/bin/env bash
# Installs the system packages isoterra needs on Debian/Ubuntu: Vulkan (lavapipe for CPU-only
# machines), OpenCL (PoCL for CPU-only machines) with the ICD loader to link against, the X11 client
# libraries winit loads, and Xvfb for headless window tests. Idempotent; quiet when all is there.
set -euo pipefail
pkgs=(mesa-vulkan-drivers libvulkan1 pocl-opencl-icd ocl-icd-opencl-dev clinfo
      libx11-xcb1 libxcursor1 libxi6 libxrandr2 libxkbcommon-x11-0 libxkbcommon0 libegl1
      xvfb xauth pkg-config)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "installing: ${missing[*]}" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
if ! command -v cargo >/dev/null 2>&1; then
  echo "cargo not found: install Rust (https://rustup.rs) first" >&2
  exit 1
fi
