#!/usr/bin/env bash
# Render an HTML report in headless Chromium and save a full-page screenshot, to check that it
# reads well in a browser (all figures load, nothing overflows).
#
#   apt-get install -y chromium          # once (Debian package)
#   strokelab demo --out demo && scripts/check_report_chromium.sh demo/results/report.html shot.png
#
# Exit status is non-zero when Chromium is missing, fails, or the screenshot is empty.
set -euo pipefail
report=${1:?usage: check_report_chromium.sh REPORT.html [OUT.png]}
shot=${2:-report.png}
browser=$(command -v chromium || command -v chromium-browser || true)
[ -n "$browser" ] || { echo "chromium not found (apt-get install chromium)" >&2; exit 2; }
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
"$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size=1200,9000 --screenshot="$shot" \
  "file://$(realpath "$report")" 2>/dev/null
[ -s "$shot" ] || { echo "no screenshot written" >&2; exit 1; }
echo "screenshot: $shot"
