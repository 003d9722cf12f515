# Batch processing of a folder of high-speed clips, one job per clip and output.
#
#   make -j8 -C examples/batch IN=/data/takes OUT=/data/takes-out
#
# For every IN/NAME.tvf (any format tvtools reads works the same way: set EXT,
# e.g. EXT=y4m or EXT=mp4 with FPS=600 for clips whose container lies about the
# capture rate) it makes
#
#   OUT/NAME.$(RATE)hz.mp4     pre-filtered to RATE frames/s (KERNEL), sRGB-encoded for viewing
#   OUT/NAME.maxfreq.png       the dominant temporal frequency per pixel (first WINDOW frames)
#   OUT/NAME.info.json         tv-info --json of the clip
#   OUT/summary.tsv            one line per clip: frames, rate, size, duration, outputs
#
# Pattern rules make each output depend on its own clip only: `make -j8` runs the
# clips (and the outputs of one clip) in parallel, and a second `make` re-runs only
# what a changed (newer) clip needs, plus the summary. `make -n` shows what would
# run. Outputs are written under a temporary name and renamed when complete, so
# an interrupted run leaves no truncated output that looks up to date.
# See README.md here for GNU parallel across machines and Slurm array jobs.

IN      ?= clips
OUT     ?= batch-out
EXT     ?= tvf
RATE    ?= 60
KERNEL  ?= mitchell
WINDOW  ?= 32
FPS     ?=
# the tools: installed console scripts on PATH (override, e.g. TV=/opt/tvtools/bin/)
TV      ?=
PYTHON  ?= python

SHELL       := bash
.SHELLFLAGS := -euo pipefail -c
.DELETE_ON_ERROR:
.SUFFIXES:

CLIPS   := $(sort $(wildcard $(IN)/*.$(EXT)))
NAMES   := $(patsubst $(IN)/%.$(EXT),%,$(CLIPS))
VIDEOS  := $(NAMES:%=$(OUT)/%.$(RATE)hz.mp4)
MAXFREQ := $(NAMES:%=$(OUT)/%.maxfreq.png)
INFOS   := $(NAMES:%=$(OUT)/%.info.json)
RETIME  := $(if $(FPS),--fps $(FPS))

.PHONY: all videos maxfreq info clean list
all: $(OUT)/summary.tsv

videos: $(VIDEOS)
maxfreq: $(MAXFREQ)
info: $(INFOS)

list:
	@printf '%s\n' $(NAMES)

$(OUT):
	mkdir -p $@

# NAME.tvf -> NAME.60hz.mp4: the pre-filter in linear light, then 8-bit sRGB for the player
$(OUT)/%.$(RATE)hz.mp4: $(IN)/%.$(EXT) | $(OUT)
	$(TV)tv-convert -q -i $< $(RETIME) \
	  | $(TV)tv-prefilter -q --rate $(RATE) --kernel $(KERNEL) \
	  | $(TV)tv-convert -q --dtype uint8 --gamma srgb -o $(@:.mp4=.part.mp4)
	mv $(@:.mp4=.part.mp4) $@

# NAME.tvf -> NAME.maxfreq.png: one DFT window of WINDOW frames (the hop is larger than any clip)
$(OUT)/%.maxfreq.png: $(IN)/%.$(EXT) | $(OUT)
	$(TV)tv-convert -q -i $< $(RETIME) \
	  | $(TV)tv-fourier maxfreq -q --window $(WINDOW) --hop 100000000 \
	  | $(TV)tv-convert -q --dtype uint8 --gamma srgb -o $(@:.png=.part.png)
	mv $(@:.png=.part.tvmeta.json) $(@:.png=.tvmeta.json)
	mv $(@:.png=.part.png) $@

$(OUT)/%.info.json: $(IN)/%.$(EXT) | $(OUT)
	$(TV)tv-convert -q -i $< $(RETIME) | $(TV)tv-info -q --json --no-stats > $@.part
	mv $@.part $@

# the summary needs every clip's outputs; it is rebuilt when any of them changed
$(OUT)/summary.tsv: $(INFOS) $(VIDEOS) $(MAXFREQ) | $(OUT)
	$(PYTHON) -c "$$SUMMARY_PY" $(RATE) $(INFOS) > $@.part
	mv $@.part $@

define SUMMARY_PY
import json, pathlib, sys
rate = sys.argv[1]
print("clip", "frames", "fps", "size", "duration_s", "video", "maxfreq", sep="\t")
for p in map(pathlib.Path, sys.argv[2:]):
    d = json.loads(p.read_text())
    h, s = d["header"], d["summary"]
    name = p.name[: -len(".info.json")]
    period = 1 / s["measured_fps"] if s.get("measured_fps") else 0.0
    duration = s["t_last"] - s["t_first"] + period if s["frames"] else 0.0
    print(name, s["frames"], h["fps"], "%dx%d" % (h["width"], h["height"]), "%.6g" % duration,
          name + "." + rate + "hz.mp4", name + ".maxfreq.png", sep="\t")
endef
export SUMMARY_PY

clean:
	rm -f $(VIDEOS) $(MAXFREQ) $(MAXFREQ:.png=.tvmeta.json) $(INFOS) $(OUT)/summary.tsv $(wildcard $(OUT)/*.part*)
