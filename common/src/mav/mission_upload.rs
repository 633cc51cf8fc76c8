//! The sending end of the MAVLink mission upload protocol, sans-IO: what the
//! edge runs for every UAV when it pushes a plan.
//!
//! [`MissionSender::start`] yields `MISSION_COUNT`; each `MISSION_REQUEST_INT`
//! (or legacy `MISSION_REQUEST`) is answered with that `MISSION_ITEM_INT`;
//! the upload ends on `MISSION_ACK`, with success only for
//! `MAV_MISSION_ACCEPTED` and the receiver's result otherwise. If the
//! receiver stays silent, `MISSION_COUNT` is sent again every 1.5 s before
//! the first request, and the upload fails after 5 silent periods.

// Legacy MISSION_REQUEST is deprecated in MAVLink but receivers still send it.
#![allow(deprecated)]

use std::time::Instant;

use mavlink::dialects::common::{
    MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavMessage, MavMissionResult, MavMissionType,
};

use crate::mav::mission_protocol::{ITEM_TIMEOUT, Peer, RETRIES};

/// How an upload ended.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UploadError {
    #[error("vehicle answered {0:?}")]
    Rejected(MavMissionResult),
    #[error("vehicle silent after {RETRIES} retries")]
    Timeout,
}

/// What the caller must do (see [`crate::mav::mission_protocol::Output`] on size).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum SenderOutput {
    Send { peer: Peer, msg: MavMessage },
    Finished(Result<(), UploadError>),
}

#[derive(Debug, Clone)]
pub struct MissionSender {
    target: Peer,
    mission_type: MavMissionType,
    items: Vec<MISSION_ITEM_INT_DATA>,
    last_activity: Instant,
    retries: u8,
    requested_any: bool,
    /// The highest item sent, repeated when the receiver falls silent (a
    /// late duplicate request for an earlier one does not move it back).
    last_item: Option<u16>,
    /// Highest item requested so far, for progress reports.
    pub progress: usize,
    done: Option<Result<(), UploadError>>,
}

impl MissionSender {
    /// An upload of `items` (renumbered and re-addressed here) to `target`.
    pub fn new(
        target: Peer,
        mission_type: MavMissionType,
        items: &[MISSION_ITEM_INT_DATA],
        now: Instant,
    ) -> Self {
        let items = items
            .iter()
            .enumerate()
            .map(|(seq, i)| MISSION_ITEM_INT_DATA {
                seq: seq as u16,
                target_system: target.0,
                target_component: target.1,
                mission_type,
                ..i.clone()
            })
            .collect();
        Self {
            target,
            mission_type,
            items,
            last_activity: now,
            retries: 0,
            requested_any: false,
            last_item: None,
            progress: 0,
            done: None,
        }
    }

