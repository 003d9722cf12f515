#!/usr/bin/env bash
# Coded temporal super-resolution (paper 002) on a synthetic fan:
#   1. the best N = 4 codes (exhaustive search),
#   2. a 480 fps ground-truth stream of a spinning fan (the sim camera),
#   3. four 120 fps cameras simulated from it -- coded, box and point sampling,
#      Gaussian noise sigma on each camera frame (the paper's u = C s + n),
#   4. each set reconstructed to 480 fps, and the error of each against the truth.
# Usage: examples/codedsr.sh [OUT] ; SIZE=WxH FRAMES=N SIGMA=S override the defaults.
# Needs only the installed package (make puts .venv/bin on PATH).
set -euo pipefail
out=${1:-codedsr-out}
size=${SIZE:-96x80}
frames=${FRAMES:-96}
sigma=${SIGMA:-0.02}
mkdir -p "$out"

echo "1. codes"
tv-codedsr codes --n 4 -o "$out/codes4.json"

echo
echo "2. ground truth: fan, $size, 480 fps, $frames frames (spinning up from rest)"
tv-capture --scene fan --param rest=0 --param up=0.1 --param rps=5 --size "$size" --fps 480 \
    --dtype float32 --frames "$frames" -q -o "$out/truth.tvf"

echo
echo "3.-4. simulate four cameras (sigma = $sigma) and reconstruct"
tv-codedsr simulate -i "$out/truth.tvf" --codes "$out/codes4.json" --sigma "$sigma" -o "$out/coded_cams.tvf"
tv-codedsr reconstruct -i "$out/coded_cams.tvf" -o "$out/coded_sr.tvf"
# box: each camera open the whole frame time, staggered by T/4 (002 Fig. 1, middle); not frame
# independent, so a sliding-window least-squares solve: without regularisation (as in 002) and with
tv-codedsr simulate -i "$out/truth.tvf" --program box --cameras 4 --sigma "$sigma" -o "$out/box_cams.tvf"
tv-codedsr reconstruct -i "$out/box_cams.tvf" --lambda 0 -q -o "$out/box0_sr.tvf"
tv-codedsr reconstruct -i "$out/box_cams.tvf" -o "$out/box_sr.tvf"
# point: each camera open for one sub-frame only (plain interleaving, no light gain)
tv-codedsr simulate -i "$out/truth.tvf" --program point --cameras 4 --sigma "$sigma" \
    | tv-codedsr reconstruct -o "$out/point_sr.tvf"

echo
python - "$out" "$sigma" <<'EOF'
import sys, numpy as np
from tvtools.frames import read_all
out, sigma = sys.argv[1], float(sys.argv[2])
_, truth, _ = read_all(f"{out}/truth.tvf")
print("box0: box without regularisation (lambda 0); box: lambda 0.05")
print(f"{'sampling':8} {'frames':>6} {'MSE':>10} {'vs coded':>9}   (sigma^2 F for coded: {sigma**2 * 25 / 36:.3g})")
res = {}
for name in ("coded", "box0", "box", "point"):
    h, sr, _ = read_all(f"{out}/{name}_sr.tvf")
    res[name] = (len(sr), float(np.mean((sr.astype(np.float64) - truth[:len(sr)]) ** 2)))
for name, (n, mse) in res.items():
    print(f"{name:8} {n:>6} {mse:>10.3g} {mse / res['coded'][1]:>8.2f}x")
with open(f"{out}/mse.txt", "w") as f:
    for name, (n, mse) in res.items():
        f.write(f"{name} {n} {mse}\n")
EOF
tv-convert -i "$out/coded_sr.tvf" --frames 8:12 --dtype uint8 --gamma srgb -q -o "$out/coded_png/frame_%03d.png"
tv-convert -i "$out/box_sr.tvf" --frames 8:12 --dtype uint8 --gamma srgb -q -o "$out/box_png/frame_%03d.png"
echo
echo "Results are in $out/ (mse.txt; coded_png/ and box_png/ show four reconstructed frames)."
