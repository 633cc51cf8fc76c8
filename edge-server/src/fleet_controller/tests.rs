//! The fleet controller in virtual time: the edge core and N agents'
//! mission receivers exchange messages through an in-memory network that
//! drops, duplicates and delays; the clock is a number the test advances.
//! No sockets, no sleeps.

use std::collections::BTreeSet;

use a2uav_common::mav::mavlink_link::heartbeat;
use a2uav_common::mav::mission_items::{Assignment, encode};
use a2uav_common::mav::mission_protocol::{MissionReceiver, Output};
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use mavlink::dialects::common::{MavMissionResult, MavType, TIMESYNC_DATA};

use super::*;

type UploadResult = (u8, Result<(), UploadError>);

const S: Duration = Duration::from_secs(1);

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// A controller and a virtual clock.
struct Sim {
    core: FleetController,
    t0: Instant,
    t: Duration,
    actions: Vec<Action>,
}

impl Sim {
    fn new() -> Self {
        let t0 = Instant::now();
        let mut core = FleetController::new(
            ControllerConfig::default(),
            Home::default(),
            Default::default(),
        );
        core.handle_timeout(Now {
            mono: t0,
            wall_ns: 0,
        });
        Self {
            core,
            t0,
            t: Duration::ZERO,
            actions: Vec::new(),
        }
    }

    fn now(&self) -> Now {
        Now {
            mono: self.t0 + self.t,
            wall_ns: self.t.as_nanos() as i64,
        }
    }

    fn drain(&mut self) {
        while let Some(a) = self.core.poll_action() {
            self.actions.push(a);
        }
    }

    fn heartbeat(&mut self, uav: u8) {
        let hb = heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER);
        self.core.handle(
            self.now(),
            Input::Mavlink {
                from: (uav, AGENT_COMPONENT),
                msg: &hb,
            },
        );
        self.drain();
    }

    /// Runs every timeout due up to `until`, in order.
    fn advance_to(&mut self, until: Duration) {
        while let Some(d) = self.core.poll_timeout() {
            let at = d.saturating_duration_since(self.t0);
            if at > until {
                break;
            }
            self.t = self.t.max(at);
            self.core.handle_timeout(self.now());
            self.drain();
        }
        self.t = until;
        self.core.handle_timeout(self.now());
        self.drain();
    }

    /// Heartbeats from `uavs` every second from now until `until`.
    fn beat_until(&mut self, uavs: &[u8], until: Duration) {
        while self.t + S <= until {
            let next = self.t + S;
            self.advance_to(next);
            for &u in uavs {
                self.heartbeat(u);
            }
        }
        self.advance_to(until);
    }

    fn events(&self, name: &str) -> Vec<&Value> {
        self.actions
            .iter()
            .filter_map(|a| match a {
                Action::Event { name: n, data } if *n == name => Some(data),
                _ => None,
            })
            .collect()
    }

    fn repairs(&self) -> Vec<Vec<u8>> {
        self.actions
            .iter()
            .filter_map(|a| match a {
                Action::Repair { lost } => Some(lost.clone()),
                _ => None,
            })
            .collect()
    }

    fn plan(&mut self, active: &[u8]) {
        self.core.handle(
            self.now(),
            Input::Plan {
                active: active.iter().copied().collect::<BTreeSet<u8>>(),
            },
        );
        self.drain();
    }
}

#[test]
fn a_planned_uav_silent_for_lost_after_asks_for_one_repair() {
    let mut s = Sim::new();
    for u in [1, 2, 3] {
        s.heartbeat(u);
    }
    s.plan(&[1, 2]);
    // UAV 3 is not in the plan, UAV 2 goes silent at t = 0, 1 and 3 go on.
    s.beat_until(&[1], Duration::from_millis(2999));
    assert!(s.events("uav_lost").is_empty(), "not yet: {:?}", s.actions);
    // 3 s after their last heartbeat, UAVs 2 and 3 are lost.
    s.beat_until(&[1], Duration::from_secs(3));
    let lost: Vec<u64> = s
        .events("uav_lost")
        .iter()
        .map(|e| e["uav"].as_u64().unwrap())
        .collect();
    assert_eq!(lost, [2, 3]);
    assert!(s.repairs().is_empty(), "debounced: {:?}", s.repairs());
    // After the settle window: one repair, for the planned UAV only.
    s.beat_until(&[1], Duration::from_millis(3300));
    assert_eq!(s.repairs(), [vec![2]]);
    // Nothing more while UAV 1 heartbeats.
    s.beat_until(&[1], Duration::from_secs(20));
    assert_eq!(s.repairs().len(), 1);
    assert_eq!(s.events("uav_lost").len(), 2);
}

