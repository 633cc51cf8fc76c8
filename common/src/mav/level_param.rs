//! Closed-loop compression over MAVLink: what each hop's uplink carries
//! goes to the edge, and the edge's level controller
//! (`edge-server/src/level_controller.rs`) sets watchers' levels.
//!
//! - **Link report**, agent → edge, 4 Hz: `DEBUG_VECT` named `A2_LINK`,
//!   `x` = goodput (bytes per busy second, NaN when no send ended in the
//!   last 2 s: nothing sent yet, or a stalled hop),
//!   `y` = mean queueing delay (s, NaN when no task began sending in the
//!   window), `z` = tasks waiting. One `DEBUG_VECT` rather than three
//!   `NAMED_VALUE_FLOAT`s: the three values of one report arrive together
//!   or not at all, and a ground station plots it as it is.
//! - **Level**, edge → watcher: the parameter `A2_LEVEL` (1 = best quality
//!   … 100) through the MAVLink parameter protocol: `PARAM_SET`, answered
//!   by `PARAM_VALUE` with the value in force (the new one, or the old one
//!   when the set is refused); the sender repeats its `PARAM_SET` until a
//!   `PARAM_VALUE` shows the value. QGroundControl lists and edits it like
//!   any parameter (`PARAM_REQUEST_LIST` and `PARAM_REQUEST_READ` are
//!   answered). Typed `MAV_PARAM_TYPE_REAL32`: parameters travel as floats,
//!   and an integer type would leave ground stations to guess between the
//!   byte-wise and the C-cast encoding; every level is exact in an `f32`.
//!   A UAV with no level (a relay, an idle UAV) reports 0.
//!
//! A new mission sets the level again (its `USER_1` item carries the
//! plan's level); `A2_LEVEL` changes it between missions.

use mavlink::dialects::common::{
    DEBUG_VECT_DATA, MavMessage, MavParamType, PARAM_SET_DATA, PARAM_VALUE_DATA,
};

use crate::mav::mission_protocol::Peer;
use crate::planning::level::CompressionLevel;

/// `DEBUG_VECT.name` of a link report.
pub const LINK_REPORT: &str = "A2_LINK";
/// The level parameter's id.
pub const LEVEL_PARAM: &str = "A2_LEVEL";

/// What one hop's uplink measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkValues {
    pub goodput_bytes_per_s: Option<f64>,
    pub queueing_delay_s: Option<f64>,
    pub queued: u64,
}

fn nan_none(v: Option<f64>) -> f32 {
    v.map_or(f32::NAN, |v| v as f32)
}

fn finite(v: f32) -> Option<f64> {
    (v.is_finite() && v >= 0.0).then_some(f64::from(v))
}

/// The `DEBUG_VECT` carrying `v`.
pub fn link_report(v: LinkValues, time_usec: u64) -> MavMessage {
    MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
        time_usec,
        x: nan_none(v.goodput_bytes_per_s),
        y: nan_none(v.queueing_delay_s),
        z: v.queued as f32,
        name: LINK_REPORT.into(),
    })
}

/// A link report's values; `None` for any other message. Negative or
/// non-finite measurements read as missing.
pub fn parse_link_report(msg: &MavMessage) -> Option<LinkValues> {
    let MavMessage::DEBUG_VECT(d) = msg else {
        return None;
    };
    if d.name.to_str() != Ok(LINK_REPORT) {
        return None;
    }
    Some(LinkValues {
        goodput_bytes_per_s: finite(d.x),
        queueing_delay_s: finite(d.y),
        queued: finite(d.z).map_or(0, |q| q.min(f64::from(u32::MAX)) as u64),
    })
}

/// `PARAM_SET A2_LEVEL = level` to `to`.
pub fn set_level(to: Peer, level: CompressionLevel) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from(level.get()),
        target_system: to.0,
        target_component: to.1,
        param_id: LEVEL_PARAM.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// What a `PARAM_SET` of `A2_LEVEL` addressed to `me` asks for: the level,
/// or the value that is not one. `None`: not such a set.
pub fn parse_set_level(msg: &MavMessage, me: Peer) -> Option<Result<CompressionLevel, f32>> {
    let MavMessage::PARAM_SET(s) = msg else {
        return None;
    };
    if s.target_system != me.0
        || (s.target_component != me.1 && s.target_component != 0)
        || s.param_id.to_str() != Ok(LEVEL_PARAM)
    {
        return None;
    }
    let v = s.param_value;
    Some(if v.fract() == 0.0 && (1.0..=100.0).contains(&v) {
        CompressionLevel::new(v as u32).map_err(|_| v)
    } else {
        Err(v)
    })
}

