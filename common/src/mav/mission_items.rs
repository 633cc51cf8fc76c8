//! A UAV's assignment as a MAVLink mission, and back (sans-IO).
//!
//! The edge pushes each UAV its part of the plan with the standard mission
//! upload protocol, so a stock autopilot, QGroundControl or MAVSDK can read
//! it. Per UAV the mission holds:
//!
//! | seq | command | frame | params |
//! |---|---|---|---|
//! | 0 | `MAV_CMD_NAV_WAYPOINT` (16) | `MAV_FRAME_GLOBAL_RELATIVE_ALT` (3) | x = lat·10⁷, y = lon·10⁷, z = altitude (m), in `MISSION_ITEM_INT` |
//! | 1 | `MAV_CMD_USER_1` (31010) | `MAV_FRAME_MISSION` (2) | param1 = role (1 watch, 2 relay, 0 idle), param2 = target id (−1: none), param3 = compression level (0: none), param4 = next hop system id (0: the edge σ), x = scenario tag of the watched target (FNV-1a of its name, 0: none; [`scenario_tag`]) |
//!
//! Positions in the mission's local metres are mapped to latitude and
//! longitude around a configured home with the equirectangular
//! approximation (centimetre-accurate over the paper's 500 m area).
//! Decoding also accepts the deprecated `MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`
//! (6) that PX4 and MAVSDK send, and skips items it does not use (MAVSDK inserts
//! `DO_CHANGE_SPEED`), so a mission that went through another tool still
//! decodes. Autopilots reject unknown commands: strip the `USER_1` items
//! with [`autopilot_items`] before forwarding.

use mavlink::dialects::common::{
    MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionResult, MavMissionType,
};

use crate::planning::geometry::Point;
use crate::planning::level::CompressionLevel;
use crate::planning::vocabulary::{Home, NextHop, Role};

/// What one UAV is told to do.
#[derive(Clone, Debug, PartialEq)]
pub struct Assignment {
    pub position: Point,
    pub altitude_m: f32,
    pub role: Role,
    pub target: Option<u32>,
    pub level: Option<CompressionLevel>,
    pub next_hop: NextHop,
    /// [`scenario_tag`] of the watched target's scenario (`USER_1.x`), so
    /// a watcher of a target added while the mission runs knows what it
    /// watches; `None` (0 on the wire) leaves it to the agent's mission file.
    pub scenario_tag: Option<u32>,
}

/// A scenario name as a 32-bit tag for the mission item: FNV-1a of its
/// UTF-8 bytes (never 0, which means "none"). Both ends hash the names
/// they know; MAVLink items carry numbers only.
pub fn scenario_tag(name: &str) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    for b in name.bytes() {
        h ^= u32::from(b);
        h = h.wrapping_mul(0x0100_0193);
    }
    h.max(1)
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionDecodeError {
    #[error("no MAV_CMD_NAV_WAYPOINT item in the mission")]
    NoWaypoint,
    #[error("no MAV_CMD_USER_1 assignment item in the mission")]
    NoAssignment,
    #[error("waypoint frame {0:?} is not supported (expected GLOBAL_RELATIVE_ALT or _INT)")]
    UnsupportedFrame(MavFrame),
    #[error("assignment item: {0}")]
    BadParam(String),
}

fn role_code(r: Role) -> f32 {
    match r {
        Role::Idle => 0.0,
        Role::Watch => 1.0,
        Role::Relay => 2.0,
    }
}

fn item(seq: u16, command: MavCmd, frame: MavFrame, target: (u8, u8)) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        x: 0,
        y: 0,
        z: 0.0,
        seq,
        command,
        target_system: target.0,
        target_component: target.1,
        frame,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

/// The mission items for `a`, addressed to (system, component).
pub fn encode(a: &Assignment, home: Home, target: (u8, u8)) -> Vec<MISSION_ITEM_INT_DATA> {
    let (lat, lon) = home.to_global(a.position);
    let mut wp = item(
        0,
        MavCmd::MAV_CMD_NAV_WAYPOINT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        target,
    );
    wp.x = lat;
    wp.y = lon;
    wp.z = a.altitude_m;
    let mut user = item(
        1,
        MavCmd::MAV_CMD_USER_1,
        MavFrame::MAV_FRAME_MISSION,
        target,
    );
    user.param1 = role_code(a.role);
    user.param2 = a.target.map_or(-1.0, |t| t as f32);
    user.param3 = a.level.map_or(0.0, |l| f32::from(l.get()));
    user.param4 = match a.next_hop {
        NextHop::Edge => 0.0,
        NextHop::Uav(id) => id as f32,
    };
    user.x = a.scenario_tag.map_or(0, |t| t as i32);
    vec![wp, user]
}

