//! The agent's controller in virtual time: a test clock, the edge's
//! [`MissionSender`] and (for the autopilot path) a [`MissionReceiver`]
//! standing in for PX4's mission manager. No sockets, no sleeps.

use a2uav_common::mav::mission_items::encode;
use a2uav_common::mav::mission_upload::UploadError;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use mavlink::dialects::common::{MavMissionResult, TIMESYNC_DATA};

use super::*;

use a2uav_common::mav::EDGE;
const ME: u8 = 3;

struct Sim {
    core: UavController,
    t0: Instant,
    t: Duration,
    out: Vec<Action>,
}

impl Sim {
    /// A core started at virtual time zero.
    fn new(autopilot: bool) -> Self {
        let mut s = Self {
            core: UavController::new(UavSetup {
                system_id: ME,
                home: Home::default(),
                autopilot,
                speed: 5.0,
                energy: EnergyModel::default(),
            }),
            t0: Instant::now(),
            t: Duration::ZERO,
            out: Vec::new(),
        };
        s.core.handle_timeout(s.now());
        s.take();
        s
    }

    fn now(&self) -> Now {
        Now {
            mono: self.t0 + self.t,
            wall_ns: 1_000_000_000 + self.t.as_nanos() as i64,
        }
    }

    /// Feeds `msg` from the edge; returns the actions it caused.
    fn edge_sends(&mut self, msg: &MavMessage) -> Vec<Action> {
        self.core
            .handle(self.now(), Input::Edge { from: EDGE, msg });
        self.take()
    }

    fn take(&mut self) -> Vec<Action> {
        let mut v = Vec::new();
        while let Some(a) = self.core.poll_action() {
            v.push(a);
        }
        self.out.extend(v.iter().cloned());
        v
    }

    /// Runs every timeout up to `until`; the actions they caused.
    fn run_to(&mut self, until: Duration) -> Vec<Action> {
        let mut v = Vec::new();
        while let Some(d) = self.core.poll_timeout() {
            let at = d.saturating_duration_since(self.t0);
            if at > until {
                break;
            }
            self.t = self.t.max(at);
            self.core.handle_timeout(self.now());
            v.extend(self.take());
        }
        self.t = until;
        v
    }

    /// Uploads `items` the way the edge does; the upload's result.
    fn upload(&mut self, items: &[MISSION_ITEM_INT_DATA]) -> Result<(), UploadError> {
        let mut s = MissionSender::new(
            (ME, AGENT_COMPONENT),
            MavMissionType::MAV_MISSION_TYPE_MISSION,
            items,
            self.t0 + self.t,
        );
        let mut to_agent: Vec<MavMessage> = Vec::new();
        let mut result = None;
        let mut feed = |out: Vec<SenderOutput>, q: &mut Vec<MavMessage>| {
            for o in out {
                match o {
                    SenderOutput::Send { msg, .. } => q.push(msg),
                    SenderOutput::Finished(r) => result = Some(r),
                }
            }
        };
        feed(s.start(), &mut to_agent);
        for _ in 0..200 {
            let Some(m) = to_agent.pop() else { break };
            for a in self.edge_sends(&m) {
                if let Action::ToEdge { msg, .. } = a {
                    let now = self.t0 + self.t;
                    feed(s.handle(now, (ME, AGENT_COMPONENT), &msg), &mut to_agent);
                }
            }
        }
        result.expect("the upload ends")
    }
}

fn assignment(x: f64, level: u8) -> Assignment {
    Assignment {
        position: Point::new(x, 0.0),
        altitude_m: 10.0,
        role: Role::Watch,
        target: Some(1),
        level: a2uav_common::planning::level::CompressionLevel::new(u32::from(level)).ok(),
        next_hop: NextHop::Edge,
        scenario_tag: None,
    }
}

fn items(a: &Assignment) -> Vec<MISSION_ITEM_INT_DATA> {
    encode(a, Home::default(), (ME, AGENT_COMPONENT))
}

/// Equal up to the mission items' 1e-7° (about 1 cm) grid.
fn near(a: Point, b: Point) -> bool {
    (a.x - b.x).hypot(a.y - b.y) < 0.01
}

