//! The receiving end of the MAVLink mission upload protocol, sans-IO.
//!
//! <https://mavlink.io/en/services/mission.html>: the uploader sends
//! `MISSION_COUNT`; the receiver requests every item in order with
//! `MISSION_REQUEST_INT`, and answers `MISSION_ACK` when it has them all.
//! [`MissionReceiver`] is that receiver as a state machine: messages and
//! time come in through [`MissionReceiver::handle`] and
//! [`MissionReceiver::handle_timeout`], replies and completed missions come
//! out as [`Output`]s; the caller owns the socket and the clock.
//!
//! Behaviour: items are re-requested after 1.5 s without progress, 5 times,
//! then the upload is cancelled; duplicates are ignored; an item ahead of
//! the expected one re-requests the gap; legacy `MISSION_ITEM` is accepted;
//! an unsupported frame is answered with `MAV_MISSION_UNSUPPORTED_FRAME`; a
//! second uploader during an upload gets `MAV_MISSION_DENIED`; a repeat of
//! the final item after the upload ended (our ACK was lost: the very same
//! item from the same uploader) is answered with the same ACK again; count 0 and
//! `MISSION_CLEAR_ALL` clear; on any error the previous mission is kept.
//! Each mission type (mission, fence, rally) has its own store.
//!
//! It also serves **downloads** of what it stores (a ground station such
//! as QGroundControl reads the vehicle's mission on connect; a restarted
//! edge reads each UAV's assignment, [`crate::mav::mission_download`]):
//! `MISSION_REQUEST_LIST` is answered with `MISSION_COUNT`, each
//! `MISSION_REQUEST_INT` (or legacy `MISSION_REQUEST`) with that
//! `MISSION_ITEM_INT`, a sequence number past the end with
//! `MAV_MISSION_INVALID_SEQUENCE`. Serving is stateless: any number of
//! readers, in any order, and the downloader's final `MISSION_ACK` needs no
//! answer.

// Legacy MISSION_ITEM is deprecated in MAVLink but uploaders still send it.
#![allow(deprecated)]

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA,
    MISSION_REQUEST_INT_DATA, MavFrame, MavMessage, MavMissionResult, MavMissionType,
};

/// Re-request an item after this long without progress.
pub const ITEM_TIMEOUT: Duration = Duration::from_millis(1500);
/// Re-requests before the upload is cancelled.
pub const RETRIES: u8 = 5;
/// Largest mission accepted.
pub const MAX_ITEMS: u16 = 1024;

/// A MAVLink address: (system id, component id).
pub type Peer = (u8, u8);

/// What the caller must do. (`Send` is large like every `MavMessage`; outputs
/// are few and short-lived, so boxing would buy nothing.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Send this message to `peer`.
    Send { peer: Peer, msg: MavMessage },
    /// A mission was received completely and replaces the previous one.
    Completed {
        mission_type: MavMissionType,
        items: Vec<MISSION_ITEM_INT_DATA>,
    },
    /// The store of `mission_type` was cleared.
    Cleared { mission_type: MavMissionType },
    /// An upload failed; the previous mission is kept.
    Failed {
        peer: Peer,
        reason: MavMissionResult,
    },
}

#[derive(Debug, Clone)]
struct Upload {
    peer: Peer,
    mission_type: MavMissionType,
    count: u16,
    items: Vec<MISSION_ITEM_INT_DATA>,
    last_progress: Instant,
    retries: u8,
}

/// A check a complete mission must pass before it replaces the stored one;
/// its error is the result the uploader gets.
pub type Check = fn(MavMissionType, &[MISSION_ITEM_INT_DATA]) -> Result<(), MavMissionResult>;

/// The receiver for one vehicle (system, component).
#[derive(Debug, Clone)]
pub struct MissionReceiver {
    me: Peer,
    upload: Option<Upload>,
    stores: BTreeMap<u8, Vec<MISSION_ITEM_INT_DATA>>,
    check: Option<Check>,
    /// The last finished upload (uploader, type, count, result): a repeat
    /// of its final item means our ACK was lost, and gets the ACK again.
    finished: Option<(Peer, MISSION_ITEM_INT_DATA, MavMissionResult)>,
}

fn type_key(t: MavMissionType) -> u8 {
    t as u8
}

