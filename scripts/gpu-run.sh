#!/usr/bin/env bash
# The run on the GPU machine (see ../shared/GPU.md): registers the NVIDIA Vulkan and OpenCL drivers,
# prints the card, then the stages named in $STAGES (default: all, in this order):
#   interactive  `bench --sections interactive` (presented frames, launch to first frame, strokes)
#   render       `bench --sections render` (the thesis table, bricks, specialisation, memory)
#   queries      `bench --sections queries` (100 000 rays / sphere casts per dispatch, issue 16;
#                QUERY_ARGS adds arguments, e.g. "--queries 25000")
#   tests        every GPU test binary in dist/ (or those matching $TESTS, in that order), full output
#                in one log + a pass/fail summary; binaries not started within T_TESTS_TOTAL are listed
#   kernels      NVIDIA's ptxas report (registers, spills) of the OpenCL overview kernels, bricks on/off
#   variants     A/B on one card: the 4K overview's render rows of dist/isoterra-old (if carried) and
#                of this build, with CR_DIVIDE off on wgpu, and with OpenCL register caps; then
#                `first-frame` on OpenCL twice (cold and warm program cache) and on wgpu; V_ROWS
#                picks rows, and adds wgsl/spirv/denorm/nobound (wgpu's module paths) and
#                noinline/oclnoinline (the traversal kept as one called copy; OpenCL on NVIDIA did
#                that by default from 2026-12-24 to 2026-12-25, inlined copies since), and
#                nohold (wgpu alone without the OpenCL context that holds NVIDIA clocks)
#   compare      cpu vs wgpu vs ocl on every preset at 1920x1080
#   accuracy     the accuracy report of every method x precision on both backends (+ lighting rows)
#   pictures     the README's pictures at 1920x1080 (wgpu): overview, overview and cave with AO
#   sparse       `bench --sections sparse`: dense vs sparse samples of 12x12, 32x32, 64x64 worlds
#   flight       `bench --sections flight`: a 5-minute streamed flight at 1920x1080 (issue 13)
# Expects `dist/` (or dist.tar.xz) with release binaries built on the development machine
# (`bash scripts/gpu-dist.sh`), `.gl/` with the loader packages, and $OUT for results.
# Each stage has its own timeout so that one slow stage cannot starve the others.
set -uo pipefail
OUT=${OUT:-out}; mkdir -p "$OUT"
# Unset: the default stages; set but empty: none (setup only, for commands of your own after it).
STAGES=${STAGES-interactive render queries tests compare accuracy pictures}
# A second invocation in the same call (other $OUT, other stages) skips the unpacking.
if [ ! -f /tmp/.isoterra-setup ]; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done; ldconfig >/dev/null 2>&1
  [ -f dist.tar.xz ] && tar xJf dist.tar.xz
  touch /tmp/.isoterra-setup