fn applied(v: &[Action]) -> Vec<Option<Applied>> {
    v.iter()
        .filter_map(|a| match a {
            Action::Applied(x) => Some(x.clone()),
            _ => None,
        })
        .collect()
}

fn count(v: &[Action], f: impl Fn(&MavMessage) -> bool) -> usize {
    v.iter()
        .filter(|a| matches!(a, Action::ToEdge { msg, .. } if f(msg)))
        .count()
}

#[test]
fn a_mission_is_applied_then_flown_and_on_station_at_distance_over_speed() {
    let mut s = Sim::new(false);
    s.run_to(Duration::ZERO);
    let a = assignment(50.0, 40);
    assert_eq!(s.upload(&items(&a)), Ok(()));
    let got = applied(&s.out);
    assert_eq!(got.len(), 1);
    let first = got[0].as_ref().unwrap();
    assert_eq!(first.assignment.level, a.level);
    assert_eq!(first.assignment.target, Some(1));
    assert!(!first.on_station);
    // 50 m at 5 m/s: not there at 9.8 s, there by 10.2 s.
    let early = s.run_to(Duration::from_millis(9800));
    assert!(applied(&early).is_empty(), "still flying");
    assert!(s.core.position().x > 45.0 && s.core.position().x < 50.0);
    let late = s.run_to(Duration::from_millis(10_200));
    assert_eq!(applied(&late).len(), 1);
    assert!(applied(&late)[0].as_ref().unwrap().on_station);
    assert_eq!(
        count(
            &late,
            |m| matches!(m, MavMessage::MISSION_ITEM_REACHED(r) if r.seq == 0)
        ),
        1
    );
    assert!(near(s.core.position(), Point::new(50.0, 0.0)));
}

#[test]
fn a_mission_that_is_not_an_assignment_is_refused_and_the_old_one_kept() {
    let mut s = Sim::new(false);
    s.run_to(Duration::ZERO);
    let a = assignment(20.0, 40);
    assert_eq!(s.upload(&items(&a)), Ok(()));
    // A plain waypoint mission without our USER_1 items.
    let bad = autopilot_items(&items(&assignment(90.0, 70)));
    let before = s.out.len();
    assert_eq!(
        s.upload(&bad),
        Err(UploadError::Rejected(MavMissionResult::MAV_MISSION_INVALID))
    );
    assert!(applied(&s.out[before..]).is_empty(), "nothing applied");
    let kept = &s.core.applied().unwrap().assignment;
    assert!(near(kept.position, a.position) && kept.level == a.level);
    s.run_to(Duration::from_secs(10));
    assert!(
        near(s.core.position(), Point::new(20.0, 0.0)),
        "flies the old one"
    );
}

#[test]
fn timesync_requests_are_answered_with_the_agent_wall_clock() {
    let mut s = Sim::new(false);
    s.t = Duration::from_millis(1500);
    let out = s.edge_sends(&MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 77,
        target_system: ME,
        target_component: AGENT_COMPONENT,
    }));
    assert_eq!(
        out,
        [Action::ToEdge {
            to: Some(EDGE.0),
            msg: MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 2_500_000_000,
                ts1: 77,
                target_system: EDGE.0,
                target_component: EDGE.1,
            }),
        }]
    );
    // An answer (tc1 != 0) is not a request: nothing to say.
    let out = s.edge_sends(&MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 5,
        ts1: 77,
        target_system: ME,
        target_component: AGENT_COMPONENT,
    }));
    assert!(out.is_empty());
}

#[test]
fn telemetry_runs_at_its_rates_and_a_stall_does_not_burst() {
    let mut s = Sim::new(false);
    s.run_to(Duration::from_millis(9_999));
    let v = s.out.clone();
    let hb = count(&v, |m| matches!(m, MavMessage::HEARTBEAT(_)));
    let pos = count(&v, |m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_)));
    let bat = count(&v, |m| matches!(m, MavMessage::BATTERY_STATUS(_)));
    assert_eq!((hb, pos, bat), (10, 40, 10));
    // A loop stalled for 5 s sends each message once when it wakes.
    s.t = Duration::from_secs(15);
    s.core.handle_timeout(s.now());
    let v = s.take();
    assert_eq!(count(&v, |m| matches!(m, MavMessage::HEARTBEAT(_))), 1);
    assert_eq!(
        count(&v, |m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_))),
        1
    );
    // The hover model drains the battery in virtual time.
    assert!(s.core.battery_percent() < 100.0);
}

