#!/usr/bin/env bash
# Builds what scripts/gpu-run.sh needs on the GPU machine (which has no Rust toolchain): the release
# `isoterra` binary and the GPU test binaries, stripped and packed into dist.tar.xz.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p isoterra
rm -rf dist && mkdir -p dist
cp target/release/isoterra dist/isoterra
cargo test --release -p render-wgpu -p render-ocl -p isoterra-tests --no-run --message-format=json 2>/dev/null \
  | python3 -c '
import json, sys, shutil
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["test"]:
        name = m["target"]["name"]
        if name in ("kernel", "reference", "compute", "fetch", "wgpu_vs_ocl", "stability", "kernel_build", "layout_probe", "rounding", "resident", "edit", "query", "stream", "pack"):
            pkg = m["package_id"].split("#")[0].rsplit("/", 1)[-1]
            shutil.copy(m["executable"], f"dist/test-{pkg}-{name}")
'
# OLD=path/to/an/earlier/isoterra: carried as dist/isoterra-old for A/B timings in one run (`variants`).
[ -n "${OLD:-}" ] && cp "$OLD" dist/isoterra-old
# EXTRA="name=path ...": more binaries for A/B runs, carried as dist/name.
for e in ${EXTRA:-}; do cp "${e#*=}" "dist/${e%%=*}"; done
strip dist/* || true
tar cJf dist.tar.xz dist && rm -rf dist
ls -la dist.tar.xz
