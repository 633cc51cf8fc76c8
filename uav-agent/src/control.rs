//! The agent's MAVLink control plane: system id N, component 191 (onboard
//! computer).
//!
//! - Heartbeat at 1 Hz (`MAV_TYPE_ONBOARD_CONTROLLER`, `MAV_AUTOPILOT_INVALID`).
//! - Receives missions with [`MissionReceiver`]; a complete mission that
//!   decodes to an [`Assignment`] is applied: the data plane gets the new
//!   level, target and next hop, and the UAV flies to the waypoint. A
//!   mission that does not decode is refused in the `MISSION_ACK` and the
//!   current assignment is kept.
//! - Flies either with the built-in [`Kinematic`] model or by forwarding the
//!   waypoint (without our `USER_1` items) to an autopilot endpoint with
//!   [`MissionSender`], then following its `GLOBAL_POSITION_INT` and
//!   `MISSION_ITEM_REACHED`.
//! - Streams `GLOBAL_POSITION_INT` at 4 Hz, `BATTERY_STATUS` at 1 Hz and
//!   `MISSION_ITEM_REACHED` on arrival; answers `TIMESYNC` requests so the
//!   edge can correct task creation times for our clock offset.
//!
//! Every applied assignment is also one JSON line on stdout
//! (`{"event":"assignment", ...}`).

use std::io;
use std::time::{Duration, Instant};

use a2uav_common::events::emit;
use a2uav_common::geometry::Point;
use a2uav_common::mavlink_link::{Endpoint, Link, SigningKey};
use a2uav_common::mission_items::{self, Assignment, Home, autopilot_items};
use a2uav_common::mission_protocol::{MissionReceiver, Output, Peer};
use a2uav_common::mission_upload::{MissionSender, SenderOutput};
use mavlink::dialects::common::{
    BATTERY_STATUS_DATA, GLOBAL_POSITION_INT_DATA, MISSION_ITEM_REACHED_DATA, MavBatteryFunction,
    MavBatteryType, MavMessage, MavMissionType, MavType, TIMESYNC_DATA,
};
use serde_json::json;
use tokio::sync::watch;
use tokio::time::{MissedTickBehavior, interval, sleep_until};
use tracing::{info, warn};

use crate::flight::{EnergyModel, Kinematic};

/// Our MAVLink component id: `MAV_COMP_ID_ONBOARD_COMPUTER`.
pub const COMPONENT: u8 = 191;

#[derive(Clone, Debug)]
pub struct ControlConfig {
    pub endpoint: Endpoint,
    pub system_id: u8,
    pub home: Home,
    pub key: Option<SigningKey>,
    /// Forward the flight part of each mission to this autopilot.
    pub autopilot: Option<Endpoint>,
    /// Kinematic model speed, m/s.
    pub speed: f64,
    pub energy: EnergyModel,
}

/// What the data plane should do now.
#[derive(Clone, Debug, PartialEq)]
pub struct Applied {
    pub assignment: Assignment,
    /// The waypoint has been reached (watchers stream only then).
    pub on_station: bool,
}

fn now_ns() -> i64 {
    a2uav_common::clock::now_us() as i64 * 1000
}

fn heartbeat() -> MavMessage {
    a2uav_common::mavlink_link::heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER)
}

struct Autopilot {
    link: Link,
    peer: Peer,
    upload: Option<MissionSender>,
    position: Option<Point>,
    battery: Option<BATTERY_STATUS_DATA>,
}

struct State {
    cfg: ControlConfig,
    boot: Instant,
    receiver: MissionReceiver,
    kin: Kinematic,
    applied: watch::Sender<Option<Applied>>,
    ap: Option<Autopilot>,
}

impl State {
    fn position(&self) -> Point {
        self.ap
            .as_ref()
            .and_then(|a| a.position)
            .unwrap_or(self.kin.position)
    }