/// The items an autopilot should get: everything but our USER_1 items,
/// renumbered from 0.
pub fn autopilot_items(items: &[MISSION_ITEM_INT_DATA]) -> Vec<MISSION_ITEM_INT_DATA> {
    items
        .iter()
        .filter(|i| i.command != MavCmd::MAV_CMD_USER_1)
        .enumerate()
        .map(|(seq, i)| MISSION_ITEM_INT_DATA {
            seq: seq as u16,
            current: u8::from(seq == 0),
            ..i.clone()
        })
        .collect()
}

fn whole(v: f32, what: &str, lo: f32, hi: f32) -> Result<u32, MissionDecodeError> {
    if v.fract() != 0.0 || v < lo || v > hi {
        return Err(MissionDecodeError::BadParam(format!(
            "{what} = {v}: expected a whole number in {lo}..={hi}"
        )));
    }
    Ok(v as u32)
}

/// Reads an assignment back from a received mission.
pub fn decode(
    items: &[MISSION_ITEM_INT_DATA],
    home: Home,
) -> Result<Assignment, MissionDecodeError> {
    let wp = items
        .iter()
        .find(|i| i.command == MavCmd::MAV_CMD_NAV_WAYPOINT)
        .ok_or(MissionDecodeError::NoWaypoint)?;
    // Frame 6 (`_INT`) is deprecated in current MAVLink but PX4 and MAVSDK still send it.
    #[allow(deprecated)]
    let supported = matches!(
        wp.frame,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
    );
    if !supported {
        return Err(MissionDecodeError::UnsupportedFrame(wp.frame));
    }
    let user = items
        .iter()
        .find(|i| i.command == MavCmd::MAV_CMD_USER_1)
        .ok_or(MissionDecodeError::NoAssignment)?;
    let role = match whole(user.param1, "param1 (role)", 0.0, 2.0)? {
        1 => Role::Watch,
        2 => Role::Relay,
        _ => Role::Idle,
    };
    let target = (user.param2 >= 0.0)
        .then(|| whole(user.param2, "param2 (target)", 0.0, 16_777_216.0))
        .transpose()?;
    let level = match whole(user.param3, "param3 (level)", 0.0, 100.0)? {
        0 => None,
        l => Some(
            CompressionLevel::new(l).map_err(|e| MissionDecodeError::BadParam(e.to_string()))?,
        ),
    };
    let next_hop = match whole(user.param4, "param4 (next hop)", 0.0, 255.0)? {
        0 => NextHop::Edge,
        id => NextHop::Uav(id),
    };
    if role == Role::Watch && (target.is_none() || level.is_none()) {
        return Err(MissionDecodeError::BadParam(
            "a watcher needs param2 (target) and param3 (level)".into(),
        ));
    }
    Ok(Assignment {
        position: home.to_local(wp.x, wp.y),
        altitude_m: wp.z,
        role,
        target,
        level,
        next_hop,
        scenario_tag: (user.x != 0).then_some(user.x as u32),
    })
}

impl MissionDecodeError {
    /// The `MISSION_ACK` result an uploader gets for this error.
    pub fn mission_result(&self) -> MavMissionResult {
        match self {
            Self::NoWaypoint | Self::NoAssignment => MavMissionResult::MAV_MISSION_INVALID,
            Self::UnsupportedFrame(_) => MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
            Self::BadParam(p) if p.starts_with("param1") => {
                MavMissionResult::MAV_MISSION_INVALID_PARAM1
            }
            Self::BadParam(p) if p.starts_with("param2") => {
                MavMissionResult::MAV_MISSION_INVALID_PARAM2
            }
            Self::BadParam(p) if p.starts_with("param3") => {
                MavMissionResult::MAV_MISSION_INVALID_PARAM3
            }
            Self::BadParam(p) if p.starts_with("param4") => {
                MavMissionResult::MAV_MISSION_INVALID_PARAM4
            }
            Self::BadParam(_) => MavMissionResult::MAV_MISSION_INVALID,
        }
    }
}

