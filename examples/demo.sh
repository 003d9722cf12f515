#!/usr/bin/env bash
# make demo: the suite at work on synthetic input, results under demo-out/.
# Needs only the installed package (make puts .venv/bin on PATH); no ../shared.
set -euo pipefail
out=${1:-demo-out}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
ffmpeg=$(python -c 'import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())')

echo "1. ffmpeg's testsrc2 as a y4m pipe into tv-convert (native stream), then tv-info"
"$ffmpeg" -loglevel error -f lavfi -i testsrc2=size=320x240:rate=60 -frames:v 120 -pix_fmt gray \
    -f yuv4mpegpipe - | tv-convert -o "$out/testsrc2.tvf"
tv-info "$out/testsrc2.tvf" | tee "$out/testsrc2.info.txt"

echo
echo "2. a 500 fps, 1.9 ms-exposure moving grating made with three lines of numpy (.npz)"
python "$here/make_grating.py" "$out/grating.npz"
tv-info --frames "$out/grating.npz" > "$out/grating.frames.txt"
head -n 8 "$out/grating.frames.txt"
tv-info "$out/grating.npz" | tail -n 7

echo
echo "3. the same clip out again: MP4 for viewing, 16-bit PNG stills, y4m round trip through ffmpeg"
tv-convert -i "$out/grating.npz" --dtype uint8 --gamma srgb -o "$out/grating.mp4"
tv-convert -i "$out/grating.npz" --frames 0:4 -o "$out/grating_png/frame_%03d.png"
tv-convert -i "$out/grating.npz" -o - --format y4m \
    | "$ffmpeg" -loglevel error -f yuv4mpegpipe -i - -f yuv4mpegpipe -strict -1 - \
    | tv-info - > "$out/grating.ffmpeg-roundtrip.txt"
head -n 4 "$out/grating.ffmpeg-roundtrip.txt"

echo
echo "4. the synthetic camera: 001's square scene under alternate short/long exposures (Flea2 timing)"
tv-capture --scene square --program alternate --short 6.02ms --long 39.65ms --gaps 27.31ms,0.48ms \
    --frames 6 --read-noise 0.002 -o "$out/square_alternate.tvf"
tv-info --frames --no-stats "$out/square_alternate.tvf" | tee "$out/square_alternate.frames.txt" | sed -n '5,10p'
tv-convert -i "$out/square_alternate.tvf" --frames 0:2 --dtype uint8 --gamma srgb -o "$out/square_png/frame_%d.png"

cat > "$out/README.md" <<EOT
# tvtools demo

- \`testsrc2.tvf\`: 120 frames of ffmpeg's testsrc2 through a y4m pipe into the native stream; \`testsrc2.info.txt\` is what tv-info says of it.
- \`grating.npz\`: a 500 fps, 1.9 ms exposure, 16-bit moving grating made with numpy; \`grating.frames.txt\` lists every frame's exposure window.
- \`grating.mp4\`: the same clip, sRGB-encoded for viewing; \`grating_png/\`: its first four frames as 16-bit PNG.
- \`square_alternate.tvf\`: six frames of 001's square scene from tv-capture's synthetic camera, alternating 6.02 ms and 39.65 ms exposures with gain compensation; \`square_png/frame_0.png\` is a short frame, \`frame_1.png\` a long, motion-blurred one.
EOT
echo
echo "Results are in $out/ (start with $out/README.md)."
