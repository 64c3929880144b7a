# Sourced by tools/site-screenshots and tools/czml-screenshot: headless Chromium as both use it.
chromium=${CHROMIUM:-/usr/bin/chromium}
[ -x "$chromium" ] || { echo "$(basename "$0"): no Chromium at $chromium (apt-get install chromium)" >&2; exit 2; }
# off the network: a closed one refuses Chromium's background connections, many at each start
CHROMIUM_FLAGS=(--no-sandbox --disable-quic --no-first-run --disable-background-networking
  --disable-component-update --disable-sync --hide-scrollbars)

# png_small IN OUT [CROP_AND_SIZE]: IN as a palette PNG (a third of the size, no visible loss
# on these pages); CROP_AND_SIZE "l,t,r,b,w,h" crops and resizes first, with 64 colors
png_small() {
  .venv/bin/python - "$@" <<'PY'
import sys
from PIL import Image
image, colors = Image.open(sys.argv[1]).convert("RGB"), 256
if len(sys.argv) > 3:
    l, t, r, b, w, h = map(int, sys.argv[3].split(","))
    image, colors = image.crop((l, t, r, b)).resize((w, h)), 64
image.quantize(colors).save(sys.argv[2], optimize=True)
PY
}
