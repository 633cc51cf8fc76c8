#!/usr/bin/env bash
# The testbed measurements of docs/closed-loop.md, on the loopback mission
# planned and steered over MAVLink (config/fleet-mavlink.toml +
# config/mission-loopback.toml): the trunk cut open vs closed loop
# (REPEATS pairs), the steady baseline open vs closed, the cut without the
# hopeless drop, and packet loss 0 / 5 / 15 % on every link, open vs closed,
# over TCP and over QUIC. Needs root (network namespaces) and the binaries:
#
#   cargo build --release -p a2uav-edge -p a2uav-agent -p a2uav-testbed
#   sudo -E deploy/testbed/matrix.sh out/testbed      # about 20 minutes (REPEATS=4: 25)
#
# BIN_DIR picks the binaries (default target/release). Each run writes
# OUT/<name>/testbed.json; table.py prints the tables.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-out/testbed}
bin=${BIN_DIR:-target/release}
repeats=${REPEATS:-2}
cut_tasks=${CUT_TASKS:-2160}      # 90 s at 24 fps: 10 s before, 60 s cut, 20 s after
steady_tasks=${STEADY_TASKS:-1440} # 60 s
loss_tasks=${LOSS_TASKS:-480}     # 20 s
mkdir -p "$out"
q=$out/q.json
if [ ! -f "$q" ]; then
  # The demo's Q table: A²-TA on the shared sample, the mission's two
  # scenarios, 11 levels.
  "$bin/a2uav-edge" analyze --dataset "${A2UAV_DATASETS:-../shared/datasets}/imagenet-sample" \
    --scenarios config/scenarios.toml --scenario maritime --scenario wildlife \
    --levels 1,10,20,30,40,50,60,70,80,90,100 --out "$q" 2>"$out/analyze.log"
fi
tb() {
  name=$1; shift
  if [ -f "$out/$name/testbed.json" ]; then echo "[matrix] $name: done already"; return; fi
  echo "[matrix] $name"
  "$bin/a2uav-testbed" --bin-dir "$bin" --fleet config/fleet-mavlink.toml \
    --mission config/mission-loopback.toml --qtable "$q" "$@" --out "$out/$name" 2>"$out/$name.log"
}
for r in $(seq "$repeats"); do
  for c in open closed; do
    tb "cut-$c-$r" --control "$c" --schedule config/schedules/mission-trunk-cut.toml --tasks "$cut_tasks"
  done
done
for t in tcp quic; do
  for p in 0 5 15; do
    s=config/schedules/loss-$p.toml; [ "$p" = 0 ] && s=config/schedules/steady.toml
    for c in open closed; do
      tb "loss$p-$t-$c" --control "$c" --schedule "$s" --transport "$t" --tasks "$loss_tasks"
    done
  done
done
for c in open closed; do
  tb "steady-$c" --control "$c" --schedule config/schedules/steady.toml --tasks "$steady_tasks"
done
tb cut-open-no-hopeless --schedule config/schedules/mission-trunk-cut.toml --tasks "$cut_tasks" --hopeless-drop false
"${PYTHON:-python3}" deploy/testbed/table.py "$out"
