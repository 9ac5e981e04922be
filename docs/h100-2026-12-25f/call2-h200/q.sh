#!/usr/bin/env bash
set -u
for f in .gl/*.deb; do dpkg -x $f / ; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
mkdir -p /tmp/icd /tmp/xdg; echo libnvidia-opencl.so.1 > /tmp/icd/nvidia.icd
export OCL_ICD_VENDORS=/tmp/icd XDG_RUNTIME_DIR=/tmp/xdg
R=/tmp/r; mkdir -p $R
nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm --format=csv > $R/smi.txt 2>&1
S="--sections sparse --scenes overview --frames 3 --warmup 1 --sparse-precisions u8 --sparse-worlds 12x12,64x64"
RUST_LOG=info,render_wgpu=debug timeout 150 dist/new2 bench $S --backends wgpu,ocl --out $R/s-new2.json --md $R/s-new2.md > $R/s-new2.log 2>&1
RUST_LOG=info,render_wgpu=debug timeout 150 dist/new bench $S --backends wgpu --out $R/s-new.json --md $R/s-new.md > $R/s-new.log 2>&1
RR="--sections render --scenes overview --sizes 3840x2160 --frames 5 --warmup 1"
timeout 200 dist/new2 bench $RR --backends wgpu,ocl --out $R/r-base.json --md $R/r-base.md > $R/r-base.log 2>&1
ISOTERRA_SPIRV=noinline timeout 150 dist/new2 bench $RR --backends wgpu --out $R/r-noinline.json --md $R/r-noinline.md > $R/r-noinline.log 2>&1
ISOTERRA_OCL_INLINE=1 timeout 150 dist/new2 bench $RR --backends ocl --out $R/r-oclinline.json --md $R/r-oclinline.md > $R/r-oclinline.log 2>&1
Q="--sections queries --frames 10 --warmup 2 --backends wgpu,ocl"
for b in new2 new3 new2 new3; do
  i=$((${i:-0}+1))
  timeout 100 dist/$b bench $Q --out $R/q-$b-$i.json --md $R/q-$b-$i.md > $R/q-$b-$i.log 2>&1
done
cd /tmp && tar czf $OUT/r.tgz r
