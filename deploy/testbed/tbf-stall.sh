#!/usr/bin/env bash
# Why the testbed sets `gso_max_segs 1` on every shaped link
# (docs/closed-loop.md, "The testbed"): a tbf change keeps the packets
# already queued, and one longer than the new bucket never leaves.
#
# Two namespaces, one veth, a TCP flow through a tbf at 10 MB/s (bucket
# 200 kB); 3 s in, the tbf is changed to 0.6 MB/s (bucket 16 KiB), as the
# testbed's schedule does. Prints what the receiver got in the 4 s after
# the cut, with segmentation offload and with one segment per packet,
# RUNS times each. Needs root, ip, tc and python3.
#
#   sudo deploy/testbed/tbf-stall.sh          # RUNS=3 by default
set -euo pipefail
runs=${RUNS:-3}
[ "$(id -u)" = 0 ] || { echo "tbf-stall.sh needs root (network namespaces)" >&2; exit 1; }
a=a2tbstall-a$$ b=a2tbstall-b$$
cleanup() { ip netns del "$a" 2>/dev/null || true; ip netns del "$b" 2>/dev/null || true; }
trap cleanup EXIT

one() { # $1: gso_max_segs ("" = the kernel's default)
  cleanup
  ip netns add "$a"; ip netns add "$b"
  ip -n "$a" link add up0 type veth peer name d0 netns "$b"
  [ -n "$1" ] && ip -n "$a" link set up0 gso_max_segs "$1"
  ip -n "$a" addr add 10.99.0.1/30 dev up0; ip -n "$b" addr add 10.99.0.2/30 dev d0
  ip -n "$a" link set up0 up; ip -n "$b" link set d0 up
  ip -n "$a" route replace 10.99.0.0/30 dev up0 congctl cubic
  tc -n "$a" qdisc replace dev up0 root tbf rate 80000000bit burst 200000 latency 100ms
  # The receiver prints the bytes it got between 4 and 8 s after the
  # connection (the cut is at 3 s).
  ip netns exec "$b" python3 -c '
import socket, time
s = socket.socket(); s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("10.99.0.2", 5001)); s.listen(1); c, _ = s.accept(); c.settimeout(0.2)
t0 = time.time(); got = 0
while time.time() - t0 < 8:
    try:
        n = len(c.recv(1 << 16))
    except socket.timeout:
        continue
    if n == 0:
        break
    if time.time() - t0 >= 4:
        got += n
print(got)' > "/tmp/$b.rx" &
  local rx=$!
  sleep 0.5
  ip netns exec "$a" python3 -c '
import socket, time
s = socket.create_connection(("10.99.0.2", 5001)); s.settimeout(0.5); b = b"x" * 100000
t0 = time.time()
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
  wait "$tx" "$rx" || true
  cat "/tmp/$b.rx"; rm -f "/tmp/$b.rx"
}

for mode in offload one-segment; do
  for r in $(seq "$runs"); do
    segs=""; [ "$mode" = one-segment ] && segs=1
    got=$(one "$segs")
    verdict="flowing"; [ "${got:-0}" -lt 100000 ] && verdict="STALLED"
    echo "$mode run $r: ${got:-0} bytes in the 4 s after the cut ($verdict; 0.6 MB/s would carry about 2400000)"
  done
done