#[test]
fn losses_within_the_settle_window_are_one_repair() {
    let mut s = Sim::new();
    for u in [1, 2, 3, 4] {
        s.heartbeat(u);
    }
    s.plan(&[1, 2, 3, 4]);
    // 1 and 2 stop at t = 0, 3 at t = 0.2 s (inside the 0.3 s window).
    s.advance_to(ms(200));
    s.heartbeat(3);
    s.heartbeat(4);
    s.beat_until(&[4], Duration::from_secs(4));
    assert_eq!(s.repairs(), [vec![1, 2, 3]]);
}

#[test]
fn a_repaired_plan_that_drops_the_lost_uav_cancels_its_pending_repair() {
    let mut s = Sim::new();
    s.heartbeat(1);
    s.heartbeat(2);
    s.plan(&[1, 2]);
    s.beat_until(&[1], Duration::from_millis(3100));
    assert!(s.repairs().is_empty());
    // A plan without UAV 2 arrives inside the window (e.g. an operator's).
    s.plan(&[1]);
    s.beat_until(&[1], Duration::from_secs(5));
    assert!(s.repairs().is_empty(), "{:?}", s.repairs());
}

#[test]
fn a_flapping_uav_is_offered_back_only_once_it_is_steady() {
    let mut s = Sim::new();
    s.heartbeat(1);
    s.heartbeat(2);
    s.plan(&[1, 2]);
    // Lost at 3 s: one repair; the repaired plan leaves it out.
    s.beat_until(&[1], Duration::from_millis(3400));
    assert_eq!(s.repairs(), [vec![2]]);
    s.plan(&[1]);
    // It flaps: up 2 s, silent 4 s, three times over.
    for _ in 0..3 {
        let t = s.t;
        s.beat_until(&[1, 2], t + 2 * S);
        let t = s.t;
        s.beat_until(&[1], t + 4 * S);
    }
    assert_eq!(
        s.events("uav_seen").len(),
        2 + 3,
        "UAVs 1 and 2, then 2 three times"
    );
    assert_eq!(s.events("uav_lost").len(), 4);
    assert!(s.events("uav_rejoined").is_empty(), "never steady for 5 s");
    assert_eq!(
        s.repairs().len(),
        1,
        "out of the plan, its losses ask for nothing"
    );
    // Then steady: offered back once, 5 s after it came up.
    let up = s.t + S;
    s.beat_until(&[1, 2], up + 4 * S + ms(900));
    assert!(s.events("uav_rejoined").is_empty());
    s.beat_until(&[1, 2], up + 5 * S + ms(100));
    assert_eq!(
        s.actions
            .iter()
            .filter(|a| matches!(a, Action::Rejoined { uav: 2 }))
            .count(),
        1
    );
    let statuses = s.core.statuses(s.now().mono);
    let two = statuses.iter().find(|u| u.id == 2).unwrap();
    assert!(two.alive);
    assert_eq!(two.losses, 4);
}

#[test]
fn a_uav_first_heard_while_a_plan_runs_is_offered_once_steady() {
    let mut s = Sim::new();
    s.heartbeat(1);
    s.plan(&[1]);
    // Its position comes before its first heartbeat, as agents may send.
    let pos = MavMessage::GLOBAL_POSITION_INT(Default::default());
    s.core.handle(
        s.now(),
        Input::Mavlink {
            from: (5, AGENT_COMPONENT),
            msg: &pos,
        },
    );
    s.heartbeat(5);
    let five = |s: &Sim| {
        s.core
            .statuses(s.now().mono)
            .into_iter()
            .find(|u| u.id == 5)
            .unwrap()
    };
    assert!(five(&s).alive && !five(&s).available);
    s.beat_until(&[1, 5], Duration::from_millis(4900));
    assert!(
        !s.actions
            .iter()
            .any(|a| matches!(a, Action::Rejoined { .. }))
    );
    s.beat_until(&[1, 5], Duration::from_millis(5100));
    assert!(s.actions.contains(&Action::Rejoined { uav: 5 }));
    assert!(five(&s).available);
    // UAV 1, heard before any plan, was available at once.
    assert!(s.core.statuses(s.now().mono)[0].available);
}

