#!/usr/bin/env bash
# A folder of camera RAW stills (DNG, KDC, NEF, CR2, ARW, ...) through
# tv-convert: black level subtracted, bilinear demosaic, written as a linear
# 16-bit TIFF (for further processing) and an sRGB-encoded 16-bit PNG (for
# viewing), with tv-info describing each file; then a contact sheet (PNG) and
# a one-still-per-second slideshow (MP4) of all of them.
#
#   examples/raw_stills.sh [OUT [RAW_FOLDER]]
#
# Defaults: OUT raw-stills-out, RAW_FOLDER ../shared/data/camera_raw (next to
# the repository). Environment: FFMPEG (default: imageio-ffmpeg's), THUMB
# (320x240: one cell of the contact sheet).
#
# Units: the TIFF holds linear raw code values with the black level
# subtracted per CFA site (its white level, white - black, is in the
# .tvmeta.json sidecar beside it; tv-convert keeps code values when the
# sample type does not change); the PNG holds (raw - black) / (white - black)
# through the sRGB curve, on 0..65535. For a unit-scaled linear image use
# --dtype float32 (TIFF, 0..1). No white balance or colour matrix is applied
# (the camera's are in the metadata that tv-info prints and in the sidecars).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${1:-raw-stills-out}
src=${2:-$here/../../shared/data/camera_raw}
FFMPEG=${FFMPEG:-$(python -c 'import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())')}
thumb=${THUMB:-320x240}
tw=${thumb%x*}
th=${thumb#*x}
mkdir -p "$out/thumbs"

shopt -s nullglob nocaseglob
raws=("$src"/*.{dng,kdc,nef,nrw,cr2,cr3,crw,arw,srf,sr2,raf,orf,rw2,pef,srw,erf,3fr,mos,iiq,x3f})
shopt -u nocaseglob
if [ ${#raws[@]} -eq 0 ]; then
    echo "raw_stills.sh: no RAW files in $src" >&2
    exit 2
fi

i=0
for f in "${raws[@]}"; do
    name=$(basename "${f%.*}")
    echo "== $name"
    # the header: size, CFA layout, black and white levels, camera, white balance, exposure
    tv-info --no-stats "$f" > "$out/$name.info.txt"
    sed -n '1,4p' "$out/$name.info.txt"
    # RAW -> linear 16-bit RGB TIFF: subtract the black level (per CFA site), demosaic (bilinear);
    # the white level (white - black) goes to the sidecar $name.linear.tvmeta.json
    tv-convert -q -i "$f" --black-level auto --demosaic --dtype uint16 -o "$out/$name.linear.tif"
    # linear TIFF -> sRGB 16-bit PNG: [0, white] (from the sidecar) onto 0..65535 through the sRGB curve
    tv-convert -q -i "$out/$name.linear.tif" --gamma srgb -o "$out/$name.png"
    # a thumbnail for the sheet: fit into THUMB, pad with black (ffmpeg reads the 16-bit PNG)
    "$FFMPEG" -nostdin -v error -y -i "$out/$name.png" \
        -vf "scale=$tw:$th:force_original_aspect_ratio=decrease,pad=$tw:$th:(ow-iw)/2:(oh-ih)/2" \
        -pix_fmt rgb24 "$out/thumbs/$(printf '%03d' "$i").png"
    i=$((i + 1))
done

echo "== contact sheet of $i stills: $out/contact.png, slideshow $out/contact.mp4"
cols=$(( i < 4 ? i : 4 ))
rows=$(( (i + cols - 1) / cols ))
"$FFMPEG" -nostdin -v error -y -framerate 1 -i "$out/thumbs/%03d.png" \
    -vf "tile=${cols}x${rows}:padding=4:color=gray" -frames:v 1 "$out/contact.png"
# the thumbnails as a stream: one still per second
tv-convert -q -i "$out/thumbs" --fps 1 -o "$out/contact.mp4"
tv-info --no-stats "$out/contact.mp4" | sed -n '1,3p'
ls -l "$out"
