#!/usr/bin/env bash
# Image-based motion blur for stop motion (paper 003, Brostow and Essa): a
# stop-motion take has no motion blur; tv-smear tracks the puppets between
# frames and smears every moving pixel along its path for a virtual shutter.
#
#   examples/smear.sh [OUT]        (default OUT: smear-out)
#
# Environment: SIZE (320x240), FRAMES (24), MOTION (arc: puppets swinging on
# circles; or mixed, translate, rotate), STEP (16 px per frame), FFMPEG (the
# ffmpeg to use; default: imageio-ffmpeg's).
set -euo pipefail
out=${1:-smear-out}
size=${SIZE:-320x240}
frames=${FRAMES:-24}
motion=${MOTION:-arc}
step=${STEP:-16}
ffmpeg=${FFMPEG:-$(python -c 'import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())')}
mkdir -p "$out"
scene=(--scene stopmotion --param fps=24 --param color=true --param "motion=$motion" --param "step=$step")

echo "1. a live pipe: capture a stop-motion take at 24 fps (0.1 ms snapshots, kept with tee) | 180-degree shutter"
tv-capture "${scene[@]}" --size "$size" --fps 24 --exposure 0.1ms --frames "$frames" --pixel-format rgb \
    --dtype uint16 \
    | tee "$out/stills.tvf" \
    | tv-smear --shutter 0.5 -o "$out/smear.tvf"

echo "2. from the same take: spline loci (arcs) with a 270-degree shutter, and comet streaks"
tv-smear -q -i "$out/stills.tvf" --path spline --shutter 270deg -o "$out/spline.tvf"
tv-smear -q -i "$out/stills.tvf" --shutter 1 --weight comet:head=end,decay=4 -o "$out/comet.tvf"

echo "3. the paper's literal choices beside the defaults: the median plate, the plate behind moving pixels, Eq. 4"
echo "   on the moving image only (defaults: the mode plate, the neighbours' background, both matches checked)"
tv-smear -q -i "$out/stills.tvf" --shutter 0.5 --background median --fill plate --match moving \
    -o "$out/paper.tvf"

echo "4. for viewing: sRGB MP4s through ffmpeg, and PNG stills of frame 8"
for name in stills smear spline comet paper; do
    tv-convert -i "$out/$name.tvf" --dtype uint8 --gamma srgb --format y4m \
        | "$ffmpeg" -v error -y -f yuv4mpegpipe -i - -pix_fmt yuv420p "$out/$name.mp4"
    tv-convert -i "$out/$name.tvf" --frames 8 --dtype uint8 --gamma srgb -o "$out/$name.png"
done
tv-info --frames --no-stats "$out/spline.tvf" > "$out/spline.frames.txt"
head -n 8 "$out/spline.frames.txt"