    fn count(&self) -> SenderOutput {
        SenderOutput::Send {
            peer: self.target,
            msg: MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: self.items.len() as u16,
                target_system: self.target.0,
                target_component: self.target.1,
                mission_type: self.mission_type,
                opaque_id: 0,
            }),
        }
    }

    /// The first message of the upload.
    pub fn start(&mut self) -> Vec<SenderOutput> {
        vec![self.count()]
    }

    pub fn result(&self) -> Option<Result<(), UploadError>> {
        self.done
    }

    pub fn poll_timeout(&self) -> Option<Instant> {
        self.done
            .is_none()
            .then(|| self.last_activity + ITEM_TIMEOUT)
    }

    fn finish(&mut self, r: Result<(), UploadError>) -> Vec<SenderOutput> {
        self.done = Some(r);
        vec![SenderOutput::Finished(r)]
    }

    pub fn handle(&mut self, now: Instant, from: Peer, msg: &MavMessage) -> Vec<SenderOutput> {
        if self.done.is_some() || from.0 != self.target.0 {
            return Vec::new();
        }
        let seq = match msg {
            MavMessage::MISSION_REQUEST_INT(r) if r.mission_type == self.mission_type => r.seq,
            MavMessage::MISSION_REQUEST(r) if r.mission_type == self.mission_type => r.seq,
            MavMessage::MISSION_ACK(a) if a.mission_type == self.mission_type => {
                if a.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED {
                    return self.finish(Err(UploadError::Rejected(a.mavtype)));
                }
                // "Accepted" means this upload only once its final item
                // went out: earlier it is a late ACK of a previous upload.
                let complete = self.items.is_empty()
                    || self
                        .last_item
                        .is_some_and(|s| usize::from(s) + 1 == self.items.len());
                return if complete {
                    self.finish(Ok(()))
                } else {
                    Vec::new()
                };
            }
            _ => return Vec::new(),
        };
        let Some(item) = self.items.get(usize::from(seq)) else {
            return Vec::new();
        };
        self.last_activity = now;
        self.retries = 0;
        self.requested_any = true;
        self.last_item = Some(self.last_item.map_or(seq, |s| s.max(seq)));
        self.progress = self.progress.max(usize::from(seq) + 1);
        vec![SenderOutput::Send {
            peer: self.target,
            msg: MavMessage::MISSION_ITEM_INT(item.clone()),
        }]
    }

    pub fn handle_timeout(&mut self, now: Instant) -> Vec<SenderOutput> {
        if self.done.is_some() || now < self.last_activity + ITEM_TIMEOUT {
            return Vec::new();
        }
        if self.retries >= RETRIES {
            return self.finish(Err(UploadError::Timeout));
        }
        self.retries += 1;
        self.last_activity = now;
        // As the protocol asks: on silence, repeat the last message. The
        // receiver re-requests a lost item itself; a repeated final item
        // is how a lost MISSION_ACK is recovered.
        match self.last_item.and_then(|s| self.items.get(usize::from(s))) {
            Some(item) if self.requested_any => vec![SenderOutput::Send {
                peer: self.target,
                msg: MavMessage::MISSION_ITEM_INT(item.clone()),
            }],
            _ => vec![self.count()],
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mav::mission_items::{Assignment, encode};
    use crate::mav::mission_protocol::{MissionReceiver, Output};
    use crate::planning::vocabulary::Home;
    use std::time::Duration;

    const EDGE: Peer = (250, 190);
    const UAV: Peer = (3, 191);

    fn items() -> Vec<MISSION_ITEM_INT_DATA> {
        let a = Assignment {
            position: crate::planning::geometry::Point::new(40.0, 30.0),
            altitude_m: 20.0,
            role: crate::planning::vocabulary::Role::Relay,
            target: None,
            level: None,
            next_hop: crate::planning::vocabulary::NextHop::Uav(1),
            scenario_tag: None,
        };
        encode(
            &a,
            Home {
                lat_deg: 45.0,
                lon_deg: 7.0,
            },
            UAV,
        )
    }

    /// Runs sender and receiver against each other; `drop_nth` loses that
    /// message (counted over both directions).
    fn run(drop: &[usize]) -> (Option<Result<(), UploadError>>, MissionReceiver) {
        upload_over(&items(), drop)
    }

    /// Uploads `items` to a fresh receiver of UAV 3, losing the messages
    /// numbered in `drop`; the upload's result and the receiver.
    pub(crate) fn upload_over(
        items: &[MISSION_ITEM_INT_DATA],
        drop: &[usize],
    ) -> (Option<Result<(), UploadError>>, MissionReceiver) {
        let mut t = Instant::now();
        let mut tx = MissionSender::new(UAV, MavMissionType::MAV_MISSION_TYPE_MISSION, items, t);
        let mut rx = MissionReceiver::new(UAV);
        let mut to_rx: Vec<MavMessage> = tx
            .start()
            .into_iter()
            .filter_map(|o| match o {
                SenderOutput::Send { msg, .. } => Some(msg),
                SenderOutput::Finished(_) => None,
            })
            .collect();
        let mut n = 0;
        for _ in 0..200 {
            let mut to_tx = Vec::new();
            for m in to_rx.drain(..) {
                n += 1;
                if drop.contains(&n) {
                    continue;
                }
                for o in rx.handle(t, EDGE, &m) {
                    if let Output::Send { msg, .. } = o {
                        to_tx.push(msg);
                    }
                }
            }
            for m in to_tx {
                n += 1;
                if drop.contains(&n) {
                    continue;
                }
                for o in tx.handle(t, UAV, &m) {
                    if let SenderOutput::Send { msg, .. } = o {
                        to_rx.push(msg);
                    }
                }
            }
            if tx.result().is_some() {
                break;
            }
            if to_rx.is_empty() {
                t += Duration::from_millis(1600);
                for o in rx.handle_timeout(t) {
                    if let Output::Send { msg, .. } = o {
                        for o in tx.handle(t, UAV, &msg) {
                            if let SenderOutput::Send { msg, .. } = o {
                                to_rx.push(msg);
                            }
                        }
                    }
                }
                for o in tx.handle_timeout(t) {
                    if let SenderOutput::Send { msg, .. } = o {
                        to_rx.push(msg);
                    }
                }
            }
        }
        (tx.result(), rx)
    }

    #[test]
    fn upload_completes_against_our_receiver() {
        let (r, rx) = run(&[]);
        assert_eq!(r, Some(Ok(())));
        assert_eq!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION),
            items().as_slice()
        );
    }

    #[test]
    fn upload_survives_lost_messages() {
        // Lose the COUNT, then an item, then a request: retries recover.
        for drop in [&[1usize][..], &[3], &[4], &[2, 5]] {
            let (r, rx) = run(drop);
            assert_eq!(r, Some(Ok(())), "dropping {drop:?}");
            assert_eq!(
                rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION).len(),
                2
            );
        }
    }

    #[test]
    fn a_lost_final_ack_is_recovered_by_repeating_the_last_item() {
        // COUNT, REQ 0, ITEM 0, REQ 1, ITEM 1, ACK: lose the ACK (6th), and
        // both the ACK and its first repeat (6th and 8th). The receiver has
        // the mission; the sender must learn it instead of timing out.
        for drop in [&[6usize][..], &[6, 8]] {
            let (r, rx) = run(drop);
            assert_eq!(r, Some(Ok(())), "dropping {drop:?}");
            assert_eq!(
                rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION),
                items().as_slice()
            );
        }
    }

    #[test]
    fn a_repeated_final_item_gets_the_original_refusal() {
        fn deny(_: MavMissionType, _: &[MISSION_ITEM_INT_DATA]) -> Result<(), MavMissionResult> {
            Err(MavMissionResult::MAV_MISSION_DENIED)
        }
        let t = Instant::now();
        let mut rx = MissionReceiver::with_check(UAV, deny);
        let mut tx = MissionSender::new(UAV, MavMissionType::MAV_MISSION_TYPE_MISSION, &items(), t);
        let mut to_rx: Vec<MavMessage> = tx
            .start()
            .into_iter()
            .filter_map(|o| match o {
                SenderOutput::Send { msg, .. } => Some(msg),
                SenderOutput::Finished(_) => None,
            })
            .collect();
        let mut last_item = None;
        let mut acks = Vec::new();
        while let Some(m) = to_rx.pop() {
            if let MavMessage::MISSION_ITEM_INT(i) = &m {
                last_item = Some(m.clone());
                let _ = i;
            }
            for o in rx.handle(t, EDGE, &m) {
                if let Output::Send { msg, .. } = o {
                    if let MavMessage::MISSION_ACK(a) = &msg {
                        acks.push(a.mavtype);
                    } else {
                        for o in tx.handle(t, UAV, &msg) {
                            if let SenderOutput::Send { msg, .. } = o {
                                to_rx.push(msg);
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(acks, [MavMissionResult::MAV_MISSION_DENIED]);
        // The ACK "was lost": the sender repeats the final item.
        let again = rx.handle(t, EDGE, last_item.as_ref().unwrap());
        assert!(matches!(
            again.as_slice(),
            [Output::Send { msg: MavMessage::MISSION_ACK(a), .. }]
                if a.mavtype == MavMissionResult::MAV_MISSION_DENIED
        ));
        assert!(
            rx.mission(MavMissionType::MAV_MISSION_TYPE_MISSION)
                .is_empty()
        );
        // The final item of another upload (same seq, other content) is not
        // a repeat: no ACK, so it cannot complete that upload.
        let MavMessage::MISSION_ITEM_INT(mut other) = last_item.clone().unwrap() else {
            unreachable!()
        };
        other.param3 += 1.0;
        assert!(
            rx.handle(t, EDGE, &MavMessage::MISSION_ITEM_INT(other))
                .is_empty()
        );
        // An earlier item after the end is not an upload: ignored.
        let mut first = items()[0].clone();
        first.target_system = UAV.0;
        first.target_component = UAV.1;
        assert!(
            rx.handle(t, EDGE, &MavMessage::MISSION_ITEM_INT(first))
                .is_empty()
        );
    }

    #[test]
    fn a_late_duplicate_request_does_not_hide_the_real_ack() {
        let t = Instant::now();
        let mut tx = MissionSender::new(UAV, MavMissionType::MAV_MISSION_TYPE_MISSION, &items(), t);
        tx.start();
        let req = |seq| {
            MavMessage::MISSION_REQUEST_INT(mavlink::dialects::common::MISSION_REQUEST_INT_DATA {
                seq,
                target_system: EDGE.0,
                target_component: EDGE.1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            })
        };
        for seq in [0, 1, 0] {
            assert_eq!(tx.handle(t, UAV, &req(seq)).len(), 1, "item {seq} sent");
        }
        // Silence now repeats the highest item sent, not the late one.
        let again = tx.handle_timeout(t + ITEM_TIMEOUT);
        assert!(matches!(
            again.as_slice(),
            [SenderOutput::Send { msg: MavMessage::MISSION_ITEM_INT(i), .. }] if i.seq == 1
        ));
        let ack = MavMessage::MISSION_ACK(mavlink::dialects::common::MISSION_ACK_DATA {
            target_system: EDGE.0,
            target_component: EDGE.1,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        });
        assert_eq!(
            tx.handle(t, UAV, &ack),
            vec![SenderOutput::Finished(Ok(()))]
        );
    }

    #[test]
    fn a_late_accepted_ack_does_not_complete_a_new_upload() {
        let t = Instant::now();
        let mut tx = MissionSender::new(UAV, MavMissionType::MAV_MISSION_TYPE_MISSION, &items(), t);
        tx.start();
        let ack = |r| {
            MavMessage::MISSION_ACK(mavlink::dialects::common::MISSION_ACK_DATA {
                target_system: EDGE.0,
                target_component: EDGE.1,
                mavtype: r,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                opaque_id: 0,
            })
        };
        // An ACCEPTED from the previous upload, before any item went out.
        assert!(
            tx.handle(t, UAV, &ack(MavMissionResult::MAV_MISSION_ACCEPTED))
                .is_empty()
        );
        assert_eq!(tx.result(), None);
        // The real exchange then completes it.
        let (r, _) = run(&[]);
        assert_eq!(r, Some(Ok(())));
        // A refusal counts at any time.
        assert_eq!(
            tx.handle(t, UAV, &ack(MavMissionResult::MAV_MISSION_DENIED)),
            vec![SenderOutput::Finished(Err(UploadError::Rejected(
                MavMissionResult::MAV_MISSION_DENIED
            )))]
        );
    }

    #[test]
    fn error_ack_and_silence_fail_the_upload() {
        let t = Instant::now();
        let mut tx = MissionSender::new(UAV, MavMissionType::MAV_MISSION_TYPE_MISSION, &items(), t);
        tx.start();
        let ack = MavMessage::MISSION_ACK(mavlink::dialects::common::MISSION_ACK_DATA {
            target_system: EDGE.0,
            target_component: EDGE.1,
            mavtype: MavMissionResult::MAV_MISSION_NO_SPACE,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        });
        assert_eq!(
            tx.handle(t, UAV, &ack),
            vec![SenderOutput::Finished(Err(UploadError::Rejected(
                MavMissionResult::MAV_MISSION_NO_SPACE
            )))]
        );
        let mut tx = MissionSender::new(UAV, MavMissionType::MAV_MISSION_TYPE_MISSION, &items(), t);
        tx.start();
        let mut now = t;
        let mut counts = 0;
        while tx.result().is_none() {
            now += ITEM_TIMEOUT;
            counts += tx
                .handle_timeout(now)
                .iter()
                .filter(|o| matches!(o, SenderOutput::Send { .. }))
                .count();
        }
        assert_eq!(counts, usize::from(RETRIES), "COUNT resent on silence");
        assert_eq!(tx.result(), Some(Err(UploadError::Timeout)));
    }
}
