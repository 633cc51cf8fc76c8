//! The reading end of the MAVLink mission protocol (download), sans-IO:
//! what a restarted edge runs to learn each UAV's assignment instead of
//! moving the fleet.
//!
//! <https://mavlink.io/en/services/mission.html#download_mission>:
//! [`MissionFetcher::start`] yields `MISSION_REQUEST_LIST`; the vehicle
//! answers `MISSION_COUNT`; every item is requested in order with
//! `MISSION_REQUEST_INT`; when the last arrives the fetcher answers
//! `MISSION_ACK` (accepted) and finishes with the items. A vehicle that
//! answers an item request with a `MISSION_ACK` error ends the download
//! with that error. On silence the last request is repeated every 1.5 s,
//! and the download fails after 5 silent periods, as uploads do. A count
//! over [`MAX_ITEMS`] is refused before anything is allocated for it.

use std::time::Instant;

use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA,
    MavMessage, MavMissionResult, MavMissionType,
};

use crate::mav::mission_protocol::{ITEM_TIMEOUT, MAX_ITEMS, Peer, RETRIES};
use crate::mav::mission_upload::UploadError;

/// What the caller must do.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum FetchOutput {
    Send {
        peer: Peer,
        msg: MavMessage,
    },
    /// The download ended: the vehicle's items (empty: it has none), or why not.
    Finished(Result<Vec<MISSION_ITEM_INT_DATA>, UploadError>),
}

/// One download from one vehicle.
#[derive(Debug, Clone)]
pub struct MissionFetcher {
    target: Peer,
    mission_type: MavMissionType,
    count: Option<u16>,
    items: Vec<MISSION_ITEM_INT_DATA>,
    last_activity: Instant,
    retries: u8,
    done: bool,
}

impl MissionFetcher {
    pub fn new(target: Peer, mission_type: MavMissionType, now: Instant) -> Self {
        Self {
            target,
            mission_type,
            count: None,
            items: Vec::new(),
            last_activity: now,
            retries: 0,
            done: false,
        }
    }

    /// The first message of the download.
    pub fn start(&mut self) -> Vec<FetchOutput> {
        vec![self.request()]
    }

    pub fn poll_timeout(&self) -> Option<Instant> {
        (!self.done).then(|| self.last_activity + ITEM_TIMEOUT)
    }

    fn send(&self, msg: MavMessage) -> FetchOutput {
        FetchOutput::Send {
            peer: self.target,
            msg,
        }
    }