/// `MISSION_ITEM` (float lat/lon) → `MISSION_ITEM_INT`.
pub fn item_int_from_legacy(i: &MISSION_ITEM_DATA) -> MISSION_ITEM_INT_DATA {
    #[allow(deprecated)]
    let global = matches!(
        i.frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
    );
    let scale = |v: f32| {
        if global {
            (f64::from(v) * 1e7).round() as i32
        } else {
            v as i32
        }
    };
    MISSION_ITEM_INT_DATA {
        param1: i.param1,
        param2: i.param2,
        param3: i.param3,
        param4: i.param4,
        x: scale(i.x),
        y: scale(i.y),
        z: i.z,
        seq: i.seq,
        command: i.command,
        target_system: i.target_system,
        target_component: i.target_component,
        frame: i.frame,
        current: i.current,
        autocontinue: i.autocontinue,
        mission_type: i.mission_type,
    }
}

/// `MISSION_ITEM_INT` → `MISSION_ITEM` (float lat/lon), for legacy readers.
pub fn item_legacy_from_int(i: &MISSION_ITEM_INT_DATA) -> MISSION_ITEM_DATA {
    #[allow(deprecated)]
    let global = matches!(
        i.frame,
        MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
    );
    let scale = |v: i32| {
        if global {
            (f64::from(v) / 1e7) as f32
        } else {
            v as f32
        }
    };
    MISSION_ITEM_DATA {
        param1: i.param1,
        param2: i.param2,
        param3: i.param3,
        param4: i.param4,
        x: scale(i.x),
        y: scale(i.y),
        z: i.z,
        seq: i.seq,
        command: i.command,
        target_system: i.target_system,
        target_component: i.target_component,
        frame: i.frame,
        current: i.current,
        autocontinue: i.autocontinue,
        mission_type: i.mission_type,
    }
}

#[allow(deprecated)]
fn frame_supported(f: MavFrame) -> bool {
    matches!(
        f,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_MISSION
    )
}

impl MissionReceiver {
    pub fn new(me: Peer) -> Self {
        Self {
            me,
            upload: None,
            stores: BTreeMap::new(),
            check: None,
            finished: None,
        }
    }

    /// A receiver that answers a complete mission failing `check` with the
    /// check's result and keeps the previous mission.
    pub fn with_check(me: Peer, check: Check) -> Self {
        Self {
            check: Some(check),
            ..Self::new(me)
        }
    }

    /// The current mission of a type (empty when none).
    pub fn mission(&self, t: MavMissionType) -> &[MISSION_ITEM_INT_DATA] {
        self.stores.get(&type_key(t)).map_or(&[], Vec::as_slice)
    }

    /// When [`Self::handle_timeout`] should next be called.
    pub fn poll_timeout(&self) -> Option<Instant> {
        self.upload.as_ref().map(|u| u.last_progress + ITEM_TIMEOUT)
    }

