#!/usr/bin/env python3
"""pymavlink as a ground station uploading missions to an a2uav agent.

Listens on udpin:127.0.0.1:PORT (the agent runs with --mavlink
udpout:127.0.0.1:PORT), waits for the agent's heartbeat, then runs the
uploads listed in the scenario and prints one JSON line per step:

  good      waypoint + USER_1 (watch target 7 at level 35 via UAV 4)
  garbage   raw bytes and a frame with a broken CRC (must be ignored)
  other     a MISSION_COUNT addressed to another system (must be ignored)
  badparam  the same mission with level 250 (must be refused, PARAM3)
  download  the mission read back as QGroundControl does on connect
            (REQUEST_LIST, COUNT, REQUEST_INT per item, ACK): the good one,
            since the bad one was refused
  timesync  a TIMESYNC request (must be answered with the echo)
  params    PARAM_REQUEST_LIST (A2_LEVEL is listed), PARAM_SET A2_LEVEL = 60
            (echoed as 60), PARAM_SET A2_LEVEL = 0.5 (refused: echoed as 60)
  link      the agent's A2_LINK DEBUG_VECT report (1 Hz)

With a third argument (the fleet's signing passphrase) it instead uploads
once unsigned (must be ignored) and once signed (must be accepted).

The Rust test (tests/interop.rs) checks the agent's events against this.
"""
import json
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

HOME = (47.397742, 8.545594)


def emit(**kw):
    print(json.dumps(kw), flush=True)


def upload(m, sysid, items, timeout=10.0):
    """Standard mission upload; returns the MISSION_ACK type (or None)."""
    m.mav.mission_count_send(sysid, 191, len(items), mav.MAV_MISSION_TYPE_MISSION)
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                           blocking=True, timeout=1.0)
        if msg is None:
            continue
        if msg.get_srcSystem() != sysid:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        seq = msg.seq
        it = items[seq]
        m.mav.mission_item_int_send(sysid, 191, seq, it["frame"], it["command"],
                                    1 if seq == 0 else 0, 1,
                                    it["p1"], it["p2"], it["p3"], it["p4"],
                                    it["x"], it["y"], it["z"], mav.MAV_MISSION_TYPE_MISSION)
    return None


def download(m, sysid, timeout=10.0):
    """Standard mission download; returns the items (or None)."""
    m.mav.mission_request_list_send(sysid, 191, mav.MAV_MISSION_TYPE_MISSION)
    count = m.recv_match(type="MISSION_COUNT", blocking=True, timeout=timeout)
    if count is None:
        return None
    items = []
    for seq in range(count.count):
        m.mav.mission_request_int_send(sysid, 191, seq, mav.MAV_MISSION_TYPE_MISSION)
        it = m.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=timeout)
        if it is None or it.seq != seq:
            return None
        items.append(it)
    m.mav.mission_ack_send(sysid, 191, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
    return items


def mission(level):
    # 20 m east, 30 m north of home, 15 m up.
    lat = HOME[0] + (30.0 / 6371000.0) * 57.29577951308232
    import math
    lon = HOME[1] + (20.0 / (6371000.0 * math.cos(math.radians(HOME[0])))) * 57.29577951308232
    return [
        dict(frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=mav.MAV_CMD_NAV_WAYPOINT,
             p1=0, p2=0, p3=0, p4=0, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=15.0),
        # MAVSDK-style extra item: must be tolerated.
        dict(frame=mav.MAV_FRAME_MISSION, command=mav.MAV_CMD_DO_CHANGE_SPEED,
             p1=1, p2=5, p3=-1, p4=0, x=0, y=0, z=0),
        dict(frame=mav.MAV_FRAME_MISSION, command=mav.MAV_CMD_USER_1,
             p1=1, p2=7, p3=level, p4=4, x=0, y=0, z=0),
    ]


def main():
    port, sysid = int(sys.argv[1]), int(sys.argv[2])
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                   source_component=190, dialect="common")
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
    if hb is None:
        emit(step="heartbeat", ok=False)
        return 1
    emit(step="heartbeat", ok=True, system=hb.get_srcSystem(), component=hb.get_srcComponent(),
         type=hb.type, autopilot=hb.autopilot)

    if len(sys.argv) > 3:
        # The agent signs: an unsigned upload must be ignored, a signed one taken.
        import hashlib
        emit(step="unsigned", ack=upload(m, sysid, mission(35), timeout=4.0))
        m.setup_signing(hashlib.sha256(sys.argv[3].encode()).digest(), sign_outgoing=True)
        emit(step="signed", ack=upload(m, sysid, mission(35)))
        return 0

    emit(step="good", ack=upload(m, sysid, mission(35)))

    # Garbage on the wire, and a heartbeat with its CRC flipped.
    m.write(b"\xfd\x09\x00\x00garbage-not-mavlink")
    frame = bytearray(m.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(m.mav))
    frame[-1] ^= 0xFF
    m.write(bytes(frame))
    emit(step="garbage", sent=True)

    # A mission for another system: the agent must not answer it.
    m.mav.mission_count_send(sysid + 1, 191, 3, mav.MAV_MISSION_TYPE_MISSION)
    req = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST"], blocking=True, timeout=2)
    emit(step="other", answered=req is not None)

    emit(step="badparam", ack=upload(m, sysid, mission(250)))

    got = download(m, sysid)
    emit(step="download", count=None if got is None else len(got),
         commands=None if got is None else [i.command for i in got],
         level=None if got is None else got[-1].param3,
         x=None if got is None else got[0].x, want_x=mission(35)[0]["x"])

    t0 = int(time.time() * 1e9)
    m.mav.timesync_send(0, t0)
    deadline = time.time() + 5
    echo = None
    while time.time() < deadline:
        ts = m.recv_match(type="TIMESYNC", blocking=True, timeout=1)
        if ts is not None and ts.ts1 == t0:
            echo = ts
            break
    emit(step="timesync", answered=echo is not None,
         offset_ms=None if echo is None else (echo.tc1 - t0) / 1e6)
    pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=5)
    bat = m.recv_match(type="BATTERY_STATUS", blocking=True, timeout=5)
    emit(step="telemetry", position=pos is not None, battery=None if bat is None else bat.battery_remaining)

    def level_value(timeout=5.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            v = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
            if v is not None and v.param_id == "A2_LEVEL":
                return v
        return None

    m.mav.param_request_list_send(sysid, 191)
    v = level_value()
    emit(step="param_list", ids=[] if v is None else [v.param_id],
         count=None if v is None else v.param_count, value=None if v is None else v.param_value)
    m.mav.param_set_send(sysid, 191, b"A2_LEVEL", 60.0, mav.MAV_PARAM_TYPE_REAL32)
    v = level_value()
    emit(step="param_set", value=None if v is None else v.param_value,
         type=None if v is None else v.param_type)
    m.mav.param_set_send(sysid, 191, b"A2_LEVEL", 0.5, mav.MAV_PARAM_TYPE_REAL32)
    v = level_value()
    emit(step="param_bad", value=None if v is None else v.param_value)
    rep = None
    deadline = time.time() + 5
    while time.time() < deadline:
        d = m.recv_match(type="DEBUG_VECT", blocking=True, timeout=1)
        if d is not None and d.name == "A2_LINK":
            rep = d
            break
    emit(step="link", seen=rep is not None, queued=None if rep is None else rep.z)
    return 0


if __name__ == "__main__":
    sys.exit(main())
