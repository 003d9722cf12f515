#!/usr/bin/env bash
# Replay of real high-speed recordings as slower cameras (the `replay` driver
# sums sub-frames of the recording over each exposure of a program), then
# pre-filtering to 60 Hz and the Fourier camera's dominant frequency.
#
#   examples/replay_highspeed.sh [OUT [HIGHSPEED_FOLDER]]
#
# Defaults: OUT replay-out, HIGHSPEED_FOLDER ../shared/data/highspeed_video
# (next to the repository; its SOURCE.md says where the clips come from).
# Environment: CAMERA_FRAMES (300: how many of camera.mp4's 1001 frames).
#
# The real capture rates (the MP4 containers say 29.97 fps: that is only the
# playback rate):
#   mit_vidmag/guitar.mp4  600 fps, 300 frames = 0.5 s, 432x192. Its strings
#                          ring at their fundamentals: low E 82.4 Hz, A 110 Hz
#                          (SOURCE.md: per-pixel FFT peaks at 80 and 108 Hz).
#   mit_vidmag/camera.mp4  300 fps, 1001 frames = 3.3 s, 512x384 (the rate of
#                          the authors' own script; no physical check).
#   photron_mraw/*.cih     recorded at 15000 fps, saved every 100th frame:
#                          150 fps effective, 65 us exposures. The .cih
#                          header carries this: no rate needs to be given.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${1:-replay-out}
src=${2:-$here/../../shared/data/highspeed_video}
cam_frames=${CAMERA_FRAMES:-300}
mkdir -p "$out"
guitar=$src/mit_vidmag/guitar.mp4

echo "1. guitar.mp4 re-timed to its real 600 fps (every frame is one 1/600 s sub-frame)"
# (kept as a file for the steps below; step 2 shows the one-step form, --source-fps)
tv-convert -q -i "$guitar" --fps 600 -o "$out/guitar600.tvf"
tv-info --no-stats "$out/guitar600.tvf" | sed -n '1,3p;7,8p'

echo "2. a 300 fps camera with a continuous (box, 100 % duty cycle) exposure: each frame sums 2 sub-frames"
tv-capture -q --driver replay --source "$guitar" --source-fps 600 --fps 300 -o "$out/guitar_box300.tvf"

echo "3. an alternating camera: 5 ms short, 25 ms long, 5 ms gap after the short (all multiples of 1/600 s)"
tv-capture -q --driver replay --source "$out/guitar600.tvf" --program alternate --short 5ms --long 25ms \
    --gaps 5ms,0ms -o "$out/guitar_alternate.tvf"
tv-info --no-stats "$out/guitar_alternate.tvf" | grep -E '^(frames|exposure|gains):'

echo "4. four coded cameras (002's N = 4 codes, 20 ms frame time: 5 ms slots), then 200 fps reconstructed"
tv-capture -q --driver replay --source "$out/guitar600.tvf" --program coded --codes 0011,0101,1001,1110 \
    --frame-time 20ms --dtype float32 -o "$out/guitar_coded.tvf"
tv-codedsr -q reconstruct -i "$out/guitar_coded.tvf" -o "$out/guitar_coded_sr.tvf"
tv-info --no-stats "$out/guitar_coded_sr.tvf" | sed -n '3p;7,8p'

echo "5. pre-filter the 600 fps recording to 60 Hz (Mitchell-Netravali, in linear light), for viewing"
tv-prefilter -q -i "$out/guitar600.tvf" --rate 60 --kernel mitchell \
    | tv-convert -q --dtype uint8 -o "$out/guitar60.mp4"

echo "6. the dominant frequency of the 300 fps box camera: 100-frame windows (3 Hz bins), bands 20-45"
echo "   (60-135 Hz, around the strings' fundamentals), every 10 frames"
tv-fourier maxfreq -q -i "$out/guitar_box300.tvf" --window 100 --hop 10 --bands 20-45 -o "$out/guitar_maxfreq.npz"
tv-fourier maxfreq -q -i "$out/guitar_box300.tvf" --window 100 --hop 1000 --bands 20-45 \
    | tv-convert -q --dtype uint8 --gamma srgb -o "$out/guitar_maxfreq.png"
python - "$out/guitar_maxfreq.npz" <<'EOT'
import sys
import numpy as np
z = np.load(sys.argv[1])
band, rms = z["band"], z["rms"]  # (windows, H, W): dominant band, AC RMS
strong = (rms >= np.quantile(rms, 0.995, axis=(1, 2), keepdims=True)) & (band >= 0)
f = z["frequency_hz"][np.searchsorted(z["bands"], band[strong])]
vals, counts = np.unique(f, return_counts=True)
top = vals[np.argsort(-counts)[:3]]
print("   the 0.5 % strongest pixels ring at (most common first): " + ", ".join(f"{v:g} Hz" for v in top)
      + "  (low E 82.4 Hz, A 110 Hz)")
EOT

echo "7. camera.mp4 at its real 300 fps, first $cam_frames frames, as a 100 fps box camera, then 60 Hz"
tv-convert -q -i "$src/mit_vidmag/camera.mp4" --fps 300 --frames "0:$cam_frames" \
    | tv-capture -q --driver replay --source - --fps 100 \
    | tv-prefilter -q --rate 60 --kernel mitchell \
    | tv-convert -q --dtype uint8 -o "$out/camera60.mp4"
tv-info --no-stats "$out/camera60.mp4" | sed -n '1,3p'

echo "8. the Photron recording: its rate comes from the .cih (no --fps needed); replayed as a 30 fps camera"
echo "   (each frame sums 5 saved frames, each standing for its 6.67 ms period)"
tv-info --no-stats "$src/photron_mraw/data_showcase.cih" | grep -E '^(rate|exposure|gaps):'
tv-capture -q --driver replay --source "$src/photron_mraw/data_showcase.cih" --fps 30 -o "$out/photron30.tvf"
tv-convert -q -i "$out/photron30.tvf" --dtype uint8 -o "$out/photron30.mp4"
ls -l "$out"
