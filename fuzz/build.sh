#!/usr/bin/env bash
# Builds the fuzz targets with cargo-fuzz (installing it if needed). The
# sanitizer flags cargo-fuzz passes need a nightly compiler; on a stable
# toolchain RUSTC_BOOTSTRAP=1 unlocks them for this build only.
#   fuzz/build.sh            build every target
#   fuzz/build.sh run        fuzz the decoder for 60 s
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
command -v cargo-fuzz >/dev/null || cargo install --locked cargo-fuzz
export RUSTC_BOOTSTRAP=1
if [ "${1:-}" = run ]; then
  cargo fuzz run decode_task_frame -- -max_total_time="${2:-60}"
else
  cargo fuzz build decode_task_frame
  echo "fuzz target decode_task_frame built"
fi