#[test]
fn every_tick_sends_a_heartbeat_and_timesync_to_live_uavs_and_replies_set_offsets() {
    let mut s = Sim::new();
    s.heartbeat(7);
    s.actions.clear();
    s.advance_to(S);
    let timesyncs: Vec<(Option<u8>, i64)> = s
        .actions
        .iter()
        .filter_map(|a| match a {
            Action::Send {
                to,
                msg: MavMessage::TIMESYNC(t),
            } => Some((*to, t.ts1)),
            _ => None,
        })
        .collect();
    assert_eq!(
        timesyncs,
        [(Some(7), 1_000_000_000)],
        "one per tick, to the live UAV"
    );
    assert!(s.actions.iter().any(|a| matches!(
        a,
        Action::Send {
            to: None,
            msg: MavMessage::HEARTBEAT(_)
        }
    )));
    // The UAV's clock is 250 ms ahead; the reply comes back 20 ms later.
    s.t += ms(20);
    let reply = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 1_000_000_000 + 10_000_000 + 250_000_000,
        ts1: 1_000_000_000,
        target_system: 254,
        target_component: 190,
    });
    s.core.handle(
        s.now(),
        Input::Mavlink {
            from: (7, AGENT_COMPONENT),
            msg: &reply,
        },
    );
    let st = s.core.statuses(s.now().mono);
    assert_eq!(st[0].clock_offset_ms, Some(250.0));
}

// --- uploads over a lossy network ---------------------------------------

/// A message in flight.
struct Packet {
    at: Duration,
    to_edge: bool,
    uav: u8,
    msg: MavMessage,
}

/// Drops a packet with probability `drop`, duplicates one with `dup`
/// (a seeded xorshift, so every run is the same), delays each by `delay`
/// (+0–2 ms by queue length, so order varies).
struct Net {
    drop: f64,
    dup: f64,
    delay: Duration,
    sent: usize,
    dropped: usize,
    rng: u64,
    queue: Vec<Packet>,
}

impl Net {
    fn new(drop: f64, dup: f64, delay: Duration) -> Self {
        Self {
            drop,
            dup,
            delay,
            sent: 0,
            dropped: 0,
            rng: 0x9E37_79B9_7F4A_7C15,
            queue: Vec::new(),
        }
    }

    fn uniform(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 11) as f64 / (1u64 << 53) as f64
    }

    fn send(&mut self, at: Duration, to_edge: bool, uav: u8, msg: MavMessage) {
        self.sent += 1;
        if self.uniform() < self.drop {
            self.dropped += 1;
            return;
        }
        let copies = if self.uniform() < self.dup { 2 } else { 1 };
        for c in 0..copies {
            self.queue.push(Packet {
                at: at + self.delay + ms((self.queue.len() % 3) as u64 + c),
                to_edge,
                uav,
                msg: msg.clone(),
            });
        }
    }
}

fn assignment(uav: u8, batch: u64) -> Vec<MISSION_ITEM_INT_DATA> {
    let a = Assignment {
        position: Point::new(f64::from(uav) * 10.0, 20.0 + 5.0 * batch as f64),
        altitude_m: 10.0,
        role: Role::Relay,
        target: None,
        level: None,
        next_hop: NextHop::Edge,
        scenario_tag: None,
    };
    encode(&a, Home::default(), (uav, AGENT_COMPONENT))
}

fn deny(_: MavMissionType, _: &[MISSION_ITEM_INT_DATA]) -> Result<(), MavMissionResult> {
    Err(MavMissionResult::MAV_MISSION_DENIED)
}

