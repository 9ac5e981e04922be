#!/usr/bin/env bash
# The main job: opens the viewer where there is a display, else renders the overview headlessly.
# Extra arguments go to the viewer (`isoterra view ...`) or, headless, to `isoterra render ...`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/deps.sh
cargo build --release -p isoterra
if [ -n "${DISPLAY:-}${WAYLAND_DISPLAY:-}" ] && ./target/release/isoterra view --help >/dev/null 2>&1; then
  exec ./target/release/isoterra view "$@"
else
  # Into the ignored out/ folder: a run leaves the checkout clean.
  mkdir -p out
  out=out/overview.png
  echo "no display: rendering the overview scene headlessly to $out" >&2
  exec ./target/release/isoterra render --backend "${ISOTERRA_BACKEND:-cpu}" --scene overview --size 768x768 --out "$out" "$@"
fi
