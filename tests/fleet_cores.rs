//! The edge's fleet controller and the agents' controllers, together, in
//! virtual time: the real sans-IO cores of both daemons exchange MAVLink
//! messages through an in-memory network that drops, duplicates and
//! delays; the clock is a number the test advances. No sockets, no sleeps.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use a2uav_agent::flight::EnergyModel;
use a2uav_agent::uav_controller::{self as agent, UavController, UavSetup};
use a2uav_common::mav::mission_items::{Assignment, autopilot_items, encode};
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::vocabulary::{Home, NextHop, Role};
use a2uav_edge::fleet_controller::{
    AGENT_COMPONENT, Action, ControllerConfig, EDGE, FleetController, Input, Now,
};
use mavlink::dialects::common::{MISSION_ITEM_INT_DATA, MavMessage};
use serde_json::Value;

struct Packet {
    at: Duration,
    /// `None`: to the edge; `Some(n)`: to UAV n.
    to: Option<u8>,
    from: u8,
    msg: MavMessage,
}

/// The fleet: one edge core, N agent cores, a lossy network.
struct World {
    t0: Instant,
    t: Duration,
    edge: FleetController,
    agents: Vec<(u8, UavController, bool)>,
    queue: Vec<Packet>,
    drop: f64,
    dup: f64,
    delay: Duration,
    rng: u64,
    edge_actions: Vec<Action>,
}

impl World {
    fn new(uavs: &[u8], drop: f64, dup: f64) -> Self {
        let t0 = Instant::now();
        Self {
            t0,
            t: Duration::ZERO,
            edge: FleetController::new(
                ControllerConfig::default(),
                Home::default(),
                Default::default(),
            ),
            agents: uavs
                .iter()
                .map(|&id| {
                    let setup = UavSetup {
                        system_id: id,
                        home: Home::default(),
                        autopilot: false,
                        speed: 5.0,
                        energy: EnergyModel::default(),
                    };
                    (id, UavController::new(setup), true)
                })
                .collect(),
            queue: Vec::new(),
            drop,
            dup,
            delay: Duration::from_millis(20),
            rng: 0x2545_F491_4F6C_DD1D,
            edge_actions: Vec::new(),
        }
    }

    fn now(&self) -> (agent::Now, Now) {
        let mono = self.t0 + self.t;
        let wall_ns = self.t.as_nanos() as i64;
        (agent::Now { mono, wall_ns }, Now { mono, wall_ns })
    }

    fn uniform(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 11) as f64 / (1u64 << 53) as f64
    }

    fn send(&mut self, from: u8, to: Option<u8>, msg: MavMessage) {
        if self.uniform() < self.drop {
            return;
        }
        let copies = if self.uniform() < self.dup { 2 } else { 1 };
        for c in 0..copies {
            let jitter = Duration::from_millis((self.queue.len() % 3) as u64 + c);
            self.queue.push(Packet {
                at: self.t + self.delay + jitter,
                to,
                from,
                msg: msg.clone(),
            });
        }
    }

    /// Routes everything the cores asked to send.
    fn flush(&mut self) {
        while let Some(a) = self.edge.poll_action() {
            match &a {
                Action::Send { to: Some(u), msg } => self.send(EDGE.0, Some(*u), msg.clone()),
                Action::Send { to: None, msg } => {
                    let ids: Vec<u8> = self.agents.iter().map(|a| a.0).collect();
                    for u in ids {
                        self.send(EDGE.0, Some(u), msg.clone());
                    }
                }
                _ => {}
            }
            self.edge_actions.push(a);
        }
        let mut out = Vec::new();
        for (id, core, up) in &mut self.agents {
            while let Some(a) = core.poll_action() {
                // A dead UAV's computer says nothing.
                if let (true, agent::Action::ToEdge { msg, .. }) = (*up, a) {
                    out.push((*id, msg));
                }
            }
        }
        for (id, msg) in out {
            self.send(id, None, msg);
        }
    }

    /// Runs the world until `until`.
    fn run_to(&mut self, until: Duration) {
        loop {
            self.flush();
            let edge = self.edge.poll_timeout().map(|d| d - self.t0);
            let agents = self
                .agents
                .iter()
                .filter(|a| a.2)
                .filter_map(|a| a.1.poll_timeout())
                .min()
                .map(|d| d - self.t0);
            let packet = self.queue.iter().map(|p| p.at).min();
            let Some(next) = [edge, agents, packet].into_iter().flatten().min() else {
                break;
            };
            if next > until {
                break;
            }
            self.t = self.t.max(next);
            let (an, en) = self.now();
            let (due, rest): (Vec<Packet>, Vec<Packet>) =
                self.queue.drain(..).partition(|p| p.at <= self.t);
            self.queue = rest;
            for p in due {
                match p.to {
                    None => self.edge.handle(
                        en,
                        Input::Mavlink {
                            from: (p.from, AGENT_COMPONENT),
                            msg: &p.msg,
                        },
                    ),
                    Some(u) => {
                        if let Some((_, core, true)) = self.agents.iter_mut().find(|a| a.0 == u) {
                            core.handle(
                                an,
                                agent::Input::Edge {
                                    from: EDGE,
                                    msg: &p.msg,
                                },
                            );
                        }
                    }
                }
            }
            for (_, core, up) in &mut self.agents {
                if *up && core.poll_timeout().is_some_and(|d| d <= an.mono) {
                    core.handle_timeout(an);
                }
            }
            if self.edge.poll_timeout().is_some_and(|d| d <= en.mono) {
                self.edge.handle_timeout(en);
            }
        }
        self.t = self.t.max(until);
    }

    fn agent(&self, id: u8) -> &UavController {
        &self
            .agents
            .iter()
            .find(|a| a.0 == id)
            .expect("a UAV of the world")
            .1
    }

    fn kill(&mut self, id: u8) {
        self.agents
            .iter_mut()
            .find(|a| a.0 == id)
            .expect("a UAV of the world")
            .2 = false;
    }

    fn events(&self, name: &str) -> Vec<&Value> {
        self.edge_actions
            .iter()
            .filter_map(|a| match a {
                Action::Event { name: n, data } if *n == name => Some(data),
                _ => None,
            })
            .collect()
    }

    fn upload(&mut self, batch: u64, missions: Vec<(u8, Vec<MISSION_ITEM_INT_DATA>)>) {
        let (_, en) = self.now();
        self.edge.handle(en, Input::Upload { batch, missions });
    }

    fn done(
        &self,
        batch: u64,
    ) -> Option<
        &Vec<(
            u8,
            Result<(), a2uav_common::mav::mission_upload::UploadError>,
        )>,
    > {
        self.edge_actions.iter().find_map(|a| match a {
            Action::UploadDone { batch: b, results } if *b == batch => Some(results),
            _ => None,
        })
    }
}