/// Runs the edge core and `agents` over `net` until both batches are done
/// (or 60 virtual seconds pass); returns every batch's results and the
/// simulation (its clock and every action the core took).
fn upload_over(
    net: &mut Net,
    agents: &mut [(u8, MissionReceiver)],
    batches: Vec<Vec<u8>>,
) -> (Vec<(u64, Vec<UploadResult>)>, Sim) {
    let mut s = Sim::new();
    let ids: Vec<u8> = agents.iter().map(|a| a.0).collect();
    for &u in &ids {
        s.heartbeat(u);
    }
    let want = batches.len();
    for (i, b) in batches.into_iter().enumerate() {
        s.core.handle(
            s.now(),
            Input::Upload {
                batch: i as u64,
                missions: b.iter().map(|&u| (u, assignment(u, i as u64))).collect(),
            },
        );
    }
    let mut done = Vec::new();
    let mut next_beat = S;
    while done.len() < want && s.t < Duration::from_secs(60) {
        while let Some(a) = s.core.poll_action() {
            s.actions.push(a.clone());
            match a {
                Action::Send { to: Some(u), msg } => net.send(s.t, false, u, msg),
                Action::Send { to: None, msg } => {
                    for &u in &ids {
                        net.send(s.t, false, u, msg.clone());
                    }
                }
                Action::UploadDone { batch, results } => done.push((batch, results)),
                _ => {}
            }
        }
        // The next thing to happen: a delivery, an edge or agent timeout, a heartbeat.
        let edge = s.core.poll_timeout().map(|d| d - s.t0);
        let agent = agents
            .iter()
            .filter_map(|(_, r)| r.poll_timeout())
            .min()
            .map(|d| d - s.t0);
        let packet = net.queue.iter().map(|p| p.at).min();
        let t = [edge, agent, packet, Some(next_beat)]
            .into_iter()
            .flatten()
            .min()
            .unwrap();
        s.t = s.t.max(t);
        let now = s.now();
        if s.t >= next_beat {
            next_beat += S;
            for &u in &ids {
                let hb = heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER);
                s.core.handle(
                    now,
                    Input::Mavlink {
                        from: (u, AGENT_COMPONENT),
                        msg: &hb,
                    },
                );
            }
        }
        let (due, rest): (Vec<Packet>, Vec<Packet>) =
            net.queue.drain(..).partition(|p| p.at <= s.t);
        net.queue = rest;
        for p in due {
            if p.to_edge {
                s.core.handle(
                    now,
                    Input::Mavlink {
                        from: (p.uav, AGENT_COMPONENT),
                        msg: &p.msg,
                    },
                );
            } else if let Some((_, r)) = agents.iter_mut().find(|a| a.0 == p.uav) {
                for o in r.handle(now.mono, EDGE, &p.msg) {
                    if let Output::Send { msg, .. } = o {
                        net.send(s.t, true, p.uav, msg);
                    }
                }
            }
        }
        for (u, r) in agents.iter_mut() {
            if r.poll_timeout().is_some_and(|d| d <= now.mono) {
                for o in r.handle_timeout(now.mono) {
                    if let Output::Send { msg, .. } = o {
                        net.send(s.t, true, *u, msg);
                    }
                }
            }
        }
        if s.core.poll_timeout().is_some_and(|d| d <= now.mono) {
            s.core.handle_timeout(now);
        }
    }
    (done, s)
}

#[test]
fn two_upload_requests_back_to_back_complete_over_a_lossy_duplicating_network() {
    let mut net = Net::new(0.2, 0.15, ms(40));
    let mut agents: Vec<(u8, MissionReceiver)> = (1..=5)
        .map(|u| (u, MissionReceiver::new((u, AGENT_COMPONENT))))
        .collect();
    let (done, s) = upload_over(&mut net, &mut agents, vec![vec![1, 2, 3, 4, 5], vec![2, 4]]);
    let t = s.t;
    assert_eq!(done.len(), 2, "both batches finish (t = {t:?})");
    assert_eq!(done[0].0, 0, "in order");
    assert_eq!(done[1].0, 1);
    assert_eq!(done[0].1.len(), 5);
    assert_eq!(done[1].1.len(), 2);
    assert!(
        done.iter().flat_map(|d| &d.1).all(|r| r.1.is_ok()),
        "{done:?}"
    );
    // Every agent holds exactly its last mission: batch 1's for 2 and 4
    // (a late ACK of batch 0 cannot pass for batch 1's), batch 0's else.
    for (u, r) in &agents {
        let got = r.mission(MavMissionType::MAV_MISSION_TYPE_MISSION);
        let want = assignment(*u, u64::from([2, 4].contains(u)));
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(
                (g.x, g.y, g.command, g.param1),
                (w.x, w.y, w.command, w.param1)
            );
        }
    }
    assert!(
        net.dropped > 5 && net.sent > 40,
        "the network was exercised: {} sent, {} dropped",
        net.sent,
        net.dropped
    );
}