    fn position_msg(&self) -> MavMessage {
        let p = self.position();
        let (lat, lon) = self.cfg.home.to_global(p);
        let alt_mm = self
            .applied
            .borrow()
            .as_ref()
            .map_or(0, |a| (a.assignment.altitude_m * 1000.0) as i32);
        let (vx, vy) = self.kin.velocity;
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: self.boot.elapsed().as_millis() as u32,
            lat,
            lon,
            alt: alt_mm,
            relative_alt: alt_mm,
            // NED cm/s: north = y, east = x.
            vx: (vy * 100.0) as i16,
            vy: (vx * 100.0) as i16,
            vz: 0,
            hdg: u16::MAX,
        })
    }

    fn battery_msg(&self) -> MavMessage {
        if let Some(b) = self.ap.as_ref().and_then(|a| a.battery.clone()) {
            return MavMessage::BATTERY_STATUS(b);
        }
        let mut voltages = [u16::MAX; 10];
        voltages[0] = 0; // unknown cell voltage, per spec 0 for "not sent"
        MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
            current_consumed: -1,
            energy_consumed: (self.kin.energy_used_j() / 100.0) as i32, // hJ
            temperature: i16::MAX,
            voltages,
            current_battery: -1,
            id: 0,
            battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
            mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
            battery_remaining: self.kin.battery_percent().round() as i8,
            ..BATTERY_STATUS_DATA::default()
        })
    }

    async fn apply(&mut self, items: Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>) {
        let a = match mission_items::decode(&items, self.cfg.home) {
            Ok(a) => a,
            Err(e) => {
                // The receiver's check refuses these; keep the assignment anyway.
                warn!(error = %e, "mission is not an assignment; keeping the current one");
                return;
            }
        };
        let pos = self.position();
        emit(
            "assignment",
            json!({
                "uav": self.cfg.system_id,
                "role": a.role,
                "target": a.target,
                "level": a.level.map(|l| l.get()),
                "next_hop": a.next_hop,
                "position": [a.position.x, a.position.y],
                "altitude_m": a.altitude_m,
                "from": [pos.x, pos.y],
            }),
        );
        info!(role = ?a.role, target = ?a.target, level = ?a.level, next_hop = ?a.next_hop,
              x = a.position.x, y = a.position.y, "assignment applied");
        let goal = a.position;
        self.applied.send_replace(Some(Applied {
            assignment: a,
            on_station: false,
        }));
        match &mut self.ap {
            Some(ap) => {
                let flight = autopilot_items(&items);
                let mut s = MissionSender::new(
                    ap.peer,
                    MavMissionType::MAV_MISSION_TYPE_MISSION,
                    &flight,
                    Instant::now(),
                );
                for o in s.start() {
                    if let SenderOutput::Send { peer, msg } = o {
                        let _ = ap.link.send(Some(peer.0), &msg).await;
                    }
                }
                ap.upload = Some(s);
            }
            None => self.kin.go_to(goal),
        }
    }

    fn arrived(&mut self) {
        let changed = self.applied.send_if_modified(|a| match a {
            Some(a) if !a.on_station => {
                a.on_station = true;
                true
            }
            _ => false,
        });
        if changed {
            let p = self.position();
            emit(
                "on_station",
                json!({ "uav": self.cfg.system_id, "position": [p.x, p.y] }),
            );
            info!(x = p.x, y = p.y, "on station");
        }
    }

    async fn outputs(&mut self, link: &Link, out: Vec<Output>) {
        for o in out {
            match o {
                Output::Send { peer, msg } => {
                    if let Err(e) = link.send(Some(peer.0), &msg).await {
                        warn!(error = %e, "cannot send MAVLink reply");
                    }
                }
                Output::Completed {
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                    items,
                } => self.apply(items).await,
                Output::Completed { mission_type, .. } => {
                    info!(?mission_type, "stored (not used by the agent)");
                }
                Output::Cleared {
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                } => {
                    emit("assignment_cleared", json!({ "uav": self.cfg.system_id }));
                    info!("mission cleared; idle");
                    self.applied.send_replace(None);
                }
                Output::Cleared { .. } => {}
                Output::Failed { peer, reason } => {
                    warn!(
                        ?peer,
                        ?reason,
                        "mission upload failed; keeping the current assignment"
                    );
                }
            }
        }
    }

    async fn on_autopilot_message(&mut self, link: &Link, from: Peer, msg: MavMessage) {
        let Some(ap) = self.ap.as_mut() else { return };
        match &msg {
            MavMessage::HEARTBEAT(_) if ap.upload.is_none() => ap.peer = from,
            MavMessage::GLOBAL_POSITION_INT(p) => {
                ap.position = Some(self.cfg.home.to_local(p.lat, p.lon));
            }
            MavMessage::BATTERY_STATUS(b) => ap.battery = Some(b.clone()),
            MavMessage::MISSION_ITEM_REACHED(r) => {
                let _ = link.send(None, &msg).await;
                if r.seq == 0 {
                    self.arrived();
                }
                return;
            }
            _ => {}
        }
        if let Some(s) = ap.upload.as_mut() {
            for o in s.handle(Instant::now(), from, &msg) {
                match o {
                    SenderOutput::Send { peer, msg } => {
                        let _ = ap.link.send(Some(peer.0), &msg).await;
                    }
                    SenderOutput::Finished(r) => {
                        match r {
                            Ok(()) => info!("waypoint forwarded to the autopilot"),
                            Err(e) => warn!(error = %e, "autopilot refused the waypoint"),
                        }
                        ap.upload = None;
                    }
                }
            }
        }
    }
}

