#!/usr/bin/env bash
# Samples, twice a second, every testbed namespace's shaped uplink qdisc
# (`tc -s qdisc show dev up0`: sent, backlog, drops, overlimits) and its
# established TCP sockets (`ss -tino`: cwnd, rto, backoff, retransmits)
# into LOG, one line per sample, until stopped. Run it beside a testbed
# run to see a link's queue and the TCP state behind a result:
#
#   sudo deploy/testbed/monitor.sh out/monitor.log & mon=$!
#   sudo -E target/debug/a2uav-testbed ... ; kill $mon
#
# A frozen qdisc (backlog constant, sent constant, overlimits counting up)
# is what the tbf stall of docs/closed-loop.md looked like.
set -u
log=${1:?usage: monitor.sh LOG}
: > "$log"
while true; do
  t=$(date +%s.%N)
  for ns in $(ip netns list | awk '/^a2tb/{print $1}'); do
    q=$(tc -n "$ns" -s qdisc show dev up0 2>/dev/null | tr '\n' ' ' | sed 's/  */ /g')
    [ -n "$q" ] && echo "$t $ns QDISC $q" >> "$log"
    ip netns exec "$ns" ss -tinoH state established 2>/dev/null | paste - - |
      sed 's/\s\+/ /g' | sed "s/^/$t $ns SS /" >> "$log"
  done
  sleep 0.5
done