#[test]
fn with_an_autopilot_the_waypoint_is_forwarded_and_its_arrival_followed() {
    let mut s = Sim::new(true);
    s.run_to(Duration::ZERO);
    let ap_peer: Peer = (1, 1);
    let mut px4 = MissionReceiver::new(ap_peer);
    let a = assignment(30.0, 60);
    assert_eq!(s.upload(&items(&a)), Ok(()));
    // Relay the forwarded upload between the core and the autopilot.
    let mut pending: Vec<MavMessage> = s
        .out
        .iter()
        .filter_map(|x| match x {
            Action::ToAutopilot { to: 1, msg } => Some(msg.clone()),
            _ => None,
        })
        .collect();
    let mut stored = None;
    for _ in 0..100 {
        let Some(m) = pending.pop() else { break };
        let now = s.t0 + s.t;
        for o in px4.handle(now, (ME, AGENT_COMPONENT), &m) {
            match o {
                Output::Send { msg, .. } => {
                    s.core.handle(
                        s.now(),
                        Input::Autopilot {
                            from: ap_peer,
                            msg: &msg,
                        },
                    );
                    pending.extend(s.take().into_iter().filter_map(|x| match x {
                        Action::ToAutopilot { msg, .. } => Some(msg),
                        _ => None,
                    }));
                }
                Output::Completed { items, .. } => stored = Some(items),
                _ => {}
            }
        }
    }
    let stored = stored.expect("the autopilot got the waypoint");
    let want = autopilot_items(&items(&a));
    assert_eq!(stored.len(), want.len());
    for (g, w) in stored.iter().zip(&want) {
        assert_eq!((g.command, g.x, g.y), (w.command, w.x, w.y));
    }
    // The kinematic model does not fly: position and arrival are the autopilot's.
    s.run_to(Duration::from_secs(20));
    assert!(s.core.applied().is_some_and(|a| !a.on_station));
    let (lat, lon) = Home::default().to_global(Point::new(30.0, 0.0));
    let at = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        lat,
        lon,
        ..Default::default()
    });
    s.core.handle(
        s.now(),
        Input::Autopilot {
            from: ap_peer,
            msg: &at,
        },
    );
    let reached = MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 0 });
    s.core.handle(
        s.now(),
        Input::Autopilot {
            from: ap_peer,
            msg: &reached,
        },
    );
    let v = s.take();
    assert!(s.core.applied().unwrap().on_station);
    assert_eq!(
        count(&v, |m| m == &reached),
        1,
        "arrival forwarded to the edge"
    );
    assert!((s.core.position().x - 30.0).abs() < 0.1);
}

#[test]
fn a_new_next_hop_at_the_same_place_keeps_the_uav_on_station() {
    let mut s = Sim::new(false);
    let a = assignment(20.0, 40);
    assert_eq!(s.upload(&items(&a)), Ok(()));
    s.run_to(Duration::from_secs(10));
    assert!(s.core.applied().unwrap().on_station);
    let before = s.out.len();
    let rerouted = Assignment {
        next_hop: NextHop::Uav(7),
        ..a.clone()
    };
    assert_eq!(s.upload(&items(&rerouted)), Ok(()));
    let now = applied(&s.out[before..]);
    assert_eq!(now.len(), 1);
    let now = now[0].as_ref().unwrap();
    assert!(now.on_station, "no pause: {now:?}");
    assert_eq!(now.assignment.next_hop, NextHop::Uav(7));
    assert_eq!(
        count(
            &s.out[before..],
            |m| matches!(m, MavMessage::MISSION_ITEM_REACHED(r) if r.seq == 0)
        ),
        1,
        "the edge hears it is on station"
    );
    // A new place is flown to: off station until there.
    let moved = Assignment {
        position: Point::new(40.0, 0.0),
        ..a
    };
    let before = s.out.len();
    assert_eq!(s.upload(&items(&moved)), Ok(()));
    assert!(!applied(&s.out[before..])[0].as_ref().unwrap().on_station);
}