#[test]
fn a_uav_that_refuses_its_mission_is_reported_and_the_rest_succeed() {
    let mut net = Net::new(0.0, 0.0, ms(5));
    let mut agents = vec![
        (1, MissionReceiver::new((1, AGENT_COMPONENT))),
        (2, MissionReceiver::with_check((2, AGENT_COMPONENT), deny)),
        (3, MissionReceiver::new((3, AGENT_COMPONENT))),
    ];
    let (done, s) = upload_over(&mut net, &mut agents, vec![vec![1, 2, 3]]);
    let mut r = done[0].1.clone();
    r.sort_by_key(|x| x.0);
    assert_eq!(
        r,
        [
            (1, Ok(())),
            (
                2,
                Err(UploadError::Rejected(MavMissionResult::MAV_MISSION_DENIED))
            ),
            (3, Ok(()))
        ]
    );
    assert!(
        agents[1]
            .1
            .mission(MavMissionType::MAV_MISSION_TYPE_MISSION)
            .is_empty()
    );
    // Tried `push_attempts` times, `retry_after` apart, then excluded once.
    let tries: Vec<&Value> = s
        .events("mission_pushed")
        .into_iter()
        .filter(|e| e["uav"] == 2)
        .collect();
    assert_eq!(tries.len(), 3, "{tries:?}");
    for (i, e) in tries.iter().enumerate() {
        assert_eq!(e["attempt"], i + 1);
        assert_eq!(e["ok"], false);
        assert_eq!(e["retry"], i < 2);
    }
    let excluded = s.events("uav_excluded");
    assert_eq!(excluded.len(), 1, "only UAV 2: {excluded:?}");
    assert_eq!(excluded[0]["uav"], 2);
    assert_eq!(excluded[0]["attempts"], 3);
    assert!(s.t >= 2 * ControllerConfig::default().retry_after);
    let two = s
        .core
        .statuses(s.now().mono)
        .into_iter()
        .find(|u| u.id == 2)
        .unwrap();
    assert!(two.excluded && !two.available && two.alive, "{two:?}");
    let one = s
        .core
        .statuses(s.now().mono)
        .into_iter()
        .find(|u| u.id == 1)
        .unwrap();
    assert!(!one.excluded && one.available);
}

/// Denies the first two uploads it sees, then accepts (one test uses it).
fn deny_twice(_: MavMissionType, _: &[MISSION_ITEM_INT_DATA]) -> Result<(), MavMissionResult> {
    static SEEN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    if SEEN.fetch_add(1, std::sync::atomic::Ordering::SeqCst) < 2 {
        Err(MavMissionResult::MAV_MISSION_NO_SPACE)
    } else {
        Ok(())
    }
}

#[test]
fn a_uav_that_refuses_twice_takes_the_third_attempt_and_is_not_excluded() {
    let mut net = Net::new(0.0, 0.0, ms(5));
    let mut agents = vec![(
        4,
        MissionReceiver::with_check((4, AGENT_COMPONENT), deny_twice),
    )];
    let (done, s) = upload_over(&mut net, &mut agents, vec![vec![4]]);
    assert_eq!(done[0].1, [(4, Ok(()))]);
    let tries = s.events("mission_pushed");
    assert_eq!(
        tries.iter().map(|e| e["ok"].clone()).collect::<Vec<_>>(),
        [false, false, true]
    );
    assert!(s.events("uav_excluded").is_empty());
    assert!(
        !agents[0]
            .1
            .mission(MavMissionType::MAV_MISSION_TYPE_MISSION)
            .is_empty()
    );
    let four = s.core.statuses(s.now().mono).pop().unwrap();
    assert!(!four.excluded && four.available);
}

