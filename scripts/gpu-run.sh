#!/usr/bin/env bash
# The benchmark run on the GPU machine (see ../shared/GPU.md): registers the NVIDIA Vulkan and
# OpenCL drivers, prints the card, checks that cpu, wgpu and ocl agree on every preset, runs the
# GPU test binaries, the accuracy report and the benchmarks. Expects `dist/` with release binaries
# built on the development machine (`bash scripts/gpu-dist.sh`), `.gl/` with the loader packages,
# and $OUT for results.
set -uo pipefail
OUT=${OUT:-out}; mkdir -p "$OUT"
for f in .gl/*.deb; do dpkg -x "$f" /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
mkdir -p /tmp/icd && echo libnvidia-opencl.so.1 > /tmp/icd/nvidia.icd && export OCL_ICD_VENDORS=/tmp/icd
export XDG_RUNTIME_DIR=/tmp/xdg; mkdir -p -m 700 "$XDG_RUNTIME_DIR"
export CARGO_TARGET_DIR=/tmp/isoterra-target ISOTERRA_REQUIRE_GPU=1
[ -f dist.tar.xz ] && tar xJf dist.tar.xz
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv | tee "$OUT/smi.txt"
B=./dist/isoterra
{
  for s in overview close-up birds-eye cave water; do
    echo "## $s"; timeout 120 $B compare --scene "$s" --size 512x512 --backends cpu,wgpu,ocl 2>&1 | grep -v '^render-ocl'
  done
} | tee "$OUT/compare.txt"
{
  for t in dist/test-*; do echo "## $t"; timeout 120 "$t" 2>&1 | grep -E '^test |test result|panicked' ; done
} | tee "$OUT/tests.txt"
timeout 400 $B bench ${BENCH_ARGS:-} --out "$OUT/bench.json" --md "$OUT/BENCHMARKS.md" 2>&1 | grep -v '^render-ocl' | tee "$OUT/bench.log" | tail -60
timeout 200 $B accuracy --backends wgpu,ocl --chunks 6x6 --chunk-size 128 --size 768x768 --frames 5 --out "$OUT/ACCURACY-GPU.md" 2>&1 | grep -v '^render-ocl' | tail -3
