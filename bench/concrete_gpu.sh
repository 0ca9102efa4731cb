#!/usr/bin/env bash
# The 100 mm graded-concrete cases on one GPU: wall time, simulated time reached and peak GPU memory
# of each run (on the GPU machine, from the project root):
#   SPEC=path/to/concrete100_seed1.csv bash bench/concrete_gpu.sh [OUTDIR]
# SPEC is the packing written by `python -m dempore_warp specimen configs/concrete_100mm_uniaxial.yaml
# --out FILE` (the same for the three configs; without it each run generates its own, ~100 s on one
# core). Each case runs under its own wall limit (LIMIT_<case>, s); a run past it gets SIGINT, stops as
# "interrupted" and writes what it computed, so its summary says how far it got. GPU memory is
# nvidia-smi's memory.used sampled every 0.2 s (it includes the CUDA context, ~0.5 GiB).
# STAGES="uniaxial sorptivity" runs a few only; EXTRA="--set flow.dt_max=20" adds overrides.
set -uo pipefail
out=${1:-${OUT:-/tmp/concrete_gpu}}
mkdir -p "$out"
export OPENBLAS_NUM_THREADS=1
spec=()
[ -n "${SPEC:-}" ] && spec=(--set "specimen.file=$SPEC")
nvidia-smi --query-gpu=name,memory.total --format=csv > "$out/gpu.txt" 2>&1; cat "$out/gpu.txt"
run_case() {  # case name, wall limit (s)
  local name=$1 limit=$2
  [ -n "${STAGES:-}" ] && [[ " $STAGES " != *" $name "* ]] && return 0
  nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 200 > "$out/$name.mem" 2>/dev/null &
  local watch=$!
  local t0=$(date +%s%N)
  timeout -s INT -k 30 "$limit" python3 -m dempore_warp run "configs/concrete_100mm_$name.yaml" \
    "${spec[@]}" --set output.vtk=false ${EXTRA:-} --out "$out/$name" > "$out/$name.log" 2>&1
  local rc=$?
  local t1=$(date +%s%N)
  kill $watch 2>/dev/null; wait $watch 2>/dev/null
  local peak=$(sort -n "$out/$name.mem" | tail -n 1)
  grep -v "^Warp\|^Module\|^  \[\|sample [0-9]*/" "$out/$name.log" | tail -n 8
  printf "== %s rc=%s wall %d s, peak GPU memory.used %s MiB\n" "$name" "$rc" "$(( (t1 - t0) / 1000000000 ))" "$peak" \
    | tee -a "$out/table.txt"
}
run_case uniaxial "${LIMIT_uniaxial:-240}"
run_case sorptivity "${LIMIT_sorptivity:-540}"
run_case capillary "${LIMIT_capillary:-540}"
