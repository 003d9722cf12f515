#!/usr/bin/env bash
# Our tools between two ffmpegs: ffmpeg decodes (a lavfi source or any clip) to
# YUV4MPEG2 on a pipe, tv-prefilter resamples it in time, ffmpeg encodes the
# result. Then the same frames the "tvf route" (tv-convert keeps them with
# per-frame metadata, tv-fourier maps the dominant frequency to a PNG), and
# what y4m can and cannot carry. (In pipelines under `set -o pipefail`, end them
# with a command that reads all its input: `head` or `grep -m1` closing the pipe
# early makes the writer exit 141.)
#
#   examples/ffmpeg_pipeline.sh [OUT [CLIP]]       (default OUT: ffmpeg-pipeline-out)
#
# Without CLIP the input is a synthetic wheel made by ffmpeg's geq filter: six
# spokes, every pixel varying at 55 Hz, sampled at 480 frames/s. 55 Hz is
# above the 30 Hz Nyquist limit of 60 frames/s: point sampling (point.mp4)
# shows the wagon-wheel effect (a wheel turning slowly backwards, 55 - 60 =
# -5 Hz), the Mitchell-Netravali pre-filter (mitchell.mp4) blurs it to grey.
# With CLIP, give its real capture rate in CLIP_FPS when the container only
# says the playback rate (a high-speed clip stored at 29.97 fps):
#   CLIP_FPS=600 examples/ffmpeg_pipeline.sh out ../shared/data/highspeed_video/mit_vidmag/guitar.mp4
#
# Environment: FFMPEG (default: the ffmpeg that imageio-ffmpeg ships), SIZE
# (160x120), FPS (480), FRAMES (240), RATE (60), CLIP_FPS.
#
# What y4m carries (tvtools/frames/y4m.py): size, rate (the F tag), mono or
# 4:2:0/4:4:4 samples. Not the exposure windows, gains or tags: a reader of
# ffmpeg's y4m assumes each exposure is the whole frame period and the
# transfer curve bt709. `tv-convert --y4m-meta` adds our header and frame
# metadata as X parameters that tvtools readers restore exactly (ffmpeg
# refuses such streams: use it between our tools only).
set -euo pipefail
out=${1:-ffmpeg-pipeline-out}
clip=${2:-}
FFMPEG=${FFMPEG:-$(python -c 'import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())')}
size=${SIZE:-160x120}
fps=${FPS:-480}
frames=${FRAMES:-240}
rate=${RATE:-60}
mkdir -p "$out"

# the high-speed source as y4m on stdout (grey, full range: codes pass through bit-exact)
source_y4m() {
    if [ -n "$clip" ]; then
        # -r before -i re-times the input (every frame kept, none duplicated)
        "$FFMPEG" -nostdin -v error ${CLIP_FPS:+-r "$CLIP_FPS"} -i "$clip" -frames:v "$frames" \
            -pix_fmt gray -f yuv4mpegpipe -
    else
        local w=${size%x*} h=${size#*x}
        "$FFMPEG" -nostdin -v error -f lavfi \
            -i "nullsrc=s=$size:r=$fps,format=gray,geq=lum='128+100*sin(6*atan2(Y-($h-1)/2\,X-($w-1)/2)-2*PI*55*T)'" \
            -frames:v "$frames" -f yuv4mpegpipe -
    fi
}

# H.264 in yuv420p plays everywhere (even sizes needed: pad odd ones)
encode_mp4() {
    "$FFMPEG" -nostdin -v error -y -f yuv4mpegpipe -i - -vf "pad=ceil(iw/2)*2:ceil(ih/2)*2" \
        -c:v libx264 -pix_fmt yuv420p -crf 18 "$1"
}

echo "1. ffmpeg | tv-prefilter --kernel mitchell | ffmpeg: $rate frames/s in $out/mitchell.mp4"
source_y4m | tv-prefilter -q --rate "$rate" --kernel mitchell --format y4m -o - | encode_mp4 "$out/mitchell.mp4"

echo "2. the same with point sampling (what a camera with a very short exposure gives): $out/point.mp4"
source_y4m | tv-prefilter -q --rate "$rate" --kernel point --format y4m -o - | encode_mp4 "$out/point.mp4"

echo "3. the tvf route: keep the high-speed frames with their timing (tv-convert reads ffmpeg's y4m)"
source_y4m | tv-convert -q -o "$out/hs.tvf"
tv-info --no-stats "$out/hs.tvf" | sed -n '1,3p;6,8p'

echo "4. the dominant temporal frequency per pixel, colour-coded with a legend (one window of 96 frames:"
echo "   bins of FPS/96 Hz), as a PNG; the same as numbers in $out/maxfreq.npz"
tv-fourier maxfreq -q -i "$out/hs.tvf" --window 96 --hop 100000 --bands 1-24 \
    | tv-convert -q --dtype uint8 --gamma srgb -o "$out/maxfreq.png"
tv-fourier maxfreq -q -i "$out/hs.tvf" --window 96 --hop 100000 --bands 1-24 -o "$out/maxfreq.npz"
python - "$out/maxfreq.npz" <<'EOT'
import sys
import numpy as np
z = np.load(sys.argv[1])
band = z["band"][0]
moving = band >= 0
f = z["frequency_hz"][np.searchsorted(z["bands"], band[moving])]
vals, counts = np.unique(f, return_counts=True)
print(f"   {moving.mean():.0%} of the pixels move; most common dominant frequency {vals[np.argmax(counts)]:g} Hz")
EOT

echo "5. y4m loses our metadata; --y4m-meta keeps it (for tvtools readers only)"
tv-prefilter -q -i "$out/hs.tvf" --rate "$rate" --kernel mitchell -o "$out/mitchell.tvf"
tv-convert -q -i "$out/mitchell.tvf" -o "$out/mitchell_plain.y4m"
tv-convert -q -i "$out/mitchell.tvf" --y4m-meta -o "$out/mitchell_meta.y4m"
echo "   plain y4m, frame 1 (times re-derived from F, exposure = one period):"
tv-info --frames --no-stats "$out/mitchell_plain.y4m" | awk '$1 == "1"'
echo "   --y4m-meta, frame 1 (the kernel's support and its tags survive):"
tv-info --frames --no-stats "$out/mitchell_meta.y4m" | awk '$1 == "1"'
ls -l "$out"
