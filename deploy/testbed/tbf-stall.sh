#!/usr/bin/env bash
# Why the testbed sets `gso_max_segs 1` on every shaped link
# (docs/closed-loop.md, "The testbed"): a tbf change keeps the packets
# already queued, and one longer than the new bucket never leaves.
#
# Two namespaces, one veth, a TCP flow through a tbf at 10 MB/s (bucket
# 200 kB; faster than the testbed's 2.5 MB/s so that TCP builds its
# largest offload packets and the stall strikes every run, not one in
# four); 3 s in, the tbf is changed to 0.6 MB/s (bucket 16 KiB), as the
# testbed's schedule does. For each run it prints what the receiver got
# before the cut and from 1 to 5 s after it, and the sender's qdisc 5 s
# after the cut (a stall: backlog frozen, overlimits counting), with
# segmentation offload and with one segment per packet, RUNS times each.
# Needs root, ip, tc, timeout and python3.
#
#   sudo deploy/testbed/tbf-stall.sh          # RUNS=3 by default
set -euo pipefail
runs=${RUNS:-3}
[ "$(id -u)" = 0 ] || { echo "tbf-stall.sh needs root (network namespaces)" >&2; exit 1; }
a=a2tbstall-a$$ b=a2tbstall-b$$
rx_out=$(mktemp)
cleanup() {
  ip netns del "$a" 2>/dev/null || true
  ip netns del "$b" 2>/dev/null || true
}
trap 'cleanup; rm -f "$rx_out"' EXIT

one() { # $1: gso_max_segs ("" = the kernel's default); prints "BEFORE AFTER QDISC"
  cleanup
  ip netns add "$a"
  ip netns add "$b"
  ip -n "$a" link add up0 type veth peer name d0 netns "$b"
  if [ -n "$1" ]; then ip -n "$a" link set up0 gso_max_segs "$1"; fi
  ip -n "$a" addr add 10.99.0.1/30 dev up0
  ip -n "$b" addr add 10.99.0.2/30 dev d0
  ip -n "$a" link set up0 up
  ip -n "$b" link set d0 up
  ip -n "$a" route replace 10.99.0.0/30 dev up0 congctl cubic
  tc -n "$a" qdisc replace dev up0 root tbf rate 80000000bit burst 200000 latency 100ms
  : > "$rx_out"
  # Receiver: bytes in the first 3 s after the connection, and from 4 to
  # 8 s (the cut is at 3 s).
  timeout 20 ip netns exec "$b" python3 -c '
import socket, sys, time
s = socket.socket(); s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("10.99.0.2", 5001)); s.listen(1); s.settimeout(5)
c, _ = s.accept(); c.settimeout(0.2)
t0 = time.time(); before = after = 0
while time.time() - t0 < 8:
    try:
        n = len(c.recv(1 << 16))
    except socket.timeout:
        continue
    if n == 0:
        break
    el = time.time() - t0
    if el < 3:
        before += n
    elif el >= 4:
        after += n
print(before, after)' > "$rx_out" &
  local rx=$!
  sleep 0.5
  timeout 20 ip netns exec "$a" python3 -c '
import socket, time
s = socket.create_connection(("10.99.0.2", 5001), timeout=5); s.settimeout(0.5)
b = b"x" * 100000; t0 = time.time()
while time.time() - t0 < 8:
    try:
        s.send(b)
    except socket.timeout:
        pass
    except OSError:
        break' &
  local tx=$!
  sleep 3
  tc -n "$a" qdisc replace dev up0 root tbf rate 4800000bit burst 16384 latency 100ms
  sleep 5
  local q
  q=$(tc -n "$a" -s qdisc show dev up0 | tr '\n' ' ' | grep -o 'overlimits [0-9]*.*backlog [0-9a-zA-Z]* [0-9]*p' || true)
  wait "$tx" "$rx" || true
  echo "$(cat "$rx_out") ${q:-?}"
}

for mode in offload one-segment; do
  for r in $(seq "$runs"); do
    segs=""
    if [ "$mode" = one-segment ]; then segs=1; fi
    read -r before after q < <(one "$segs")
    if ! [[ "${before:-}" =~ ^[0-9]+$ && "${after:-}" =~ ^[0-9]+$ ]] || [ "$before" -eq 0 ]; then
      echo "$mode run $r: the flow never started (setup failed?); nothing measured" >&2
      exit 1
    fi
    verdict=flowing
    if [ "$after" -lt 100000 ]; then verdict=STALLED; fi
    echo "$mode run $r: $before bytes before the cut, $after from 1 to 5 s after it ($verdict; 0.6 MB/s carries about 2400000); qdisc 5 s after: $q"
  done
done
