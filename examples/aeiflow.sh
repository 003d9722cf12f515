#!/usr/bin/env bash
# Motion fields and occlusion timing from alternate exposures (tv-aeiflow):
# capture a short-long-short sequence of 001's square scene with tv-capture,
# estimate w1, w2 and the occlusion times, write the colour-coded flow and
# an interpolated slow-motion clip. Results under OUT (default aeiflow-out).
#
#   bash examples/aeiflow.sh [OUT]
#   SIZE=160x112 FRAMES=5 SLOWMO=8 bash examples/aeiflow.sh out     # smaller, faster
#
# Needs the installed package (make puts .venv/bin on PATH); no ../shared.
set -euo pipefail
out=${1:-aeiflow-out}
size=${SIZE:-320x225}
frames=${FRAMES:-5}        # odd: short, long, short, ... -> (FRAMES - 1) / 2 triples
slowmo=${SLOWMO:-8}        # interpolated frames per triple
preset=${PRESET:-balanced}
mkdir -p "$out"

echo "1. capture: the square scene, alternate program (6.02 ms short with gain, 39.65 ms long, Flea2 gaps)"
tv-capture --scene square --size "$size" --program alternate --dtype float32 \
    --frames "$frames" --read-noise 0.001 -o "$out/square_aei.tvf"
tv-info --frames --no-stats "$out/square_aei.tvf" | sed -n '6,12p'

echo
echo "2. estimate: w1, w2, s, forward and backward fields per triple; .flo and colour-coded PNGs"
tv-aeiflow "$out/square_aei.tvf" --preset "$preset" -o "$out/flow_%02d.npz" \
    --flo "$out/flow_%02d" --png "$out/flow_%02d.png" \
    --interpolate "$slowmo" --frames-output "$out/slowmo.tvf"

echo
echo "3. the slow-motion clip: $slowmo frames per triple (Eq. 9), as PNG stills and an MP4"
tv-info "$out/slowmo.tvf" | sed -n '1,3p'
tv-convert -i "$out/slowmo.tvf" --dtype uint8 --gamma srgb -o "$out/slowmo_png/frame_%03d.png"
tv-convert -i "$out/slowmo.tvf" --dtype uint8 --gamma srgb --fps 24 -o "$out/slowmo.mp4"

python - "$out" <<'PY'
import sys, glob, numpy as np
out = sys.argv[1]
for path in sorted(glob.glob(f"{out}/flow_*.npz")):
    d = np.load(path)
    f = d["forward"]
    print(f"{path}: forward median (dx, dy) = ({np.median(f[..., 0]):.2f}, {np.median(f[..., 1]):.2f}) px, "
          f"tau = {d['tau'][0]:.3f}, {d['tau'][1]:.3f}, s in [{d['s'].min():.2f}, {d['s'].max():.2f}]")
PY
echo "done: $out/flow_00.png (colour wheel: right red, down yellow), $out/slowmo.mp4"
