#!/usr/bin/env bash
# A screenshot of the real Rerun viewer on a real run: docs/figures/viewer.png.
# Needs: the workspace built (cargo build --release --workspace), rerun-sdk==0.36.3 on PATH (or in
# .venv), Debian's chromium (/usr/bin/chromium) and Node.js. Usage: docs/screenshot/take.sh [RUN.rrd] [OUT.png]
set -euo pipefail
cd "$(dirname "$0")/../.."
export PATH="$PWD/.venv/bin:$PATH"
target=${CARGO_TARGET_DIR:-target}
rrd=${1:-}
out=${2:-docs/figures/viewer.png}
if [ -z "$rrd" ]; then
  # A short sim-time run of the main task, recorded by viz.
  "$target/release/timeless-launch" launch/lqr-sim.toml --episodes 8 --runs-dir runs
  rrd=runs/latest/run.rrd
fi
[ -d docs/screenshot/node_modules/playwright-core ] || (cd docs/screenshot && npm install --no-save playwright-core)
# The viewer listens on loopback only (its default is 0.0.0.0).
# Its own process group: `rerun` from pip is a wrapper around the real binary; stop both.
setsid rerun --web-viewer --bind 127.0.0.1 --web-viewer-port 9091 "$rrd" > /tmp/timeless-viewer.log 2>&1 &
viewer=$!
trap 'kill -- -$viewer 2>/dev/null || true' EXIT
node docs/screenshot/shot.mjs "$out" "${WAIT_SECONDS:-40}"
