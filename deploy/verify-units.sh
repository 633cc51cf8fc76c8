#!/usr/bin/env bash
# Checks the systemd units with `systemd-analyze verify`, pointing ExecStart
# at freshly built binaries (verify insists that the executable exists).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/.." && pwd)
target=${CARGO_TARGET_DIR:-$repo/target}
# `--workspace`: the feature set of the test build, so CI builds the
# binaries once (with `-p` it built 24 crates again in another feature set).
cargo build --quiet --locked --workspace --bins
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for unit in "$here"/systemd/*.service; do
  name=$(basename "$unit")
  sed -e "s|/usr/local/bin/|$target/debug/|g" "$unit" > "$tmp/$name"
done
# The template is verified through an instance.
cp "$tmp/a2uav-agent@.service" "$tmp/a2uav-agent@3.service"
out=$(cd "$tmp" && SYSTEMD_LOG_LEVEL=notice systemd-analyze verify --man=no ./a2uav-edge.service ./a2uav-agent@3.service 2>&1 || true)
# Users/groups and /etc files exist only on a deployed machine.
bad=$(printf '%s\n' "$out" | grep -v -E '^\s*$|User=|Group=|EnvironmentFile|Failed to look up|No such file or directory|not found.*a2uav-agent@\.service|Unit is bound' || true)
if [ -n "$bad" ]; then
  printf 'systemd-analyze verify:\n%s\n' "$out" >&2
  exit 1
fi
echo "systemd units OK"