#[test]
fn an_excluded_uav_is_offered_again_only_after_it_is_lost_and_back_steady() {
    let mut net = Net::new(0.0, 0.0, ms(5));
    let mut agents = vec![(2, MissionReceiver::with_check((2, AGENT_COMPONENT), deny))];
    let (_, mut s) = upload_over(&mut net, &mut agents, vec![vec![2]]);
    let status = |s: &Sim| s.core.statuses(s.now().mono).pop().unwrap();
    assert!(status(&s).excluded);
    // Heartbeating on does not lift the exclusion.
    let t = s.t;
    s.beat_until(&[2], t + 10 * S);
    assert!(status(&s).excluded && !status(&s).available);
    // Silent past `lost_after`, then back: steady for `rejoin_after` first.
    let t = s.t;
    s.advance_to(t + 4 * S);
    assert!(!status(&s).alive);
    let t = s.t;
    s.heartbeat(2);
    s.beat_until(&[2], t + 4 * S);
    assert!(status(&s).excluded, "not steady yet");
    s.beat_until(&[2], t + 6 * S);
    assert!(!status(&s).excluded && status(&s).available);
    assert_eq!(s.events("uav_rejoined").len(), 1);
}

#[test]
fn a_silent_uav_times_out_without_holding_up_the_others_forever() {
    // UAV 9 is in the batch but has no receiver: every packet to it is lost.
    let mut net = Net::new(0.0, 0.0, ms(5));
    let mut agents = vec![(1, MissionReceiver::new((1, AGENT_COMPONENT)))];
    let (done, s) = upload_over(&mut net, &mut agents, vec![vec![1, 9]]);
    let t = s.t;
    assert_eq!(done.len(), 1, "the batch ends (t = {t:?})");
    let nine = done[0].1.iter().find(|r| r.0 == 9).unwrap();
    assert_eq!(nine.1, Err(UploadError::Timeout));
    assert!(done[0].1.iter().any(|r| r == &(1, Ok(()))));
}

#[test]
fn a_uav_declared_lost_mid_upload_ends_its_batch_at_once() {
    let mut s = Sim::new();
    s.heartbeat(9);
    s.core.handle(
        s.now(),
        Input::Upload {
            batch: 0,
            missions: vec![(9, assignment(9, 0))],
        },
    );
    s.drain();
    // Nothing answers and no heartbeat comes: lost at `lost_after`, and
    // the batch ends then, not after the sender's own retries (~9 s).
    s.advance_to(ControllerConfig::default().lost_after + ms(10));
    let done: Vec<_> = s
        .actions
        .iter()
        .filter_map(|a| match a {
            Action::UploadDone { batch: 0, results } => Some(results.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(done, [vec![(9, Err(UploadError::Timeout))]]);
    assert_eq!(s.events("uav_excluded").len(), 1);
    // Its sender's later timeouts conclude nothing twice.
    let t = s.t;
    s.advance_to(t + 20 * S);
    assert_eq!(s.events("uav_excluded").len(), 1);
    assert_eq!(
        s.actions
            .iter()
            .filter(|a| matches!(a, Action::UploadDone { .. }))
            .count(),
        1
    );
}

#[test]
fn a_uav_excluded_before_it_was_first_heard_is_not_available_when_it_is() {
    let mut s = Sim::new();
    s.core.handle(
        s.now(),
        Input::Upload {
            batch: 0,
            missions: vec![(5, assignment(5, 0))],
        },
    );
    s.drain();
    s.advance_to(60 * S);
    let five = s.core.statuses(s.now().mono).pop().unwrap();
    assert!(five.excluded, "{five:?}");
    s.heartbeat(5);
    let five = s.core.statuses(s.now().mono).pop().unwrap();
    assert!(five.alive && five.excluded && !five.available, "{five:?}");
}

fn level_sets(actions: &[Action], uav: u8) -> Vec<CompressionLevel> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Send { to: Some(u), msg } if *u == uav => {
                level_param::parse_set_level(msg, (uav, AGENT_COMPONENT)).and_then(Result::ok)
            }
            _ => None,
        })
        .collect()
}

