#!/usr/bin/env bash
set -u
for f in .gl/*.deb; do dpkg -x $f / ; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
mkdir -p /tmp/icd /tmp/xdg; echo libnvidia-opencl.so.1 > /tmp/icd/nvidia.icd
export OCL_ICD_VENDORS=/tmp/icd XDG_RUNTIME_DIR=/tmp/xdg
R=/tmp/r; mkdir -p $R
nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm --format=csv > $R/smi.txt 2>&1
Q="--sections queries --frames 10 --warmup 2 --backends wgpu,ocl"
for b in base new base new; do
  i=$((${i:-0}+1))
  timeout 120 dist/$b bench $Q --out $R/q-$b-$i.json --md $R/q-$b-$i.md > $R/q-$b-$i.log 2>&1
done
S="--sections sparse --scenes overview --frames 3 --warmup 1 --sparse-precisions u8 --sparse-worlds 12x12,64x64 --backends ocl"
ISOTERRA_OCL_PAGE_MIB=2048 timeout 150 dist/new bench $S --out $R/s-2g.json --md $R/s-2g.md > $R/s-2g.log 2>&1
timeout 150 dist/new bench $S --out $R/s-4g.json --md $R/s-4g.md > $R/s-4g.log 2>&1
ISOTERRA_REQUIRE_GPU=1 timeout 200 dist/test-query > $R/test-query.log 2>&1; echo "test rc $?" >> $R/test-query.log
cd /tmp && tar czf $OUT/r.tgz r
