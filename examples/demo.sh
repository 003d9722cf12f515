#!/usr/bin/env bash
# make demo: the whole suite on the built-in synthetic camera; results and a report under demo-out/.
#
#   examples/demo.sh [OUT]          (default OUT: demo-out; make puts .venv/bin on PATH)
#
# Needs only the installed package (no ../shared). Every step is a plain shell pipeline you can copy;
# examples/demo_report.py then measures each result against the scenes' ground truth and writes
# OUT/report.md and OUT/index.html with the pictures side by side. Environment: SIZE (192x180),
# FRAMES (625: 1.25 s of the fan at 500 fps).
set -euo pipefail
out=${1:-demo-out}
size=${SIZE:-192x180}
frames=${FRAMES:-625}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out/png"
: > "$out/timings.tsv"
ffmpeg=$(python -c 'import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())')

now() { python -c 'import time; print(time.time())'; }
timed() {  # timed NAME COMMAND...: run it, append "NAME<TAB>seconds" to timings.tsv
    local name=$1 t0 t1
    shift
    t0=$(now)
    "$@"
    t1=$(now)
    python -c "import sys; print(f'{sys.argv[1]}\t{float(sys.argv[3]) - float(sys.argv[2]):.2f}')" "$name" "$t0" "$t1" \
        >> "$out/timings.tsv"
}
still() {  # still IN.tvf FRAME NAME: one frame as an sRGB 8-bit PNG
    tv-convert -q -i "$1" --frames "$2:$(($2 + 1))" --dtype uint8 --gamma srgb -o "$out/png/$3.png"
}

echo "1. tv-capture: the fan spinning up from rest to 20 rev/s in 1.2 s, at 500 fps, 1.9 ms exposures ($size)"
capture_fan() {
    tv-capture --scene fan --param rest=0.05 --param up=1.2 --size "$size" --fps 500 --exposure 1.9ms \
        --frames "$frames" --dtype uint16 -o "$out/fan500.tvf"
}
timed capture capture_fan
tv-info "$out/fan500.tvf" | sed -n '2,3p;9,11p'

echo
echo "2. tv-prefilter to 60 fps: point sampling, the full box (a 360-degree shutter), Mitchell-Netravali"
for k in point fullbox mitchell; do
    timed "prefilter $k" tv-prefilter -q -i "$out/fan500.tvf" --rate 60 --kernel "$k" -o "$out/fan60_$k.tvf"
    tv-convert -q -i "$out/fan60_$k.tvf" --dtype uint8 --gamma srgb -o "$out/fan60_$k.mp4"
    still "$out/fan60_$k.tvf" 62 "fan60_$k"
done
still "$out/fan500.tvf" 520 fan500

echo
echo "3. tv-fourier: dominant temporal frequency per pixel (W = 32, 50 Hz out) and the raw coefficients"
timed "fourier maxfreq" tv-fourier maxfreq -q -i "$out/fan500.tvf" -o "$out/fan_maxfreq.tvf"
tv-convert -q -i "$out/fan_maxfreq.tvf" --dtype uint8 -o "$out/fan_maxfreq.mp4"
tv-convert -q -i "$out/fan_maxfreq.tvf" --frames 50:51 --dtype uint8 -o "$out/png/fan_maxfreq.png"
timed "fourier spectrum" tv-fourier spectrum -q -i "$out/fan500.tvf" --bands 0-8 -o "$out/fan_spectrum.npz"

echo
echo "4. tv-codedsr: four cameras at 125 fps with the optimal 4-slot codes (and box, point), back to 500 fps"
tv-codedsr codes --n 4 -o "$out/codes4.json" 2>/dev/null | sed -n '1,5p'
for prog in coded box point; do
    if [ "$prog" = coded ]; then sampling=(--codes "$out/codes4.json"); else sampling=(--program "$prog" --cameras 4); fi
    tv-codedsr simulate -q -i "$out/fan500.tvf" "${sampling[@]}" --sigma 0.01 -o "$out/cams_$prog.tvf"
    timed "codedsr reconstruct $prog" tv-codedsr reconstruct -q -i "$out/cams_$prog.tvf" -o "$out/sr_$prog.tvf"
    still "$out/sr_$prog.tvf" 520 "sr_$prog"
done
tv-convert -q -i "$out/sr_coded.tvf" --dtype uint8 --gamma srgb --fps 50 -o "$out/sr_coded_slowmo.mp4"

echo
echo "5. tv-aeiflow: 001's square under short / long / short exposures (paper setup: no gaps)"
tv-capture --scene square --program alternate --short 1ms --long 33.33ms --gaps 0,0 --frames 3 \
    --dtype float32 -o "$out/square_aei.tvf"
timed "aeiflow" tv-aeiflow -q "$out/square_aei.tvf" -o "$out/square_flow.npz" --png "$out/png/square_flow.png" \
    --interpolate 8 --frames-output "$out/square_slowmo.tvf"
tv-convert -q -i "$out/square_slowmo.tvf" --dtype uint8 --gamma srgb --fps 12 -o "$out/square_slowmo.mp4"
tv-convert -q -i "$out/square_aei.tvf" --frames 1:2 --dtype uint8 --gamma srgb -o "$out/png/square_long.png"

echo
echo "6. tv-smear: a stop-motion shot at 24 fps (sharp poses) given the motion blur of a 180-degree shutter"
tv-capture --scene stopmotion --param fps=24 --size 320x240 --fps 24 --exposure 0.1ms --frames 24 \
    --dtype uint16 -o "$out/stopmotion.tvf"
timed "smear" tv-smear -q -i "$out/stopmotion.tvf" --shutter 0.5 -o "$out/stopmotion_smeared.tvf"
tv-convert -q -i "$out/stopmotion_smeared.tvf" --dtype uint8 --gamma srgb -o "$out/stopmotion_smeared.mp4"
still "$out/stopmotion.tvf" 12 stopmotion_sharp
still "$out/stopmotion_smeared.tvf" 12 stopmotion_smeared

echo
echo "7. the report: every result against the scenes' ground truth"
python "$here/demo_report.py" "$out"
echo
echo "Results are in $out/: open $out/index.html (or read $out/report.md)."