fn level_values(v: &[Action]) -> Vec<Option<a2uav_common::CompressionLevel>> {
    v.iter()
        .filter_map(|a| match a {
            Action::ToEdge { msg, .. } => level_param::parse_level_value(msg),
            _ => None,
        })
        .collect()
}

fn lvl(l: u32) -> a2uav_common::CompressionLevel {
    a2uav_common::CompressionLevel::new(l).unwrap()
}

#[test]
fn a2_level_changes_a_watchers_level_on_station_and_is_answered() {
    let mut s = Sim::new(false);
    s.run_to(Duration::ZERO);
    assert_eq!(s.upload(&items(&assignment(10.0, 40))), Ok(()));
    s.run_to(Duration::from_secs(3));
    assert!(s.core.applied().unwrap().on_station);
    let got = s.edge_sends(&level_param::set_level((ME, AGENT_COMPONENT), lvl(70)));
    let now = applied(&got);
    assert_eq!(now.len(), 1, "{got:?}");
    let now = now[0].as_ref().unwrap();
    assert_eq!(now.assignment.level, Some(lvl(70)));
    assert!(now.on_station, "a level change does not fly the UAV");
    assert!(near(now.assignment.position, Point::new(10.0, 0.0)));
    assert_eq!(level_values(&got), vec![Some(lvl(70))]);
    assert!(got.iter().any(
        |a| matches!(a, Action::Event { name: "level_changed", data } if data["from"] == 40 && data["to"] == 70)
    ));
    // The same value again: answered, nothing re-applied.
    let again = s.edge_sends(&level_param::set_level((ME, AGENT_COMPONENT), lvl(70)));
    assert!(applied(&again).is_empty());
    assert_eq!(level_values(&again), vec![Some(lvl(70))]);
    // A read by name reports it.
    let read = MavMessage::PARAM_REQUEST_READ(mavlink::dialects::common::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: ME,
        target_component: AGENT_COMPONENT,
        param_id: level_param::LEVEL_PARAM.into(),
    });
    assert_eq!(level_values(&s.edge_sends(&read)), vec![Some(lvl(70))]);
}

#[test]
fn a_bad_a2_level_or_one_for_a_relay_is_refused_with_the_value_in_force() {
    let mut s = Sim::new(false);
    s.run_to(Duration::ZERO);
    // No assignment yet: no level, answered 0.
    let got = s.edge_sends(&level_param::set_level((ME, AGENT_COMPONENT), lvl(5)));
    assert!(applied(&got).is_empty());
    assert_eq!(level_values(&got), vec![None]);
    assert_eq!(s.upload(&items(&assignment(0.0, 40))), Ok(()));
    let mut bad = level_param::set_level((ME, AGENT_COMPONENT), lvl(5));
    if let MavMessage::PARAM_SET(p) = &mut bad {
        p.param_value = 0.5;
    }
    let got = s.edge_sends(&bad);
    assert!(applied(&got).is_empty(), "{got:?}");
    assert_eq!(level_values(&got), vec![Some(lvl(40))]);
    // Addressed to another UAV: not answered, not applied.
    let other = s.edge_sends(&level_param::set_level((ME + 1, AGENT_COMPONENT), lvl(5)));
    assert!(other.is_empty(), "{other:?}");
    assert_eq!(s.core.level(), Some(lvl(40)));
}

#[test]
fn the_uplink_measurement_is_reported_at_four_hertz_once_set() {
    let mut s = Sim::new(false);
    let is_report = |m: &MavMessage| level_param::parse_link_report(m).is_some();
    assert_eq!(count(&s.run_to(Duration::from_secs(3)), is_report), 0);
    let v = LinkValues {
        goodput_bytes_per_s: Some(600_000.0),
        queueing_delay_s: Some(0.02),
        queued: 3,
    };
    s.core.set_link(v);
    let got = s.run_to(Duration::from_millis(7_100));
    // Telemetry ticks every 250 ms from 3.25 s to 7 s.
    assert_eq!(count(&got, is_report), 16);
    let first = got
        .iter()
        .find_map(|a| match a {
            Action::ToEdge { msg, .. } => level_param::parse_link_report(msg),
            _ => None,
        })
        .unwrap();
    assert_eq!(first.queued, 3);
    assert!((first.goodput_bytes_per_s.unwrap() - 600_000.0).abs() < 1.0);
}
