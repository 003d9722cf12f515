#!/usr/bin/env bash
# Temporal pre-filtering (paper 000, Sec. 3-4): one high-speed take, several
# kernels side by side, the least-squares optimal pre-filter for a linearly
# interpolating display, and a Bayer pipeline with demosaicing for display.
#
#   examples/prefilter.sh [OUT]        (default OUT: prefilter-out)
#
# Environment: SCENE (fan), SIZE (96x90), FRAMES (720), FPS (480), RATE (60).
# The default fan spins up through the whole wagon-wheel range in 1.25 s:
# compare point.mp4 (runs backwards) with mitchell.mp4 (does not).
set -euo pipefail
out=${1:-prefilter-out}
scene=${SCENE:-fan}
size=${SIZE:-96x90}
frames=${FRAMES:-720}
fps=${FPS:-480}
rate=${RATE:-60}
mkdir -p "$out"

echo "1. a live pipe: capture $scene at $fps fps (kept with tee) | Mitchell-Netravali pre-filter to $rate fps"
tv-capture --scene "$scene" --size "$size" --fps "$fps" --frames "$frames" --dtype uint16 \
    | tee "$out/hs.tvf" \
    | tv-prefilter --rate "$rate" --kernel mitchell -o "$out/mitchell.tvf"

echo "2. one pass per kernel from the same take (what a traditional camera does, and more)"
for k in point fullbox npr strobe:pulses=3,width=0.05; do
    name=${k%%:*}
    tv-prefilter -q -i "$out/hs.tvf" --rate "$rate" --kernel "$k" -o "$out/$name.tvf"
done

echo "3. the L2-optimal pre-filter for a linear-interpolating display (float32 keeps its negative lobes)"
tv-prefilter -q -i "$out/hs.tvf" --rate "$rate" --kernel optimal --display linear --dtype float32 \
    -o "$out/optimal_linear.tvf"
tv-prefilter --kernel optimal --display linear --print-kernel > "$out/optimal_linear.kernel.txt"
grep '^#' "$out/optimal_linear.kernel.txt"

echo "4. Bayer: filter the mosaic itself, then subtract a dark frame and demosaic at $rate fps"
# a dark frame: the same sensor with no light (zero-intensity grating), read noise only, 16 frames averaged
tv-capture --scene grating --param mean=0 --param amplitude=0 --size "$size" --fps "$fps" --frames 16 \
    --pixel-format bayer_rggb --dtype uint16 --read-noise 0.002 --noise-seed 7 -o "$out/dark.tvf"
colour=()
[ "$scene" = grating ] || colour=(--param color=true)  # the grating has no colour parameter
tv-capture --scene "$scene" "${colour[@]}" --size "$size" --fps "$fps" --frames "$frames" --pixel-format bayer_rggb \
    --dtype uint16 --read-noise 0.002 \
    | tv-prefilter -q --rate "$rate" --kernel mitchell --black-frame "$out/dark.tvf" --demosaic -o "$out/bayer_rgb.tvf"

echo "5. for viewing: sRGB-encoded MP4s (compare the wagon wheel in point.mp4 with mitchell.mp4)"
for name in point mitchell; do
    tv-convert -i "$out/$name.tvf" --dtype uint8 --gamma srgb -o "$out/$name.mp4"
done
tv-info --frames --no-stats "$out/mitchell.tvf" > "$out/mitchell.frames.txt"
head -n 12 "$out/mitchell.frames.txt"
