#!/usr/bin/env bash
# Renders `sol report RUN_DIR` in headless Chromium and saves a full-page screenshot, to check
# that the page and every chart actually draw in a real browser (issue 13, item 6).
#
#   tools/report_screenshot.sh RUN_DIR [OUT.png] [-- extra `sol report` args, e.g. --baseline DIR]
#
# Needs Debian's chromium (`apt-get install chromium`). Prints the chart ids the browser found
# in the rendered DOM (Chromium's --dump-dom), so a chart that fails to parse is reported.
set -euo pipefail
run_dir=${1:?usage: tools/report_screenshot.sh RUN_DIR [OUT.png] [-- sol report args]}
shift
out=${1:-$run_dir/report.png}
[[ $# -gt 0 ]] && shift
[[ ${1:-} == "--" ]] && shift
sol=${SOL:-./target/release/sol}
browser=${CHROMIUM:-/usr/bin/chromium}
[[ -x $browser ]] || { echo "no chromium at $browser (apt-get install chromium)" >&2; exit 2; }
html=$run_dir/report.html
"$sol" report "$run_dir" --out "$html" "$@"
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
flags=(--headless --no-sandbox --disable-gpu --disable-quic --no-first-run
  --disable-background-networking --disable-component-update --disable-sync
  --hide-scrollbars --user-data-dir="$profile")
url="file://$(realpath "$html")"
# Page height: enough for every section (the page is a single column 800 px wide).
"$browser" "${flags[@]}" --window-size=900,${HEIGHT:-6200} --screenshot="$out" "$url" 2>/dev/null
dom=$("$browser" "${flags[@]}" --dump-dom "$url" 2>/dev/null)
ids=$(grep -o '<svg[^>]* id="[^"]*"' <<<"$dom" | sed 's/.* id="\([^"]*\)"/\1/' | tr '\n' ' ')
echo "screenshot: $out"
echo "charts in the browser's DOM: $ids"
