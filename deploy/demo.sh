#!/usr/bin/env bash
# The loopback demo: sets up everything (deploy/setup.sh), builds release
# binaries, then runs an edge server and four agents on 127.0.0.1 replaying
# the shared ImageNet sample.
#
# Default (MODE=mavlink), the whole system: the edge profiles a quick Q table
# with A²-TA (the mission's two scenarios, 11 levels; cached in
# out/demo/q.json), waits
# for the four agents' MAVLink heartbeats, plans config/mission-loopback.toml
# with Greedy-A²-TPP, pushes every UAV its assignment as a MAVLink mission;
# the agents fly there (kinematic model, 5 m/s), retarget their uplinks to
# the planned next hops, and the watchers stream at the planned levels.
# Every TCP hop runs TLS 1.3 with the fleet CA (config/certs, created on the
# first run; MODE=static runs plain TCP).
#
# MODE=static: the fixed 2-hop fleet of config/fleet-loopback.toml (UAV 3
# watches Maritime at level 10 via relay 1, UAV 4 Wildlife at level 40 via
# relay 2), no control plane.
#
# Each watcher sends TASKS tasks (default 240, 10 s at 24 fps); then
# every UAV is stopped with SIGTERM at once, then the edge, which prints its
# report.
#
#   deploy/demo.sh                    # defaults
#   TASKS=500 deploy/demo.sh          # the paper's 500 tasks per target
#   MODE=static deploy/demo.sh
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

mode=${MODE:-mavlink}
agent() { # id extra-args...
  local id=$1; shift
  "$bin/a2uav-agent" --config config/agent.toml --id "$id" \
    --dataset "$datasets/imagenet-sample" --labels "$datasets/imagenet-classes.tsv" "$@" \
    >"$out/uav$id.out" 2>"$out/uav$id.log" & pids+=($!)
  wait_for "$out/uav$id.out" '"listening"' 30
}
agent_pids=()
# Prometheus metrics and the live dashboard of the edge (A2UAV_DEMO_HTTP to
# move them; docs/metrics.md, docs/dashboard.md).
http=${A2UAV_DEMO_HTTP:-127.0.0.1:9185}
# The mission record (SQLite): every task and event as it happens; a new one per demo.
record=$out/mission.db
rm -f "$record" "$record-wal" "$record-shm"
if [ "$mode" = static ]; then
  echo "[demo] starting the edge server"
  "$bin/a2uav-edge" serve --config config/edge.toml --report "$out/report.json" --record "$record" --http "$http" \
    >"$out/edge.out" 2>"$out/edge.log" & pids+=($!)
  edge_pid=$!
  wait_for "$out/edge.out" '"listening"' 60
  echo "[demo] edge metrics (Prometheus): http://$http/metrics"
  echo "[demo] starting relays UAV 1, 2 and watchers UAV 3, 4 ($tasks tasks each)"
  agent 1; relay1=$!
  agent 2; relay2=$!
  agent 3 --tasks "$tasks"; w3=$!
  agent 4 --tasks "$tasks"; w4=$!
  agent_pids=("$w3" "$w4" "$relay1" "$relay2")
  watchers=(3 4)
else
  q=$out/q.json
  if [ ! -f "$q" ]; then
    echo "[demo] A²-TA: a quick Q table for the mission's scenarios (11 levels)"
    "$bin/a2uav-edge" analyze --dataset "$datasets/imagenet-sample" --scenarios config/scenarios.toml \
      --scenario maritime --scenario wildlife --levels 1,10,20,30,40,50,60,70,80,90,100 \
      --out "$q" 2>"$out/analyze.log"
  fi
  # config/fleet-mavlink.toml runs TLS on every TCP hop with these.
  if [ ! -f config/certs/ca.pem ]; then
    echo "[demo] creating the fleet CA and certificates in config/certs"
    "$bin/a2uav-edge" certs init --dir config/certs >/dev/null
    for id in 1 2 3 4; do "$bin/a2uav-edge" certs issue "$id" --dir config/certs >/dev/null; done
  fi
  echo "[demo] starting the edge server (plans config/mission-loopback.toml once the fleet is up)"
  "$bin/a2uav-edge" serve --config config/edge.toml --fleet config/fleet-mavlink.toml \
    --mission config/mission-loopback.toml --qtable "$q" --report "$out/report.json" --record "$record" --http "$http" \
    >"$out/edge.out" 2>"$out/edge.log" & pids+=($!)
  edge_pid=$!
  wait_for "$out/edge.out" '"listening"' 60
  echo "[demo] edge metrics (Prometheus): http://$http/metrics"
  echo "[demo] live dashboard (formation, targets, latency, events): http://$http/"
  echo "[demo] starting UAVs 1-4 at σ; they wait for their missions"
  for id in 1 2 3 4; do
    agent "$id" --fleet config/fleet-mavlink.toml --mission config/mission-loopback.toml --tasks "$tasks"
    agent_pids+=($!)
  done
  wait_for "$out/edge.out" '"plan_pushed"' 60
  grep '"plan"' "$out/edge.out" | head -n1
  watchers=()
  for id in 1 2 3 4; do
    wait_for "$out/uav$id.out" '"assignment"' 30
    grep -q '"role":"watch"' "$out/uav$id.out" && watchers+=("$id")
  done
  echo "[demo] watchers: UAV ${watchers[*]} (flying to station, then $tasks tasks each)"
fi

for id in "${watchers[@]}"; do
  for _ in $(seq 1 $(( tasks + 1200 ))); do
    grep -q generation_done "$out/uav$id.out" && break; sleep 0.1
  done
done
echo "[demo] watchers done; stopping the fleet, then the edge"
sleep 1
# All UAVs at once: stopped one by one they would fall silent for longer
# than the edge's lost_after (3 s) while the rest is still flying, and the
# edge would repair a formation that is being shut down.
for p in "${agent_pids[@]}"; do kill -TERM "$p"; done
for p in "${agent_pids[@]}"; do wait "$p" || true; done
kill -TERM "$edge_pid"; wait "$edge_pid" || true
pids=()

echo
sed -n '/A²-UAV edge report/,$p' "$out/edge.log"
echo
for id in 1 2 3 4; do grep '"stats"' "$out/uav$id.out" || true; done
echo "[demo] the mission record: $bin/a2uav-edge report --db $record"
"$bin/a2uav-edge" report --db "$record" | tail -n 2
echo "[demo] logs and report.json in $out"