    /// The request for what is missing now: the list, or the next item.
    fn request(&self) -> FetchOutput {
        match self.count {
            None => self.send(MavMessage::MISSION_REQUEST_LIST(
                MISSION_REQUEST_LIST_DATA {
                    target_system: self.target.0,
                    target_component: self.target.1,
                    mission_type: self.mission_type,
                },
            )),
            Some(_) => self.send(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: self.items.len() as u16,
                target_system: self.target.0,
                target_component: self.target.1,
                mission_type: self.mission_type,
            })),
        }
    }

    fn ack(&self, r: MavMissionResult) -> FetchOutput {
        self.send(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: self.target.0,
            target_component: self.target.1,
            mavtype: r,
            mission_type: self.mission_type,
            opaque_id: 0,
        }))
    }

    fn finish(
        &mut self,
        r: Result<Vec<MISSION_ITEM_INT_DATA>, UploadError>,
        ack: Option<MavMissionResult>,
    ) -> Vec<FetchOutput> {
        self.done = true;
        let mut out: Vec<FetchOutput> = ack.map(|a| self.ack(a)).into_iter().collect();
        out.push(FetchOutput::Finished(r));
        out
    }

    pub fn handle(&mut self, now: Instant, from: Peer, msg: &MavMessage) -> Vec<FetchOutput> {
        if self.done || from.0 != self.target.0 {
            return Vec::new();
        }
        match msg {
            // A count again, with another number, while items arrive: the
            // vehicle's mission changed under the download (its serving
            // keeps no state); start over on the new one.
            MavMessage::MISSION_COUNT(c)
                if c.mission_type == self.mission_type
                    && self.count.is_some_and(|n| n != c.count) =>
            {
                self.count = None;
                self.items.clear();
                self.handle(now, from, msg)
            }
            MavMessage::MISSION_COUNT(c)
                if c.mission_type == self.mission_type && self.count.is_none() =>
            {
                self.last_activity = now;
                self.retries = 0;
                if c.count > MAX_ITEMS {
                    let r = MavMissionResult::MAV_MISSION_NO_SPACE;
                    return self.finish(Err(UploadError::Rejected(r)), Some(r));
                }
                if c.count == 0 {
                    let ok = MavMissionResult::MAV_MISSION_ACCEPTED;
                    return self.finish(Ok(Vec::new()), Some(ok));
                }
                self.count = Some(c.count);
                self.items.reserve(usize::from(c.count));
                vec![self.request()]
            }
            MavMessage::MISSION_ITEM_INT(i) if i.mission_type == self.mission_type => {
                let Some(count) = self.count else {
                    return Vec::new();
                };
                // Duplicates and items we did not ask for yet are ignored.
                if usize::from(i.seq) != self.items.len() {
                    return Vec::new();
                }
                self.last_activity = now;
                self.retries = 0;
                self.items.push(i.clone());
                if self.items.len() == usize::from(count) {
                    let items = std::mem::take(&mut self.items);
                    return self.finish(Ok(items), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
                }
                vec![self.request()]
            }
            MavMessage::MISSION_ACK(a)
                if a.mission_type == self.mission_type
                    && a.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED =>
            {
                self.finish(Err(UploadError::Rejected(a.mavtype)), None)
            }
            _ => Vec::new(),
        }
    }

    pub fn handle_timeout(&mut self, now: Instant) -> Vec<FetchOutput> {
        if self.done || now < self.last_activity + ITEM_TIMEOUT {
            return Vec::new();
        }
        if self.retries >= RETRIES {
            return self.finish(Err(UploadError::Timeout), None);
        }
        self.retries += 1;
        self.last_activity = now;
        vec![self.request()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mav::mission_items::{Assignment, encode};
    use crate::mav::mission_protocol::{MissionReceiver, Output};
    use crate::planning::vocabulary::Home;
    use std::time::Duration;

    use crate::mav::EDGE;
    const UAV: Peer = (3, 191);
    const T: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;

    fn items() -> Vec<MISSION_ITEM_INT_DATA> {
        let a = Assignment {
            position: crate::planning::geometry::Point::new(40.0, 30.0),
            altitude_m: 20.0,
            role: crate::planning::vocabulary::Role::Watch,
            target: Some(2),
            level: crate::CompressionLevel::new(35).ok(),
            next_hop: crate::planning::vocabulary::NextHop::Uav(1),
            scenario_tag: None,
        };
        encode(&a, Home::default(), UAV)
    }

    /// A receiver holding `items`, uploaded the way the edge does.
    fn vehicle(items: &[MISSION_ITEM_INT_DATA]) -> MissionReceiver {
        let (result, r) = crate::mav::mission_upload::tests::upload_over(items, &[]);
        assert_eq!(result, Some(Ok(())));
        r
    }

    /// Runs a download against `r`, dropping the vehicle's reply number
    /// `lose` (if any); the result and the number of timeouts it took.
    fn fetch(
        r: &mut MissionReceiver,
        lose: Option<usize>,
    ) -> (Result<Vec<MISSION_ITEM_INT_DATA>, UploadError>, usize) {
        let mut now = Instant::now();
        let mut f = MissionFetcher::new(UAV, T, now);
        let mut to_vehicle: Vec<MavMessage> = Vec::new();
        let push = |out: Vec<FetchOutput>, q: &mut Vec<MavMessage>| {
            let mut done = None;
            for o in out {
                match o {
                    FetchOutput::Send { msg, .. } => q.push(msg),
                    FetchOutput::Finished(x) => done = Some(x),
                }
            }
            done
        };
        let mut replies = 0;
        let mut timeouts = 0;
        let mut out = f.start();
        for _ in 0..100 {
            if let Some(done) = push(std::mem::take(&mut out), &mut to_vehicle) {
                return (done, timeouts);
            }
            match to_vehicle.pop() {
                Some(m) => {
                    for o in r.handle(now, EDGE, &m) {
                        if let Output::Send { msg, .. } = o {
                            replies += 1;
                            if Some(replies) != lose {
                                out.extend(f.handle(now, UAV, &msg));
                            }
                        }
                    }
                }
                None => {
                    now += ITEM_TIMEOUT + Duration::from_millis(1);
                    timeouts += 1;
                    out = f.handle_timeout(now);
                }
            }
        }
        panic!("the download did not end");
    }

    #[test]
    fn a_download_returns_exactly_what_was_uploaded() {
        let want = items();
        let mut r = vehicle(&want);
        let (got, timeouts) = fetch(&mut r, None);
        let got = got.unwrap();
        assert_eq!(timeouts, 0);
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(
                (g.seq, g.command, g.x, g.y, g.z),
                (w.seq, w.command, w.x, w.y, w.z)
            );
            assert_eq!((g.param1, g.param2), (w.param1, w.param2));
            assert_eq!(
                (g.target_system, g.target_component),
                EDGE,
                "addressed to the reader"
            );
        }
        // And it decodes to the same assignment.
        let a = crate::mav::mission_items::decode(&got, Home::default()).unwrap();
        assert_eq!(a.target, Some(2));
        assert_eq!(a.level.map(|l| l.get()), Some(35));
    }

    #[test]
    fn a_lost_reply_is_requested_again_after_the_timeout() {
        for lose in 1..=3 {
            let mut r = vehicle(&items());
            let (got, timeouts) = fetch(&mut r, Some(lose));
            assert_eq!(got.unwrap().len(), items().len(), "lost reply {lose}");
            assert_eq!(timeouts, 1, "lost reply {lose}");
        }
    }

    #[test]
    fn an_empty_vehicle_gives_an_empty_mission_and_a_silent_one_a_timeout() {
        let mut r = MissionReceiver::new(UAV);
        assert_eq!(fetch(&mut r, None), (Ok(Vec::new()), 0));
        let mut f = MissionFetcher::new(UAV, T, Instant::now());
        let mut now = Instant::now();
        f.start();
        let mut n = 0;
        while f.poll_timeout().is_some() {
            now += ITEM_TIMEOUT;
            for o in f.handle_timeout(now) {
                if let FetchOutput::Finished(r) = o {
                    assert_eq!(r, Err(UploadError::Timeout));
                }
            }
            n += 1;
        }
        assert_eq!(n, usize::from(RETRIES) + 1);
    }

    #[test]
    fn bad_answers_end_the_download_with_a_clear_error() {
        let now = Instant::now();
        // A count over the limit: refused before allocating.
        let mut f = MissionFetcher::new(UAV, T, now);
        f.start();
        let huge = MavMessage::MISSION_COUNT(mavlink::dialects::common::MISSION_COUNT_DATA {
            count: MAX_ITEMS + 1,
            target_system: EDGE.0,
            target_component: EDGE.1,
            mission_type: T,
            opaque_id: 0,
        });
        let out = f.handle(now, UAV, &huge);
        assert_eq!(
            out.last(),
            Some(&FetchOutput::Finished(Err(UploadError::Rejected(
                MavMissionResult::MAV_MISSION_NO_SPACE
            ))))
        );
        // A vehicle that answers an item request with an error.
        let mut f = MissionFetcher::new(UAV, T, now);
        f.start();
        let nack = MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: EDGE.0,
            target_component: EDGE.1,
            mavtype: MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            mission_type: T,
            opaque_id: 0,
        });
        assert_eq!(
            f.handle(now, UAV, &nack),
            [FetchOutput::Finished(Err(UploadError::Rejected(
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE
            )))]
        );
        // Another vehicle's answer is not ours.
        let mut f = MissionFetcher::new(UAV, T, now);
        f.start();
        assert!(f.handle(now, (9, 191), &nack).is_empty());
    }

    #[test]
    fn a_mission_that_changes_under_the_download_is_read_again_whole() {
        let now = Instant::now();
        let mut f = MissionFetcher::new(UAV, T, now);
        f.start();
        let count = |n: u16| {
            MavMessage::MISSION_COUNT(mavlink::dialects::common::MISSION_COUNT_DATA {
                count: n,
                target_system: EDGE.0,
                target_component: EDGE.1,
                mission_type: T,
                opaque_id: 0,
            })
        };
        let item = |seq: u16| {
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                seq,
                mission_type: T,
                ..items()[0].clone()
            })
        };
        f.handle(now, UAV, &count(3));
        f.handle(now, UAV, &item(0));
        // The vehicle now holds two items; the next count says so.
        let out = f.handle(now, UAV, &count(2));
        assert!(
            matches!(&out[..], [FetchOutput::Send { msg: MavMessage::MISSION_REQUEST_INT(r), .. }] if r.seq == 0),
            "starts over: {out:?}"
        );
        f.handle(now, UAV, &item(0));
        let out = f.handle(now, UAV, &item(1));
        assert!(
            matches!(out.last(), Some(FetchOutput::Finished(Ok(v))) if v.len() == 2),
            "{out:?}"
        );
    }

    #[test]
    fn the_receiver_refuses_a_request_past_the_end() {
        let mut r = vehicle(&items());
        let past = MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: 99,
            target_system: UAV.0,
            target_component: UAV.1,
            mission_type: T,
        });
        let out = r.handle(Instant::now(), EDGE, &past);
        assert!(
            matches!(&out[..], [Output::Send { msg: MavMessage::MISSION_ACK(a), .. }]
                if a.mavtype == MavMissionResult::MAV_MISSION_INVALID_SEQUENCE),
            "{out:?}"
        );
    }
}