    fn ack(&self, peer: Peer, t: MavMissionType, r: MavMissionResult) -> Output {
        Output::Send {
            peer,
            msg: MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: peer.0,
                target_component: peer.1,
                mavtype: r,
                mission_type: t,
                opaque_id: 0,
            }),
        }
    }

    fn request(&self, u: &Upload) -> Output {
        Output::Send {
            peer: u.peer,
            msg: MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: u.items.len() as u16,
                target_system: u.peer.0,
                target_component: u.peer.1,
                mission_type: u.mission_type,
            }),
        }
    }

    /// A download's answer for item `seq` of `t`'s store: `MISSION_ITEM_INT`,
    /// or legacy `MISSION_ITEM` to a legacy `MISSION_REQUEST`.
    fn serve_item(&self, to: Peer, t: MavMissionType, seq: u16, legacy: bool) -> Vec<Output> {
        match self.mission(t).get(usize::from(seq)) {
            Some(i) => {
                let item = MISSION_ITEM_INT_DATA {
                    target_system: to.0,
                    target_component: to.1,
                    seq,
                    mission_type: t,
                    ..i.clone()
                };
                let msg = if legacy {
                    MavMessage::MISSION_ITEM(item_legacy_from_int(&item))
                } else {
                    MavMessage::MISSION_ITEM_INT(item)
                };
                vec![Output::Send { peer: to, msg }]
            }
            None => vec![self.ack(to, t, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)],
        }
    }

    fn fail(&mut self, peer: Peer, t: MavMissionType, r: MavMissionResult) -> Vec<Output> {
        self.upload = None;
        vec![self.ack(peer, t, r), Output::Failed { peer, reason: r }]
    }

    /// Feeds one received message from `from`.
    pub fn handle(&mut self, now: Instant, from: Peer, msg: &MavMessage) -> Vec<Output> {
        let addressed = |sys: u8, comp: u8| sys == self.me.0 && (comp == self.me.1 || comp == 0);
        match msg {
            MavMessage::MISSION_COUNT(c) if addressed(c.target_system, c.target_component) => {
                if let Some(u) = &self.upload {
                    if u.peer != from {
                        return vec![self.ack(
                            from,
                            c.mission_type,
                            MavMissionResult::MAV_MISSION_DENIED,
                        )];
                    }
                }
                if c.count == 0 {
                    self.upload = None;
                    self.finished = None;
                    self.stores.remove(&type_key(c.mission_type));
                    return vec![
                        self.ack(from, c.mission_type, MavMissionResult::MAV_MISSION_ACCEPTED),
                        Output::Cleared {
                            mission_type: c.mission_type,
                        },
                    ];
                }
                if c.count > MAX_ITEMS {
                    return self.fail(from, c.mission_type, MavMissionResult::MAV_MISSION_NO_SPACE);
                }
                self.finished = None;
                let u = Upload {
                    peer: from,
                    mission_type: c.mission_type,
                    count: c.count,
                    items: Vec::with_capacity(usize::from(c.count)),
                    last_progress: now,
                    retries: 0,
                };
                let out = vec![self.request(&u)];
                self.upload = Some(u);
                out
            }
            MavMessage::MISSION_ITEM_INT(i) if addressed(i.target_system, i.target_component) => {
                self.item(now, from, i.clone())
            }
            MavMessage::MISSION_ITEM(i) if addressed(i.target_system, i.target_component) => {
                self.item(now, from, item_int_from_legacy(i))
            }
            MavMessage::MISSION_REQUEST_LIST(r)
                if addressed(r.target_system, r.target_component) =>
            {
                vec![Output::Send {
                    peer: from,
                    msg: MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count: self.mission(r.mission_type).len() as u16,
                        target_system: from.0,
                        target_component: from.1,
                        mission_type: r.mission_type,
                        opaque_id: 0,
                    }),
                }]
            }
            MavMessage::MISSION_REQUEST_INT(r)
                if addressed(r.target_system, r.target_component) =>
            {
                self.serve_item(from, r.mission_type, r.seq, false)
            }
            MavMessage::MISSION_REQUEST(r) if addressed(r.target_system, r.target_component) => {
                self.serve_item(from, r.mission_type, r.seq, true)
            }
            MavMessage::MISSION_CLEAR_ALL(c) if addressed(c.target_system, c.target_component) => {
                self.stores.remove(&type_key(c.mission_type));
                self.finished = None;
                if self
                    .upload
                    .as_ref()
                    .is_some_and(|u| u.mission_type == c.mission_type)
                {
                    self.upload = None;
                }
                vec![
                    self.ack(from, c.mission_type, MavMissionResult::MAV_MISSION_ACCEPTED),
                    Output::Cleared {
                        mission_type: c.mission_type,
                    },
                ]
            }
            _ => Vec::new(),
        }
    }

    fn item(&mut self, now: Instant, from: Peer, item: MISSION_ITEM_INT_DATA) -> Vec<Output> {
        let Some(u) = self.upload.as_mut() else {
            // The uploader repeats its last item when our ACK was lost.
            return match &self.finished {
                Some((peer, last, r)) if *peer == from && *last == item => {
                    vec![self.ack(from, item.mission_type, *r)]
                }
                _ => Vec::new(),
            };
        };
        if u.peer != from || item.mission_type != u.mission_type {
            return Vec::new();
        }
        let expected = u.items.len() as u16;
        if item.seq < expected {
            return Vec::new(); // duplicate
        }
        if item.seq > expected {
            let u = u.clone();
            return vec![self.request(&u)]; // gap: ask again for the one we need
        }
        if !frame_supported(item.frame) {
            let t = u.mission_type;
            return self.fail(from, t, MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
        }
        u.items.push(item);
        u.last_progress = now;
        u.retries = 0;
        if u.items.len() == usize::from(u.count) {
            let Some(done) = self.upload.take() else {
                return Vec::new();
            };
            let last = done.items.last().cloned().unwrap_or_default();
            if let Some(Err(r)) = self.check.map(|c| c(done.mission_type, &done.items)) {
                self.finished = Some((from, last, r));
                return vec![
                    self.ack(from, done.mission_type, r),
                    Output::Failed {
                        peer: from,
                        reason: r,
                    },
                ];
            }
            self.finished = Some((from, last, MavMissionResult::MAV_MISSION_ACCEPTED));
            self.stores
                .insert(type_key(done.mission_type), done.items.clone());
            return vec![
                self.ack(
                    from,
                    done.mission_type,
                    MavMissionResult::MAV_MISSION_ACCEPTED,
                ),
                Output::Completed {
                    mission_type: done.mission_type,
                    items: done.items,
                },
            ];
        }
        let u = u.clone();
        vec![self.request(&u)]
    }

    /// Re-requests or cancels a stalled upload.
    pub fn handle_timeout(&mut self, now: Instant) -> Vec<Output> {
        let Some(u) = self.upload.as_mut() else {
            return Vec::new();
        };
        if now < u.last_progress + ITEM_TIMEOUT {
            return Vec::new();
        }
        if u.retries >= RETRIES {
            let (peer, t) = (u.peer, u.mission_type);
            return self.fail(peer, t, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
        }
        u.retries += 1;
        u.last_progress = now;
        let u = u.clone();
        vec![self.request(&u)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mav::mission_items::{Assignment, encode};
    use crate::planning::vocabulary::Home;
    use mavlink::dialects::common::{MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MavCmd};

    const ME: Peer = (3, 191);
    const GCS: Peer = (255, 190);
    const OTHER: Peer = (254, 1);

    fn items() -> Vec<MISSION_ITEM_INT_DATA> {
        let a = Assignment {
            position: crate::planning::geometry::Point::new(10.0, 20.0),
            altitude_m: 15.0,
            role: crate::planning::vocabulary::Role::Watch,
            target: Some(2),
            level: crate::CompressionLevel::new(30).ok(),
            next_hop: crate::planning::vocabulary::NextHop::Edge,
            scenario_tag: None,
        };
        encode(
            &a,
            Home {
                lat_deg: 45.0,
                lon_deg: 7.0,
            },
            ME,
        )
    }

    fn count(n: u16) -> MavMessage {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            target_system: ME.0,
            target_component: ME.1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        })
    }

    fn requested(out: &[Output]) -> Option<u16> {
        out.iter().find_map(|o| match o {
            Output::Send {
                msg: MavMessage::MISSION_REQUEST_INT(r),
                ..
            } => Some(r.seq),
            _ => None,
        })
    }

    fn acked(out: &[Output]) -> Option<MavMissionResult> {
        out.iter().find_map(|o| match o {
            Output::Send {
                msg: MavMessage::MISSION_ACK(a),
                ..
            } => Some(a.mavtype),
            _ => None,
        })
    }

    #[test]
    fn happy_path_with_duplicates_and_reordering() {
        let t0 = Instant::now();
        let mut rx = MissionReceiver::new(ME);
        let it = items();
        assert_eq!(requested(&rx.handle(t0, GCS, &count(2))), Some(0));
        // Item 1 before item 0: the gap is re-requested.
        assert_eq!(
            requested(&rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[1].clone()))),
            Some(0)
        );
        assert_eq!(
            requested(&rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[0].clone()))),
            Some(1)
        );
        // A duplicate of item 0 is ignored.
        assert!(
            rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[0].clone()))
                .is_empty()
        );
        let out = rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[1].clone()));
        assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
        assert!(
            out.iter()
                .any(|o| matches!(o, Output::Completed { items, .. } if items.len() == 2))
        );
        assert_eq!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION).len(),
            2
        );
        assert!(rx.poll_timeout().is_none());
    }

    #[test]
    fn a_mission_failing_the_check_is_refused_and_the_old_one_kept() {
        let t0 = Instant::now();
        let mut rx = MissionReceiver::with_check(ME, crate::mav::mission_items::check);
        let good = items();
        for m in [count(2), MavMessage::MISSION_ITEM_INT(good[0].clone())] {
            rx.handle(t0, GCS, &m);
        }
        rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(good[1].clone()));
        assert_eq!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION),
            &good[..]
        );
        // Level 250 in param3 is out of range.
        let mut bad = good.clone();
        bad[1].param3 = 250.0;
        rx.handle(t0, GCS, &count(2));
        rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(bad[0].clone()));
        let out = rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(bad[1].clone()));
        assert_eq!(
            acked(&out),
            Some(MavMissionResult::MAV_MISSION_INVALID_PARAM3)
        );
        assert!(!out.iter().any(|o| matches!(o, Output::Completed { .. })));
        assert_eq!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION),
            &good[..]
        );
        // A waypoint alone is not an assignment.
        rx.handle(t0, GCS, &count(1));
        let out = rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(good[0].clone()));
        assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_INVALID));
    }

    #[test]
    fn lost_requests_are_retried_then_cancelled_keeping_the_old_mission() {
        let t0 = Instant::now();
        let mut rx = MissionReceiver::new(ME);
        let it = items();
        rx.handle(t0, GCS, &count(2));
        rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[0].clone()));
        rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[1].clone()));
        // A second upload goes silent after COUNT.
        rx.handle(t0, GCS, &count(2));
        let mut t = t0;
        for retry in 0..RETRIES {
            assert!(
                rx.handle_timeout(t + Duration::from_millis(100)).is_empty(),
                "too early"
            );
            t += ITEM_TIMEOUT;
            assert_eq!(requested(&rx.handle_timeout(t)), Some(0), "retry {retry}");
        }
        t += ITEM_TIMEOUT;
        let out = rx.handle_timeout(t);
        assert_eq!(
            acked(&out),
            Some(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED)
        );
        assert_eq!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION).len(),
            2,
            "old mission kept"
        );
    }

    #[test]
    fn second_uploader_is_denied_and_bad_frames_refused() {
        let t0 = Instant::now();
        let mut rx = MissionReceiver::new(ME);
        rx.handle(t0, GCS, &count(2));
        assert_eq!(
            acked(&rx.handle(t0, OTHER, &count(1))),
            Some(MavMissionResult::MAV_MISSION_DENIED)
        );
        let mut bad = items()[0].clone();
        bad.frame = MavFrame::MAV_FRAME_LOCAL_NED;
        let out = rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(bad));
        assert_eq!(
            acked(&out),
            Some(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME)
        );
        assert!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION)
                .is_empty()
        );
    }

    #[test]
    fn count_zero_and_clear_all_clear_only_their_type() {
        let t0 = Instant::now();
        let mut rx = MissionReceiver::new(ME);
        let it = items();
        rx.handle(t0, GCS, &count(2));
        rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[0].clone()));
        rx.handle(t0, GCS, &MavMessage::MISSION_ITEM_INT(it[1].clone()));
        let fence_clear = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: ME.0,
            target_component: ME.1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        });
        rx.handle(t0, GCS, &fence_clear);
        assert_eq!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION).len(),
            2
        );
        let out = rx.handle(t0, GCS, &count(0));
        assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
        assert!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION)
                .is_empty()
        );
    }

    #[test]
    fn legacy_items_are_accepted_and_others_ignored() {
        let t0 = Instant::now();
        let mut rx = MissionReceiver::new(ME);
        rx.handle(t0, GCS, &count(1));
        let i = &items()[0];
        let legacy = MISSION_ITEM_DATA {
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            x: f64::from(i.x) as f32 / 1e7,
            y: f64::from(i.y) as f32 / 1e7,
            z: i.z,
            seq: 0,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: ME.0,
            target_component: ME.1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 1,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        };
        let out = rx.handle(t0, GCS, &MavMessage::MISSION_ITEM(legacy));
        assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
        let got = &rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION)[0];
        assert!((got.x - i.x).abs() < 100, "{} vs {}", got.x, i.x);
        // A COUNT for another vehicle is not ours.
        let mut other = count(3);
        if let MavMessage::MISSION_COUNT(c) = &mut other {
            c.target_system = 9;
        }
        assert!(rx.handle(t0, GCS, &other).is_empty());
    }
}
