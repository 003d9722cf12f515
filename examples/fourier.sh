#!/usr/bin/env bash
# The Fourier camera (paper 000, Sec. 5) on synthetic input: a motion-only
# video (the DC band removed), a motion-boosted video (low bands amplified,
# "a video equaliser"), the 3x3 band-power mosaic (Fig. 5.1), the
# colour-coded dominant frequency (Fig. 5.2) and the raw spectrum for numpy.
#
#   examples/fourier.sh [OUT]          (default OUT: fourier-out)
#
# Environment: SIZE (128x120), FRAMES (400), FPS (500). The fan spins up
# from rest, so its energy climbs the bands as the clip goes on.
set -euo pipefail
out=${1:-fourier-out}
size=${SIZE:-128x120}
frames=${FRAMES:-400}
fps=${FPS:-500}
mkdir -p "$out"

echo "1. capture a fan spinning up at $fps fps, 1.9 ms exposures (kept with tee), band mosaic at 50 Hz on the fly"
tv-capture --scene fan --param rest=0.02 --param up=1 --size "$size" --fps "$fps" --frames "$frames" \
    --exposure 1.9ms --dtype uint16 \
    | tee "$out/fan.tvf" \
    | tv-fourier power --mosaic --log --decades 5 -o "$out/bands.tvf"

echo "2. motion only: remove the DC band, invert at the input rate (overlap-add), magnitudes x4"
tv-fourier edit -i "$out/fan.tvf" --gain 0=0 --gain 1-16=4 --abs --at input --taper hann -o "$out/motion.tvf"

echo "3. motion boosted: bands 1-3 x2.5, band 8 x0.5, one frame per window at 50 Hz"
tv-fourier edit -i "$out/fan.tvf" --gain 1-3=2.5 --gain 8=0.5 -o "$out/boosted.tvf"

echo "4. dominant frequency, colour-coded with a legend; pixels below 1% RMS are static (black)"
tv-fourier maxfreq -i "$out/fan.tvf" --threshold 0.01 -o "$out/maxfreq.tvf"

echo "5. the complex coefficients of bands 0-8 for numpy"
tv-fourier spectrum -i "$out/fan.tvf" --bands 0-8 -o "$out/spectrum.npz"
python - "$out/spectrum.npz" <<'EOT'
import sys
import numpy as np
z = np.load(sys.argv[1])
c = z["coefficients"]
print(f"   coefficients {c.shape} {c.dtype}; bands at {', '.join(f'{f:g}' for f in z['frequency_hz'])} Hz")
p = (np.abs(c[:, 1:]) ** 2).sum(axis=(2, 3))  # AC power per band, per window
mean_band = (p * np.arange(1, c.shape[1])).sum(axis=1) / np.maximum(p.sum(axis=1), 1e-30)
print("   power-weighted mean AC band, first -> last window: %.2f -> %.2f" % (mean_band[0], mean_band[-1]))
EOT

echo "6. videos to look at"
for name in bands motion boosted maxfreq; do
    tv-convert -i "$out/$name.tvf" --dtype uint8 --gamma srgb -o "$out/$name.mp4"
done
ls -l "$out"
