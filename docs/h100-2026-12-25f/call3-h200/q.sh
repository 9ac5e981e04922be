#!/usr/bin/env bash
# Call 3 (H200): OpenCL's called traversal (the default of build caefa99) against the inlined one.
set -u
for f in .gl/*.deb; do dpkg -x $f / ; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
mkdir -p /tmp/icd /tmp/xdg; echo libnvidia-opencl.so.1 > /tmp/icd/nvidia.icd
export OCL_ICD_VENDORS=/tmp/icd XDG_RUNTIME_DIR=/tmp/xdg
R=/tmp/r; mkdir -p $R
nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm --format=csv > $R/smi.txt 2>&1
RR="--sections render --scenes overview --sizes 3840x2160 --frames 5 --warmup 1 --backends ocl"
V="--sections render --scenes close-up,birds-eye,overview --sizes 768x768 --variants both,bricks --variants-only --frames 10 --warmup 2 --backends ocl"
timeout 90 dist/new2 bench $V --out $R/v-noinline.json --md $R/v-noinline.md > $R/v-noinline.log 2>&1
ISOTERRA_OCL_INLINE=1 timeout 90 dist/new2 bench $V --out $R/v-inline.json --md $R/v-inline.md > $R/v-inline.log 2>&1
timeout 100 dist/new2 bench $RR --out $R/r-noinline.json --md $R/r-noinline.md > $R/r-noinline.log 2>&1
ISOTERRA_OCL_INLINE=1 timeout 100 dist/new2 bench $RR --out $R/r-inline.json --md $R/r-inline.md > $R/r-inline.log 2>&1
cd /tmp && tar czf $OUT/r.tgz r
