#!/usr/bin/env bash
# Opens report.html of the replayed study (specs/sugarcane_replay.calib, recorded backend:
# seconds), of a small campaign with a verification (.ci/browser-small.calib, an awk
# "simulator") and of the quickstart (specs/quickstart.calib, built-in engine: minutes, with
# its piles) in headless Chromium; fails on a console message, a missing image, a figure
# without its plot, or a layout wider than the page; keeps a screenshot of each page.
#
# Chromium comes from the distribution's packages (apt-get install chromium), as LIGGGHTS
# does in .ci/install-liggghts.sh; where it cannot be installed (no apt-get, not root, no
# network) this says so and exits 0.
#
#   .ci/browser-check.sh [SHOTS_DIR]    screenshots to SHOTS_DIR (default target/browser-check)
set -u
cd "$(dirname "$0")/.."
shots="${1:-target/browser-check}"

browser=""
for b in chromium chromium-browser google-chrome; do
  command -v "$b" >/dev/null 2>&1 && { browser="$b"; break; }
done
if [ -z "$browser" ]; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ]; then
    echo "browser-check: apt-get install chromium"
    export DEBIAN_FRONTEND=noninteractive
    if apt-get install -y --no-install-recommends chromium fonts-dejavu-core >/tmp/install-chromium.log 2>&1 \
       || { apt-get update >>/tmp/install-chromium.log 2>&1 \
            && apt-get install -y --no-install-recommends chromium fonts-dejavu-core >>/tmp/install-chromium.log 2>&1; }; then
      browser=chromium
    fi
  fi
fi
if [ -z "$browser" ]; then
  echo "browser-check: no Chromium and it cannot be installed here (see /tmp/install-chromium.log);" \
       "the reports were not opened in a browser"
  exit 0
fi

set -e
cargo build --release --locked --quiet
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$shots"
flags=(--headless --no-sandbox --disable-gpu --hide-scrollbars --allow-file-access-from-files)
fail=0
for case in replay:specs/sugarcane_replay.calib small:.ci/browser-small.calib quickstart:specs/quickstart.calib; do
  name="${case%%:*}"
  spec="${case#*:}"
  out="$work/$name"
  target/release/calib run "$spec" --out "$out" --store "$work/$name-store" -q
  cp .ci/browser-check.html "$out/browser-check.html"
  timeout 120 "$browser" "${flags[@]}" --enable-logging=stderr --v=0 --virtual-time-budget=10000 \
    --dump-dom "file://$out/browser-check.html" >"$work/$name.dom" 2>"$work/$name.log" || true
  title="$(grep -o '<title>[^<]*</title>' "$work/$name.dom" | head -n1 | sed 's/<[^>]*>//g')"
  console="$(grep -F 'CONSOLE' "$work/$name.log" || true)"
  timeout 120 "$browser" "${flags[@]}" --window-size=1100,2400 \
    --screenshot="$shots/report-$name.png" "file://$out/report.html" >/dev/null 2>&1 || true
  echo "browser-check: $name: $title; screenshot $shots/report-$name.png"
  case "$title" in
    "CHECK OK"*) ;;
    *) fail=1 ;;
  esac
  if [ -n "$console" ]; then
    echo "browser-check: $name: console messages:"; echo "$console"; fail=1
  fi
  [ -s "$shots/report-$name.png" ] || { echo "browser-check: $name: no screenshot"; fail=1; }
done
exit "$fail"