async fn recv_opt(l: Option<&Link>) -> io::Result<a2uav_common::mavlink_link::Received> {
    match l {
        Some(l) => l.recv().await,
        None => std::future::pending().await,
    }
}

async fn sleep_opt(at: Option<Instant>) {
    match at {
        Some(t) => sleep_until(t.into()).await,
        None => std::future::pending().await,
    }
}

/// Runs the control plane until `stop` is raised.
pub async fn run(
    cfg: ControlConfig,
    applied: watch::Sender<Option<Applied>>,
    mut stop: watch::Receiver<bool>,
) -> io::Result<()> {
    let me = (cfg.system_id, COMPONENT);
    let link = Link::open(&cfg.endpoint, me, cfg.key.as_ref()).await?;
    let ap = match &cfg.autopilot {
        Some(ep) => Some(Autopilot {
            link: Link::open(ep, me, None).await?,
            peer: (1, 1),
            upload: None,
            position: None,
            battery: None,
        }),
        None => None,
    };
    info!(endpoint = %cfg.endpoint, system = cfg.system_id, autopilot = ?cfg.autopilot, signed = cfg.key.is_some(), "MAVLink control plane up");
    let mut st = State {
        kin: Kinematic::new(Point::new(0.0, 0.0), cfg.speed, cfg.energy),
        receiver: MissionReceiver::with_check(me, mission_items::check),
        boot: Instant::now(),
        applied,
        ap,
        cfg,
    };
    let mut hb = interval(Duration::from_secs(1));
    let mut telem = interval(Duration::from_millis(250));
    let mut fly = interval(Duration::from_millis(100));
    for t in [&mut hb, &mut telem, &mut fly] {
        t.set_missed_tick_behavior(MissedTickBehavior::Skip);
    }
    let mut last_fly = Instant::now();
    let mut ticks = 0u64;
    loop {
        let rx_timeout = st.receiver.poll_timeout();
        let ap_timeout = st
            .ap
            .as_ref()
            .and_then(|a| a.upload.as_ref())
            .and_then(MissionSender::poll_timeout);
        tokio::select! {
            r = link.recv() => match r {
                Ok(r) => match &r.msg {
                    MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                        let reply = MavMessage::TIMESYNC(TIMESYNC_DATA {
                            tc1: now_ns(),
                            ts1: t.ts1,
                            target_system: r.from.0,
                            target_component: r.from.1,
                        });
                        let _ = link.send(Some(r.from.0), &reply).await;
                    }
                    _ => {
                        let out = st.receiver.handle(Instant::now(), r.from, &r.msg);
                        st.outputs(&link, out).await;
                    }
                },
                Err(e) => {
                    warn!(error = %e, "MAVLink receive failed");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            },
            r = recv_opt(st.ap.as_ref().map(|a| &a.link)) => match r {
                Ok(r) => st.on_autopilot_message(&link, r.from, r.msg).await,
                Err(e) => {
                    warn!(error = %e, "autopilot link receive failed");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            },
            () = sleep_opt(rx_timeout) => {
                let out = st.receiver.handle_timeout(Instant::now());
                st.outputs(&link, out).await;
            }
            () = sleep_opt(ap_timeout) => {
                if let Some(ap) = st.ap.as_mut() {
                    if let Some(s) = ap.upload.as_mut() {
                        for o in s.handle_timeout(Instant::now()) {
                            match o {
                                SenderOutput::Send { peer, msg } => { let _ = ap.link.send(Some(peer.0), &msg).await; }
                                SenderOutput::Finished(r) => {
                                    if let Err(e) = r { warn!(error = %e, "autopilot did not take the waypoint"); }
                                    ap.upload = None;
                                }
                            }
                        }
                    }
                }
            }
            _ = fly.tick() => {
                let now = Instant::now();
                let dt = (now - last_fly).as_secs_f64();
                last_fly = now;
                if st.kin.step(dt) && st.ap.is_none() {
                    st.arrived();
                    let msg = MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 0 });
                    let _ = link.send(None, &msg).await;
                }
            }
            _ = hb.tick() => {
                let _ = link.send(None, &heartbeat()).await;
                if let Some(ap) = &st.ap {
                    let _ = ap.link.send(Some(ap.peer.0), &heartbeat()).await;
                }
            }
            _ = telem.tick() => {
                ticks += 1;
                let _ = link.send(None, &st.position_msg()).await;
                if ticks % 4 == 0 {
                    let _ = link.send(None, &st.battery_msg()).await;
                }
            }
            _ = stop.changed() => break,
        }
    }
    Ok(())
}