fn lvl(l: u32) -> CompressionLevel {
    CompressionLevel::new(l).unwrap()
}

/// UAV `uav`'s agent answers with `A2_LEVEL` = `v` (PARAM_VALUE).
fn echo_level(s: &mut Sim, uav: u8, v: Option<CompressionLevel>) {
    let msg = level_param::level_value(v);
    s.core.handle(
        s.now(),
        Input::Mavlink {
            from: (uav, AGENT_COMPONENT),
            msg: &msg,
        },
    );
    s.drain();
}

#[test]
fn a_level_is_sent_again_until_its_value_is_echoed_and_given_up_after_five_sends() {
    let mut s = Sim::new();
    s.heartbeat(3);
    s.heartbeat(4);
    s.core.handle(
        s.now(),
        Input::SetLevels {
            levels: vec![(3, lvl(70)), (4, lvl(50))],
        },
    );
    s.drain();
    assert_eq!(level_sets(&s.actions, 3), [lvl(70)]);
    // UAV 3 echoes an old value first (not a confirmation), then 70.
    s.advance_to(ms(600));
    assert_eq!(level_sets(&s.actions, 3).len(), 2, "resent after 500 ms");
    for v in [Some(lvl(40)), Some(lvl(70))] {
        echo_level(&mut s, 3, v);
    }
    let applied = s.events("level_applied");
    assert_eq!(applied.len(), 1, "{applied:?}");
    assert_eq!(
        (applied[0]["uav"].as_u64(), applied[0]["level"].as_u64()),
        (Some(3), Some(70))
    );
    assert_eq!(applied[0]["sends"], 2);
    // UAV 4 never answers: five sends, then `level_unconfirmed`.
    s.beat_until(&[3, 4], Duration::from_secs(5));
    assert_eq!(
        level_sets(&s.actions, 3).len(),
        2,
        "no resend once confirmed"
    );
    assert_eq!(level_sets(&s.actions, 4).len(), LEVEL_TRIES as usize);
    let gave_up = s.events("level_unconfirmed");
    assert_eq!(gave_up.len(), 1, "{gave_up:?}");
    assert_eq!(gave_up[0]["uav"], 4);
    assert!(
        s.actions.iter().any(|a| *a
            == Action::LevelUnconfirmed {
                uav: 4,
                level: lvl(50)
            }),
        "the caller hears it too"
    );
}

#[test]
fn a_newer_level_replaces_one_in_flight_and_link_reports_come_out() {
    let mut s = Sim::new();
    s.heartbeat(3);
    for l in [60, 80] {
        s.core.handle(
            s.now(),
            Input::SetLevels {
                levels: vec![(3, lvl(l))],
            },
        );
        s.drain();
    }
    // The echo of the first is not the second's confirmation.
    echo_level(&mut s, 3, Some(lvl(60)));
    assert!(s.events("level_applied").is_empty());
    s.advance_to(ms(700));
    assert_eq!(level_sets(&s.actions, 3), [lvl(60), lvl(80), lvl(80)]);

    let v = LinkValues {
        goodput_bytes_per_s: Some(3e5),
        queueing_delay_s: Some(0.05),
        queued: 2,
    };
    let report = level_param::link_report(v, 1);
    s.core.handle(
        s.now(),
        Input::Mavlink {
            from: (3, AGENT_COMPONENT),
            msg: &report,
        },
    );
    // From the edge's own component or another tool: ignored.
    s.core.handle(
        s.now(),
        Input::Mavlink {
            from: (3, 1),
            msg: &report,
        },
    );
    s.drain();
    let got: Vec<(u8, LinkValues)> = s
        .actions
        .iter()
        .filter_map(|a| match a {
            Action::LinkReport { uav, values } => Some((*uav, *values)),
            _ => None,
        })
        .collect();
    assert_eq!(got.len(), 1, "{got:?}");
    assert_eq!(got[0].0, 3);
    assert_eq!(got[0].1.queued, 2);
}
