#!/usr/bin/env bash
# After ../shared/gpu/stage-warp.sh: add Warp's CPU compiler (warp-clang.so, which the staging
# drops) to .gpu/b as an xz copy (~19 MB; .gpu/b stays under 64 MiB), and make .gpu/b/install.sh
# unpack it, so that device: cpu works on the GPU machine too (bench/gpu_all.sh cpu_ratio,
# PAPER_CPU=1). Run from the project root with the project's venv active.
set -euo pipefail
[ -f .gpu/b/install.sh ] || { echo "run ../shared/gpu/stage-warp.sh first" >&2; exit 1; }
so=$(python3 -c "import os, warp; print(os.path.join(os.path.dirname(warp.__file__), 'bin', 'warp-clang.so'))")
[ -f .gpu/b/warp-clang.so.xz ] || xz -T0 -9 -c "$so" > .gpu/b/warp-clang.so.xz
if ! grep -q warp-clang .gpu/b/install.sh; then
  python3 - <<'PY'
p = ".gpu/b/install.sh"
s = open(p).read()
unpack = ("if [ -f .gpu/b/warp-clang.so.xz ] && [ ! -f /tmp/site/warp/bin/warp-clang.so ]; then\n"
          "  python3 -c \"import lzma, shutil; shutil.copyfileobj(lzma.open('.gpu/b/warp-clang.so.xz'), "
          "open('/tmp/site/warp/bin/warp-clang.so', 'wb'))\"\nfi\n")
s = s.replace("export PYTHONPATH=", unpack + "export PYTHONPATH=", 1)
open(p, "w").write(s)
PY
fi
du -sh .gpu/b
