#!/usr/bin/env python3
"""pymavlink as a vehicle (system SYSID, component 191) that the a2uav edge
uploads a mission to (`a2uav-edge push`).

Modes:
  rerequest  ignore the first MISSION_COUNT (the edge must resend it), ask
             for item 0 twice and, after a silence, for item 1 twice
             (the edge must answer every request), then accept
  reject     answer MISSION_COUNT with MAV_MISSION_NO_SPACE
  autopilot  accept, then "fly": stream GLOBAL_POSITION_INT at the
             waypoint and send MISSION_ITEM_REACHED (an agent's autopilot)

Prints one JSON line at the end: the counts seen and the items received.
"""
import json
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav


def main():
    port, sysid, mode = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                   source_component=191, dialect="common")
    counts, items, requests = 0, {}, []
    last_hb = 0.0
    deadline = time.time() + 30
    count = None
    result = None

    def request(seq):
        requests.append(seq)
        m.mav.mission_request_int_send(254, 190, seq, mav.MAV_MISSION_TYPE_MISSION)

    while time.time() < deadline and result is None:
        if time.time() - last_hb > 0.5:
            m.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = time.time()
        msg = m.recv_match(type=["MISSION_COUNT", "MISSION_ITEM_INT"], blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_COUNT":
            counts += 1
            if mode == "reject":
                m.mav.mission_ack_send(254, 190, mav.MAV_MISSION_NO_SPACE, mav.MAV_MISSION_TYPE_MISSION)
                result = "rejected"
                break
            if counts == 1 and mode == "rerequest":
                continue  # lost: the edge has to send it again
            count = msg.count
            request(0)
            request(0)  # a duplicate request must be answered again
        elif msg.get_type() == "MISSION_ITEM_INT":
            items[msg.seq] = dict(seq=msg.seq, command=msg.command, frame=msg.frame,
                                  p1=msg.param1, p2=msg.param2, p3=msg.param3, p4=msg.param4,
                                  x=msg.x, y=msg.y, z=msg.z, target_system=msg.target_system,
                                  target_component=msg.target_component)
            nxt = len(items)
            if count is not None and nxt >= count:
                m.mav.mission_ack_send(254, 190, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
                result = "accepted"
            elif requests.count(nxt) == 0:
                time.sleep(0.3)
                request(nxt)
                request(nxt)
    if mode == "autopilot" and result == "accepted":
        wp = items[0]
        for _ in range(5):
            m.mav.global_position_int_send(0, wp["x"], wp["y"], int(wp["z"] * 1000),
                                           int(wp["z"] * 1000), 0, 0, 0, 65535)
            time.sleep(0.1)
        m.mav.mission_item_reached_send(0)
    # Keep the heartbeat going briefly so the peer sees the ACK land.
    time.sleep(0.3)
    print(json.dumps(dict(result=result, counts=counts, requests=requests,
                          items=[items[k] for k in sorted(items)])), flush=True)
    return 0 if result else 1


if __name__ == "__main__":
    sys.exit(main())
