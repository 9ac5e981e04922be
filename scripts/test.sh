#!/usr/bin/env bash
# The one test command (README, CI): installs system packages, checks formatting and lints, and runs
# every test on lavapipe (Vulkan on the CPU) and PoCL (OpenCL on the CPU).
# With ISOTERRA_REQUIRE_GPU=1 (CI sets it) a missing lavapipe/PoCL device fails the run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/deps.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 700 "$XDG_RUNTIME_DIR"
# PoCL: let it use every core, and cache kernel builds per run.
export POCL_CACHE_DIR="${POCL_CACHE_DIR:-$(mktemp -d)}"
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --release -- -D warnings
cargo test --workspace --release
