#!/usr/bin/env bash
# The loopback demo: sets up everything (deploy/setup.sh), builds release
# binaries, then runs an edge server and four agents on 127.0.0.1 with the
# 2-hop fleet of config/fleet-loopback.toml, replaying the shared ImageNet
# sample: UAV 3 watches a Maritime target at level 10 through relay UAV 1,
# UAV 4 a Wildlife target at level 40 through relay UAV 2. Each watcher sends
# TASKS tasks (default 240, 10 s at 24 fps); then everything is stopped with
# SIGTERM, leaves first, and the edge prints its report.
#
#   deploy/demo.sh                    # defaults
#   TASKS=500 deploy/demo.sh          # the paper's 500 tasks per target
#   A2UAV_DATASETS=/path deploy/demo.sh
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/.." && pwd)
cd "$repo"
tasks=${TASKS:-240}
datasets=${A2UAV_DATASETS:-$repo/../shared/datasets}
out=$repo/out/demo
mkdir -p "$out"

"$here/setup.sh"
echo "[demo] building release binaries"
cargo build --release --locked --bins -p a2uav-edge -p a2uav-agent
bin=${CARGO_TARGET_DIR:-$repo/target}/release

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT

wait_for() { # file pattern seconds
  for _ in $(seq 1 $(( $3 * 10 ))); do grep -q "$2" "$1" 2>/dev/null && return 0; sleep 0.1; done
  echo "[demo] timed out waiting for $2 in $1" >&2; tail -n 20 "${1%.out}.log" >&2; exit 1
}

echo "[demo] starting the edge server"
"$bin/a2uav-edge" serve --config config/edge.toml --report "$out/report.json" \
  >"$out/edge.out" 2>"$out/edge.log" & pids+=($!)
edge_pid=$!
wait_for "$out/edge.out" '"listening"' 60

agent() { # id extra-args...
  local id=$1; shift
  "$bin/a2uav-agent" --config config/agent.toml --id "$id" \
    --dataset "$datasets/imagenet-sample" --labels "$datasets/imagenet-classes.tsv" "$@" \
    >"$out/uav$id.out" 2>"$out/uav$id.log" & pids+=($!)
  wait_for "$out/uav$id.out" '"listening"' 30
}
echo "[demo] starting relays UAV 1, 2 and watchers UAV 3, 4 ($tasks tasks each)"
agent 1; relay1=$!
agent 2; relay2=$!
agent 3 --tasks "$tasks"; w3=$!
agent 4 --tasks "$tasks"; w4=$!

for id in 3 4; do
  for _ in $(seq 1 $(( tasks + 600 ))); do
    grep -q generation_done "$out/uav$id.out" && break; sleep 0.1
  done
done
echo "[demo] watchers done; stopping leaves first"
for p in $w3 $w4 $relay1 $relay2; do kill -TERM "$p"; wait "$p" || true; done
kill -TERM "$edge_pid"; wait "$edge_pid" || true
pids=()

echo
sed -n '/A²-UAV edge report/,$p' "$out/edge.log"
echo
for id in 1 2 3 4; do grep '"stats"' "$out/uav$id.out" || true; done
echo "[demo] logs and report.json in $out"