/// `PARAM_VALUE A2_LEVEL` (0 for no level): the answer to a set or a read.
pub fn level_value(level: Option<CompressionLevel>) -> MavMessage {
    MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: level.map_or(0.0, |l| f32::from(l.get())),
        param_count: 1,
        param_index: 0,
        param_id: LEVEL_PARAM.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// The level a `PARAM_VALUE A2_LEVEL` reports (`Some(None)`: no level);
/// `None` for any other message.
pub fn parse_level_value(msg: &MavMessage) -> Option<Option<CompressionLevel>> {
    let MavMessage::PARAM_VALUE(p) = msg else {
        return None;
    };
    if p.param_id.to_str() != Ok(LEVEL_PARAM) {
        return None;
    }
    let v = p.param_value;
    Some(if v.fract() == 0.0 && v >= 1.0 {
        CompressionLevel::new(v as u32).ok()
    } else {
        None
    })
}

/// Whether `msg` asks `me` for its parameters (`PARAM_REQUEST_LIST`) or for
/// `A2_LEVEL` (`PARAM_REQUEST_READ` by name or by index 0).
pub fn asks_for_level(msg: &MavMessage, me: Peer) -> bool {
    let to_me = |sys: u8, comp: u8| sys == me.0 && (comp == me.1 || comp == 0);
    match msg {
        MavMessage::PARAM_REQUEST_LIST(r) => to_me(r.target_system, r.target_component),
        MavMessage::PARAM_REQUEST_READ(r) => {
            to_me(r.target_system, r.target_component)
                && if r.param_index < 0 {
                    r.param_id.to_str() == Ok(LEVEL_PARAM)
                } else {
                    r.param_index == 0
                }
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA};

    const ME: Peer = (3, 191);

    fn level(l: u32) -> CompressionLevel {
        CompressionLevel::new(l).unwrap()
    }

    #[test]
    fn a_link_report_round_trips_with_missing_values_as_nan() {
        let v = LinkValues {
            goodput_bytes_per_s: Some(612_345.0),
            queueing_delay_s: None,
            queued: 7,
        };
        let m = link_report(v, 42);
        let MavMessage::DEBUG_VECT(d) = &m else {
            panic!("{m:?}")
        };
        assert!(d.y.is_nan());
        assert_eq!(parse_link_report(&m), Some(v));
    }

    #[test]
    fn other_debug_vectors_and_garbage_values_are_not_reports() {
        let mut d = DEBUG_VECT_DATA {
            name: "OTHER".into(),
            ..DEBUG_VECT_DATA::default()
        };
        assert_eq!(parse_link_report(&MavMessage::DEBUG_VECT(d.clone())), None);
        d.name = LINK_REPORT.into();
        (d.x, d.y, d.z) = (-5.0, f32::INFINITY, f32::NAN);
        assert_eq!(
            parse_link_report(&MavMessage::DEBUG_VECT(d)),
            Some(LinkValues::default())
        );
    }

    #[test]
    fn a_level_set_round_trips_and_bad_values_are_named() {
        let m = set_level(ME, level(40));
        assert_eq!(parse_set_level(&m, ME), Some(Ok(level(40))));
        // Addressed to another UAV, or another parameter: not ours.
        assert_eq!(parse_set_level(&m, (4, 191)), None);
        let MavMessage::PARAM_SET(mut s) = m else {
            unreachable!()
        };
        for bad in [0.0, 101.0, 2.5, f32::NAN, -1.0] {
            s.param_value = bad;
            let r = parse_set_level(&MavMessage::PARAM_SET(s.clone()), ME);
            assert!(
                matches!(r, Some(Err(v)) if v.to_bits() == bad.to_bits()),
                "{bad}: {r:?}"
            );
        }
        s.param_id = "A2_OTHER".into();
        assert_eq!(parse_set_level(&MavMessage::PARAM_SET(s), ME), None);
    }

    #[test]
    fn a_level_value_round_trips_and_zero_is_no_level() {
        assert_eq!(
            parse_level_value(&level_value(Some(level(7)))),
            Some(Some(level(7)))
        );
        assert_eq!(parse_level_value(&level_value(None)), Some(None));
        assert_eq!(
            parse_level_value(&link_report(LinkValues::default(), 0)),
            None
        );
    }

    #[test]
    fn reads_by_name_or_index_and_lists_ask_for_the_level() {
        let read = |index: i16, id: &str, sys: u8| {
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: index,
                target_system: sys,
                target_component: 191,
                param_id: id.into(),
            })
        };
        assert!(asks_for_level(&read(-1, LEVEL_PARAM, 3), ME));
        assert!(asks_for_level(&read(0, "", 3), ME));
        assert!(!asks_for_level(&read(1, "", 3), ME));
        assert!(!asks_for_level(&read(-1, "SYSID", 3), ME));
        assert!(!asks_for_level(&read(-1, LEVEL_PARAM, 4), ME));
        let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 3,
            target_component: 0,
        });
        assert!(asks_for_level(&list, ME));
    }
}