fn watcher(uav: u8, x: f64, level: u32) -> Vec<MISSION_ITEM_INT_DATA> {
    let a = Assignment {
        position: Point::new(x, 30.0),
        altitude_m: 10.0,
        role: Role::Watch,
        target: Some(u32::from(uav)),
        level: a2uav_common::planning::level::CompressionLevel::new(level).ok(),
        next_hop: NextHop::Edge,
        scenario_tag: None,
    };
    encode(&a, Home::default(), (uav, AGENT_COMPONENT))
}

const S: Duration = Duration::from_secs(1);

#[test]
fn a_fleet_takes_its_missions_flies_them_and_a_lost_uav_asks_for_one_repair() {
    let mut w = World::new(&[1, 2, 3, 4], 0.1, 0.05);
    w.run_to(2 * S);
    let missions: Vec<_> = (1..=4)
        .map(|u| (u, watcher(u, f64::from(u) * 10.0, 50)))
        .collect();
    w.upload(0, missions);
    let (_, en) = w.now();
    w.edge.handle(
        en,
        Input::Plan {
            active: BTreeSet::from([1, 2, 3, 4]),
        },
    );
    w.run_to(30 * S);
    let done = w.done(0).expect("the batch ends");
    assert!(done.iter().all(|r| r.1.is_ok()), "{done:?}");
    // Everyone flew its waypoint (at most 43 m at 5 m/s) and the edge heard it.
    for u in 1..=4u8 {
        let a = w.agent(u).applied().expect("applied");
        assert!(a.on_station, "UAV {u}");
        assert_eq!(a.assignment.target, Some(u32::from(u)));
        let p = w.agent(u).position();
        assert!((p.x - f64::from(u) * 10.0).abs() < 0.01 && (p.y - 30.0).abs() < 0.01);
    }
    assert_eq!(w.events("uav_on_station").len(), 4);
    let statuses = w.edge.statuses(w.t0 + w.t);
    for s in &statuses {
        let p = s.position.expect("telemetry arrived");
        assert!((p[0] - f64::from(s.id) * 10.0).abs() < 0.5, "{s:?}");
        assert!(s.clock_offset_ms.is_some(), "TIMESYNC answered: {s:?}");
    }
    assert!(
        w.events("uav_lost").is_empty(),
        "no false loss at 10 % drop"
    );
    // A restarted edge reads every mission back over the same lossy link.
    let (_, en) = w.now();
    w.edge.handle(
        en,
        Input::Download {
            batch: 7,
            uavs: vec![1, 2, 3, 4],
        },
    );
    let downloaded = |w: &World| {
        w.edge_actions
            .iter()
            .any(|a| matches!(a, Action::Downloaded { batch: 7, .. }))
    };
    let until = w.t + 20 * S;
    while !downloaded(&w) && w.t < until {
        let next = w.t + Duration::from_millis(100);
        w.run_to(next);
    }
    let read: Vec<_> = w
        .edge_actions
        .iter()
        .find_map(|a| match a {
            Action::Downloaded { batch: 7, results } => Some(results.clone()),
            _ => None,
        })
        .expect("the download batch ends");
    assert_eq!(read.len(), 4);
    for (u, r) in read {
        let items = r.unwrap_or_else(|e| panic!("UAV {u}: {e}"));
        let a = a2uav_common::mav::mission_items::decode(&items, Home::default()).unwrap();
        assert_eq!(a.target, Some(u32::from(u)));
        assert_eq!(a.level.map(|l| l.get()), Some(50));
        assert!((a.position.x - f64::from(u) * 10.0).abs() < 0.01);
    }
    assert!(w.events("uav_lost").is_empty(), "no false loss");
    // UAV 2 dies: one repair, after lost_after and before lost_after + 1 s.
    w.kill(2);
    let died = w.t;
    let mut repaired_at = None;
    while w.t < died + 10 * S && repaired_at.is_none() {
        let next = w.t + Duration::from_millis(50);
        w.run_to(next);
        if w.edge_actions
            .iter()
            .any(|a| matches!(a, Action::Repair { .. }))
        {
            repaired_at = Some(w.t - died);
        }
    }
    let after = repaired_at.expect("a repair was asked for");
    let cfg = ControllerConfig::default();
    assert!(
        after >= cfg.lost_after - S && after <= cfg.lost_after + S,
        "{after:?}"
    );
    let repairs: Vec<_> = w
        .edge_actions
        .iter()
        .filter_map(|a| match a {
            Action::Repair { lost } => Some(lost.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(repairs, [vec![2]]);
    w.run_to(w.t + 10 * S);
    let lost = w.events("uav_lost");
    assert_eq!(lost.len(), 1, "only UAV 2: {lost:?}");
    assert_eq!(lost[0]["uav"], 2);
    let silent = lost[0]["silent_s"].as_f64().unwrap_or(0.0);
    assert!(
        silent >= cfg.lost_after.as_secs_f64() && silent < cfg.lost_after.as_secs_f64() + 0.1,
        "declared lost lost_after after its last heartbeat: {silent}"
    );
}

#[test]
fn a_uav_that_refuses_its_new_mission_keeps_the_old_one_and_is_excluded_after_three_tries() {
    let mut w = World::new(&[1, 3], 0.05, 0.05);
    w.run_to(2 * S);
    w.upload(
        0,
        vec![(1, watcher(1, 10.0, 50)), (3, watcher(3, 20.0, 40))],
    );
    w.run_to(20 * S);
    assert!(w.done(0).unwrap().iter().all(|r| r.1.is_ok()));
    // A new plan: UAV 1 moves; UAV 3 gets a mission that is not an
    // assignment (a plain waypoint list): its agent refuses it.
    let bad = autopilot_items(&watcher(3, 60.0, 90));
    w.upload(1, vec![(1, watcher(1, 15.0, 60)), (3, bad)]);
    w.run_to(60 * S);
    let mut done = w.done(1).expect("the batch ends").clone();
    done.sort_by_key(|r| r.0);
    assert!(done[0].1.is_ok());
    assert!(done[1].1.is_err(), "{done:?}");
    // The refusing UAV still flies its old assignment, at its old level.
    let three = w.agent(3).applied().unwrap();
    assert_eq!(three.assignment.level.map(|l| l.get()), Some(40));
    assert!((w.agent(3).position().x - 20.0).abs() < 0.01);
    assert_eq!(
        w.agent(1)
            .applied()
            .unwrap()
            .assignment
            .level
            .map(|l| l.get()),
        Some(60)
    );
    // Retried, then excluded once, with an event; the other UAV untouched.
    let tries: Vec<_> = w
        .events("mission_pushed")
        .into_iter()
        .filter(|e| e["uav"] == 3 && e["ok"] == false)
        .collect();
    assert_eq!(tries.len(), 3, "{tries:?}");
    let excluded = w.events("uav_excluded");
    assert_eq!(excluded.len(), 1);
    assert_eq!(excluded[0]["uav"], 3);
    let st = w.edge.statuses(w.t0 + w.t);
    let s3 = st.iter().find(|s| s.id == 3).unwrap();
    assert!(s3.excluded && !s3.available && s3.alive);
    assert!(st.iter().find(|s| s.id == 1).unwrap().available);
}