fi
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
mkdir -p /tmp/icd && echo libnvidia-opencl.so.1 > /tmp/icd/nvidia.icd && export OCL_ICD_VENDORS=/tmp/icd
export XDG_RUNTIME_DIR=/tmp/xdg; mkdir -p -m 700 "$XDG_RUNTIME_DIR"
export ISOTERRA_REQUIRE_GPU=1
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv > "$OUT/smi.txt"
B=${B:-./dist/isoterra}
quiet() { grep -v '^render-ocl'; }
for stage in $STAGES; do
  echo "== $stage $(date -u +%T)" >> "$OUT/stages.txt"
  case $stage in
    interactive)
      timeout ${T_INTERACTIVE:-200} $B bench --sections interactive --out "$OUT/bench-interactive.json" \
        --md "$OUT/BENCH-INTERACTIVE.md" 2>&1 | quiet > "$OUT/bench-interactive.log" ;;
    sparse)
      timeout ${T_SPARSE:-200} $B bench --sections sparse --scenes overview --out "$OUT/bench-sparse.json" \
        --md "$OUT/BENCH-SPARSE.md" 2>&1 | quiet > "$OUT/bench-sparse.log" ;;
    flight)
      timeout ${T_FLIGHT:-300} $B bench --sections flight ${FLIGHT_ARGS:-} --out "$OUT/bench-flight.json" \
        --md "$OUT/BENCH-FLIGHT.md" 2>&1 | quiet > "$OUT/bench-flight.log" ;;
    render)
      timeout ${T_RENDER:-420} $B bench --sections render ${BENCH_ARGS:-} --out "$OUT/bench-render.json" \
        --md "$OUT/BENCH-RENDER.md" 2>&1 | quiet > "$OUT/bench-render.log" ;;
    queries)
      timeout ${T_QUERIES:-200} $B bench --sections queries ${QUERY_ARGS:-} --out "$OUT/bench-queries.json" \
        --md "$OUT/BENCH-QUERIES.md" 2>&1 | quiet > "$OUT/bench-queries.log" ;;
    tests)
      # TESTS: a shell pattern of binaries to run (default all), e.g. TESTS="*-compute *-fetch".
      t_end=$(( $(date +%s) + ${T_TESTS_TOTAL:-100000} ))
      # The patterns are read without globbing (a bare `*` must not expand against this directory).
      read -ra pats <<< "${TESTS:-*}"
      for t in $(for p in "${pats[@]}"; do (cd dist && ls test-$p 2>/dev/null); done | awk '!seen[$0]++'); do
        if [ "$(date +%s)" -ge "$t_end" ]; then echo "## not run (T_TESTS_TOTAL) dist/$t"; continue; fi
        echo "## dist/$t"
        timeout ${T_TEST:-120} "dist/$t" --show-output 2>&1; echo "## exit $? dist/$t"
      done > "$OUT/tests.log" 2>&1
      grep -E '^## exit|^## not run|^test .*(ok|FAILED|ignored)$|^test result' "$OUT/tests.log" > "$OUT/tests-summary.txt" ;;
    kernels)
      $B scene --scene overview > /tmp/ov-bricks.toml
      sed 's/^bricks = true/bricks = false/' /tmp/ov-bricks.toml > /tmp/ov-thesis.toml
      for s in /tmp/ov-bricks.toml /tmp/ov-thesis.toml noinline; do
        o=-cl-nv-verbose; [ $s = noinline ] && { s=/tmp/ov-bricks.toml; o="$o -DTRACE_NOINLINE"; }
        echo "## $s $o"
        ISOTERRA_OCL_OPTIONS="$o" timeout 120 $B render --backend ocl --scene "$s" --size 3840x2160 \
          --out /tmp/k.png 2>&1 | grep -iE 'ptxas|registers|spill|stack|bytes|build log|error'
      done > "$OUT/kernels.txt" 2>&1 ;;
    variants)
      # V_VARIANTS (e.g. "both,bricks") with --variants-only: the walk rows alone, a quick A/B.
      A="--sections render --scenes overview --sizes 3840x2160 --frames ${V_FRAMES:-10} --warmup 2"
      [ -n "${V_VARIANTS:-}" ] && A="$A --variants $V_VARIANTS --variants-only"
      # Each row's SM clock is sampled while it runs (a Vulkan-only process may run at lower clocks).
      v() { local n=$1; shift; echo "## $n: $*"
            nvidia-smi --query-gpu=clocks.sm,clocks.mem,pstate --format=csv,noheader -lms 500 > "/tmp/clk-$n" &
            local smi=$!
            timeout 150 env "$@" $A --out "$OUT/v-$n.json" 2>&1 | grep -E 'bench: .*ms kernel|kernels: |refused'
            kill $smi; echo "   SM clock MHz (min/median/max of samples): $(cut -d' ' -f1 /tmp/clk-$n | sort -n \
              | awk '{a[NR]=$1} END {if (NR) print a[1], a[int((NR+1)/2)], a[NR]}')"; }
      # V_ROWS picks the rows (default all but the SPIR-V ones); wgsl/denorm/nobound compare wgpu's
      # own WGSL path with the SPIR-V float-controls path (render_wgpu::spirv) on wgpu alone.
      rows=" ${V_ROWS:-old new nocr wgpu-only rreg first} "
      has() { [[ $rows == *" $1 "* ]]; }
      {
        has old && [ -x dist/isoterra-old ] && v old X=1 dist/isoterra-old bench
        has new && v new X=1 $B bench
        has nocr && v nocr ISOTERRA_CR_DIVIDE=0 $B bench
        has wgpu-only && v wgpu-only X=1 $B bench --backends wgpu
        # A wgpu-only process without the OpenCL context the app holds on NVIDIA cards (idle clocks).
        has nohold && v nohold ISOTERRA_HOLD_CLOCKS=0 $B bench --backends wgpu
        has wgsl && v wgsl ISOTERRA_SPIRV=0 $B bench --backends wgpu
        has spirv && v spirv X=1 $B bench --backends wgpu
        has denorm && v denorm ISOTERRA_SPIRV=denorm $B bench --backends wgpu
        has nobound && v nobound ISOTERRA_SPIRV=nobound $B bench --backends wgpu
        # One copy of the traversal kept as a call (DontInline / noinline) against one per call site.
        has noinline && v noinline ISOTERRA_SPIRV=noinline $B bench --backends wgpu
        has oclnoinline && v oclnoinline ISOTERRA_OCL_OPTIONS=-DTRACE_NOINLINE $B bench --backends ocl
        if has rreg; then for r in ${V_RREG:-64 128}; do
          v rreg$r ISOTERRA_OCL_OPTIONS=-cl-nv-maxrregcount=$r $B bench --backends ocl; done; fi
        # Launch to first frame, the phases and OpenCL's program builds: cold, then warm program cache.
        if has first; then for b in ocl ocl wgpu; do echo "## first-frame $b"
          timeout 60 $B first-frame --backend $b 2>&1 | tail -2; done; fi
      } > "$OUT/variants.txt" 2>&1 ;;
    compare)
      for s in overview close-up birds-eye cave water; do
        echo "## $s"; timeout 120 $B compare --scene "$s" --size 1920x1080 --backends cpu,wgpu,ocl 2>&1 | quiet
      done > "$OUT/compare.txt" ;;
    accuracy)
      timeout ${T_ACCURACY:-300} $B accuracy --backends wgpu,ocl --chunks 12x12 --chunk-size 128 --size 768x768 \
        --frames 5 --out "$OUT/ACCURACY-GPU.md" 2>&1 | quiet | tail -5 > "$OUT/accuracy.log" ;;
    pictures)
      for s in overview docs/scenes/overview-light.toml docs/scenes/cave-light.toml; do
        n=$(basename "$s" .toml)
        timeout 120 $B render --backend wgpu --scene "$s" --size 1920x1080 --out "$OUT/$n.png" 2>&1 | quiet
      done > "$OUT/pictures.log" ;;
  esac
  echo "   rc=$? $(date -u +%T)" >> "$OUT/stages.txt"
done
# The device tool brings back at most 8 files from $OUT: everything but the pictures goes into one
# archive (the pictures stay as files so that they can be looked at directly).
( cd "$OUT" && find . -maxdepth 1 -type f ! -name '*.png' ! -name 'results.tgz' -printf '%P\n' \
    | tar czf results.tgz -T - && find . -maxdepth 1 -type f ! -name '*.png' ! -name 'results.tgz' -delete )