/// A [`crate::mav::mission_protocol::Check`] for an agent: a mission (type
/// MISSION) is accepted only if it decodes to an assignment; fences and
/// rally points pass through.
pub fn check(t: MavMissionType, items: &[MISSION_ITEM_INT_DATA]) -> Result<(), MavMissionResult> {
    if t != MavMissionType::MAV_MISSION_TYPE_MISSION {
        return Ok(());
    }
    let origin = Home {
        lat_deg: 0.0,
        lon_deg: 0.0,
    };
    decode(items, origin)
        .map(|_| ())
        .map_err(|e| e.mission_result())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const HOME: Home = Home {
        lat_deg: 47.397_742,
        lon_deg: 8.545_594,
    };

    fn watcher() -> Assignment {
        Assignment {
            position: Point::new(123.4, 56.7),
            altitude_m: 20.0,
            role: Role::Watch,
            target: Some(7),
            level: CompressionLevel::new(35).ok(),
            next_hop: NextHop::Uav(4),
            scenario_tag: Some(scenario_tag("maritime")),
        }
    }

    #[test]
    fn round_trip_with_layout() {
        let items = encode(&watcher(), HOME, (3, 191));
        assert_eq!(items.len(), 2);
        assert_eq!(items[0].command, MavCmd::MAV_CMD_NAV_WAYPOINT);
        assert_eq!(items[0].frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT);
        assert_eq!(items[1].command, MavCmd::MAV_CMD_USER_1);
        assert_eq!(
            (
                items[1].param1,
                items[1].param2,
                items[1].param3,
                items[1].param4
            ),
            (1.0, 7.0, 35.0, 4.0)
        );
        // FNV-1a("maritime"), as the item carries it.
        assert_eq!(items[1].x as u32, 0x9d86_d21f);
        let back = decode(&items, HOME).unwrap();
        assert_eq!(back.scenario_tag, Some(scenario_tag("maritime")));
        assert!(
            back.position.dist(watcher().position) < 0.02,
            "{:?}",
            back.position
        );
        assert_eq!(
            (back.role, back.target, back.level, back.next_hop),
            (Role::Watch, Some(7), watcher().level, NextHop::Uav(4))
        );
    }

    #[test]
    fn tolerates_extra_items_and_float_frame() {
        let mut items = encode(&watcher(), HOME, (3, 191));
        let mut speed = items[0].clone();
        speed.command = MavCmd::MAV_CMD_DO_CHANGE_SPEED;
        items.insert(0, speed);
        #[allow(deprecated)]
        {
            items[1].frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
        }
        assert_eq!(decode(&items, HOME).unwrap().target, Some(7));
        let ap = autopilot_items(&items);
        assert_eq!(ap.len(), 2);
        assert!(ap.iter().all(|i| i.command != MavCmd::MAV_CMD_USER_1));
        assert_eq!((ap[0].seq, ap[1].seq, ap[0].current), (0, 1, 1));
    }

    #[test]
    fn bad_items_are_named() {
        let mut items = encode(&watcher(), HOME, (3, 191));
        items[1].param3 = 150.0;
        assert!(
            matches!(decode(&items, HOME), Err(MissionDecodeError::BadParam(m)) if m.contains("param3"))
        );
        let mut items = encode(&watcher(), HOME, (3, 191));
        items[0].frame = MavFrame::MAV_FRAME_LOCAL_NED;
        assert!(matches!(
            decode(&items, HOME),
            Err(MissionDecodeError::UnsupportedFrame(_))
        ));
        assert_eq!(
            decode(&items[1..], HOME),
            Err(MissionDecodeError::NoWaypoint)
        );
        assert_eq!(
            decode(&encode(&watcher(), HOME, (3, 191))[..1], HOME),
            Err(MissionDecodeError::NoAssignment)
        );
    }

    proptest! {
        #[test]
        fn positions_survive_the_round_trip(x in 0.0f64..500.0, y in 0.0f64..500.0, hop in 0u32..255, level in 0u32..=100) {
            let a = Assignment {
                position: Point::new(x, y),
                altitude_m: 15.0,
                role: if level == 0 { Role::Relay } else { Role::Watch },
                target: (level > 0).then_some(level + 1000),
                level: CompressionLevel::new(level).ok(),
                next_hop: if hop == 0 { NextHop::Edge } else { NextHop::Uav(hop) },
                scenario_tag: (level > 0).then(|| scenario_tag(&format!("s{level}"))),
            };
            let back = decode(&encode(&a, HOME, (1, 191)), HOME).unwrap();
            prop_assert!(back.position.dist(a.position) < 0.02);
            prop_assert_eq!((back.role, back.target, back.level, back.next_hop, back.scenario_tag), (a.role, a.target, a.level, a.next_hop, a.scenario_tag));
        }
    }
}
