#!/usr/bin/env bash
# Does the edge keep up with its fleet? WATCHERS agents (default 4) stream
# the shared ImageNet sample at FPS each (default 24: 96 tasks/s in all)
# straight to one edge on 127.0.0.1 over plain TCP, TASKS tasks each
# (default 480, 20 s). The edge runs WORKERS inference workers (default 2)
# with INTRA ORT threads each (default 1), the configuration for camera
# frames on 2 cores (docs/benchmarks.md). While they run, the edge's
# /metrics is read every 200 ms for its queue depth; at the end the
# script prints the edge's report (arrival, completion and at-edge
# latency: arrival → end of inference, i.e. the edge's queueing plus its
# work) and the deepest queue seen.
#
#   deploy/fleet-load.sh                      # 4 × 24 fps
#   WATCHERS=2 FPS=24 deploy/fleet-load.sh    # the demo's rate
#
# Needs deploy/setup.sh once (the model, ONNX Runtime); builds release
# binaries. Output in out/fleet-load/.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/.." && pwd)
cd "$repo"
watchers=${WATCHERS:-4}
fps=${FPS:-24}
tasks=${TASKS:-480}
workers=${WORKERS:-2}
intra=${INTRA:-1}
datasets=${A2UAV_DATASETS:-$repo/../shared/datasets}
out=$repo/out/fleet-load
rm -rf "$out"; mkdir -p "$out"   # one run at a time per checkout
# shellcheck disable=SC1091
source "${A2UAV_HOME:-$HOME/.cache/a2uav}/env"
cargo build --release --locked --bins -p a2uav-edge -p a2uav-agent
bin=${CARGO_TARGET_DIR:-$repo/target}/release

base=$(( 21000 + RANDOM % 4000 ))
edge_port=$base; http="127.0.0.1:$(( base + 1 ))"
fleet=$out/fleet.toml
{
  echo "deadline_ms = 500"
  echo "[edge]"
  echo "data_addr = \"127.0.0.1:$edge_port\""
  scenarios=(maritime search-and-rescue wildlife tools pets urban)
  for i in $(seq 1 "$watchers"); do
    printf '[[uav]]\nid = %d\ndata_addr = "127.0.0.1:%d"\nnext_hop = "edge"\nrole = "watch"\ntarget = %d\nscenario = "%s"\nlevel = 10\n' \
      "$i" $(( base + 10 + i )) "$i" "${scenarios[$(( (i - 1) % 6 ))]}"
  done
} >"$fleet"

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT
wait_for() { # file pattern seconds
  for _ in $(seq 1 $(( $3 * 10 ))); do grep -q "$2" "$1" 2>/dev/null && return 0; sleep 0.1; done
  echo "[fleet-load] timed out waiting for $2 in $1" >&2; tail -n 20 "${1%.out}.log" >&2; exit 1
}

"$bin/a2uav-edge" serve --listen "127.0.0.1:$edge_port" --fleet "$fleet" \
  --model config/models/efficientnet-lite0.toml --workers "$workers" --intra-threads "$intra" \
  --report "$out/report.json" --http "$http" >"$out/edge.out" 2>"$out/edge.log" & pids+=($!)
edge_pid=$!
wait_for "$out/edge.out" '"listening"' 60
agents=()
for i in $(seq 1 "$watchers"); do
  "$bin/a2uav-agent" --config config/agent.toml --fleet "$fleet" --id "$i" --fps "$fps" --tasks "$tasks" \
    --dataset "$datasets/imagenet-sample" --labels "$datasets/imagenet-classes.tsv" \
    >"$out/uav$i.out" 2>"$out/uav$i.log" & pids+=($!)
  agents+=($!)
done
for i in $(seq 1 "$watchers"); do wait_for "$out/uav$i.out" '"listening"' 30; done
echo "[fleet-load] $watchers watchers × $fps fps, $tasks tasks each; edge: $workers workers × $intra ORT threads"
deepest=0 capacity=? done_n=0
polls=$(awk -v t="$tasks" -v f="$fps" 'BEGIN { print int((t / f + 60) * 5) }')
for _ in $(seq 1 "$polls"); do
  page=$(curl -s "http://$http/metrics" || true)
  depth=$(awk '$1 == "a2uav_edge_queue_depth" { print $2 }' <<<"$page")
  cap=$(awk '$1 == "a2uav_edge_queue_capacity" { print $2 }' <<<"$page")
  [ -n "$cap" ] && capacity=$cap
  if [ -n "$depth" ] && [ "$depth" -gt "$deepest" ]; then deepest=$depth; fi
  done_n=$( (grep -l generation_done "$out"/uav*.out 2>/dev/null || true) | wc -l)
  [ "$done_n" -ge "$watchers" ] && break
  sleep 0.2
done
[ "$done_n" -ge "$watchers" ] || echo "[fleet-load] WARNING: only $done_n of $watchers watchers finished in time; the figures below are partial" >&2
sleep 1
for p in "${agents[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
for p in "${agents[@]}"; do wait "$p" || true; done
kill -TERM "$edge_pid"; wait "$edge_pid" || true
pids=()
sed -n '/A²-UAV edge report/,$p' "$out/edge.log"
for i in $(seq 1 "$watchers"); do grep '"stats"' "$out/uav$i.out" || true; done
echo "[fleet-load] deepest edge queue seen: $deepest tasks (sampled every 200 ms; bound $capacity)"
echo "[fleet-load] report: $out/report.json"
