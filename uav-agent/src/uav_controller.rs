//! The agent's MAVLink controller, sans-IO: everything the companion
//! computer decides on the control plane, with no socket, clock or task
//! inside. The same shape as the edge's `fleet_controller`:
//! [`UavController::handle`] takes a message (from the edge's side of the
//! link or from the autopilot), [`UavController::handle_timeout`] advances
//! time when [`UavController::poll_timeout`] is due, and
//! [`UavController::poll_action`] says what to do: send a MAVLink message,
//! emit an event, hand the data plane a new [`Applied`] state.
//!
//! It owns:
//! - **Mission receive and apply**: a [`MissionReceiver`] that refuses, in
//!   its `MISSION_ACK`, any mission that does not decode to an
//!   [`Assignment`] and then keeps the current one; a complete mission
//!   that decodes becomes the new assignment (new level, target, next hop)
//!   and the UAV flies to its waypoint (or, at the place it holds already,
//!   stays on station: a re-route does not pause a watcher's stream).
//! - **Flight**: the built-in [`Kinematic`] model stepped at 10 Hz, or, with
//!   an autopilot, the waypoint forwarded (without our `USER_1` items) by a
//!   [`MissionSender`] and the autopilot's `GLOBAL_POSITION_INT`,
//!   `BATTERY_STATUS` and `MISSION_ITEM_REACHED` followed. The sender is
//!   driven in one place ([`UavController::sender_outputs`]).
//! - **Telemetry**: heartbeat at 1 Hz (to the edge and to the autopilot),
//!   `GLOBAL_POSITION_INT` at 4 Hz, `BATTERY_STATUS` at 1 Hz,
//!   `MISSION_ITEM_REACHED` on arrival, and `TIMESYNC` answers on the edge
//!   clock's request (the reply carries our wall clock, [`Now::wall_ns`]).
//! - **Closed-loop compression** ([`a2uav_common::mav::level_param`]): the
//!   uplink's measurement ([`UavController::set_link`]) as an `A2_LINK`
//!   report at 4 Hz (with the position), and the `A2_LEVEL` parameter: a
//!   `PARAM_SET` from the edge changes a watcher's level at once (no
//!   flight, it stays on station), answered with `PARAM_VALUE`; reads and
//!   lists are answered.
//!
//! [`crate::control`] is the thin loop around it (sockets, timers); the
//! tests drive it in virtual time, against the edge's controller too
//! (`tests/fleet_cores.rs`).

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use a2uav_common::mav::level_param::{self, LinkValues};
use a2uav_common::mav::mission_items::{self, Assignment, autopilot_items};
use a2uav_common::mav::mission_protocol::{MissionReceiver, Output, Peer};
use a2uav_common::mav::mission_upload::{MissionSender, SenderOutput};
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::vocabulary::Home;
use mavlink::dialects::common::{
    BATTERY_STATUS_DATA, GLOBAL_POSITION_INT_DATA, MISSION_ITEM_INT_DATA,
    MISSION_ITEM_REACHED_DATA, MavBatteryFunction, MavBatteryType, MavMessage, MavMissionType,
    MavType, TIMESYNC_DATA,
};
use serde_json::{Value, json};
use tracing::{info, warn};

use crate::flight::{EnergyModel, Kinematic};

pub use a2uav_common::clock::Now;
pub use a2uav_common::mav::AGENT_COMPONENT;

/// Heartbeat period.
pub const HEARTBEAT: Duration = Duration::from_secs(1);
/// `GLOBAL_POSITION_INT` period (`BATTERY_STATUS` every fourth).
pub const TELEMETRY: Duration = Duration::from_millis(250);
/// Kinematic model step.
pub const FLIGHT_STEP: Duration = Duration::from_millis(100);

/// What the data plane should do now.
#[derive(Clone, Debug, PartialEq)]
pub struct Applied {
    pub assignment: Assignment,
    /// The waypoint has been reached (watchers stream only then).
    pub on_station: bool,
}

/// What the core needs to know about its UAV.
#[derive(Clone, Debug)]
pub struct UavSetup {
    pub system_id: u8,
    pub home: Home,
    /// Flight is forwarded to an autopilot instead of the kinematic model.
    pub autopilot: bool,
    /// Kinematic model speed, m/s.
    pub speed: f64,
    pub energy: EnergyModel,
}

/// What comes in.
#[derive(Debug)]
pub enum Input<'a> {
    /// From the mission link (the edge, relays' ground stations).
    Edge { from: Peer, msg: &'a MavMessage },
    /// From the autopilot link.
    Autopilot { from: Peer, msg: &'a MavMessage },
}

/// What the caller must do.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Send on the mission link, to system `to` or to every peer (`None`).
    ToEdge { to: Option<u8>, msg: MavMessage },
    /// Send on the autopilot link to system `to`.
    ToAutopilot { to: u8, msg: MavMessage },
    /// A JSON-line event (`a2uav_common::events::emit`).
    Event { name: &'static str, data: Value },
    /// The data plane's new state (`None`: idle, no assignment).
    Applied(Option<Applied>),
}

#[derive(Debug)]
struct Autopilot {
    peer: Peer,
    upload: Option<MissionSender>,
    position: Option<Point>,
    battery: Option<BATTERY_STATUS_DATA>,
}

#[derive(Debug)]
struct Timers {
    heartbeat: Instant,
    telemetry: Instant,
    flight: Instant,
    /// The last flight step (its `dt` runs from here).
    flown: Instant,
}

/// The agent's controller; see the module doc.
#[derive(Debug)]
pub struct UavController {
    setup: UavSetup,
    receiver: MissionReceiver,
    kin: Kinematic,
    applied: Option<Applied>,
    ap: Option<Autopilot>,
    /// Time zero of `time_boot_ms`: the first input's time.
    boot: Option<Instant>,
    timers: Option<Timers>,
    telemetry_ticks: u64,
    /// The uplink's latest measurement, reported at 4 Hz.
    link: Option<LinkValues>,
    actions: VecDeque<Action>,
}

fn heartbeat() -> MavMessage {
    a2uav_common::mav::mavlink_link::heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER)
}

impl UavController {
    pub fn new(setup: UavSetup) -> Self {
        let me = (setup.system_id, AGENT_COMPONENT);
        Self {
            receiver: MissionReceiver::with_check(me, mission_items::check),
            kin: Kinematic::new(Point::new(0.0, 0.0), setup.speed, setup.energy),
            applied: None,
            ap: setup.autopilot.then_some(Autopilot {
                peer: (1, 1),
                upload: None,
                position: None,
                battery: None,
            }),
            boot: None,
            timers: None,
            telemetry_ticks: 0,
            link: None,
            actions: VecDeque::new(),
            setup,
        }
    }

    /// The next action, if any.
    pub fn poll_action(&mut self) -> Option<Action> {
        self.actions.pop_front()
    }

    /// The assignment the data plane follows now.
    pub fn applied(&self) -> Option<&Applied> {
        self.applied.as_ref()
    }

    /// The uplink's latest measurement; the next 4 Hz telemetry tick
    /// reports it to the edge.
    pub fn set_link(&mut self, v: LinkValues) {
        self.link = Some(v);
    }

    /// Where the UAV is (autopilot's report, else the kinematic model).
    pub fn position(&self) -> Point {
        self.ap
            .as_ref()
            .and_then(|a| a.position)
            .unwrap_or(self.kin.position)
    }

    /// Remaining battery of the kinematic model, 0..=100 %.
    pub fn battery_percent(&self) -> f64 {
        self.kin.battery_percent()
    }

    fn start(&mut self, t: Instant) {
        self.boot.get_or_insert(t);
        // Everything is due at once on the first call: the edge hears
        // the UAV without waiting a period.
        self.timers.get_or_insert(Timers {
            heartbeat: t,
            telemetry: t,
            flight: t + FLIGHT_STEP,
            flown: t,
        });
    }

    /// When [`Self::handle_timeout`] is next due.
    pub fn poll_timeout(&self) -> Option<Instant> {
        let timers = self
            .timers
            .as_ref()
            .map(|t| t.heartbeat.min(t.telemetry).min(t.flight));
        let upload = self
            .ap
            .as_ref()
            .and_then(|a| a.upload.as_ref())
            .and_then(MissionSender::poll_timeout);
        [timers, self.receiver.poll_timeout(), upload]
            .into_iter()
            .flatten()
            .min()
    }

    /// Feeds one message.
    pub fn handle(&mut self, now: Now, input: Input<'_>) {
        self.start(now.mono);
        match input {
            Input::Edge { from, msg } => match msg {
                MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                    self.actions.push_back(Action::ToEdge {
                        to: Some(from.0),
                        msg: MavMessage::TIMESYNC(TIMESYNC_DATA {
                            tc1: now.wall_ns,
                            ts1: t.ts1,
                            target_system: from.0,
                            target_component: from.1,
                        }),
                    });
                }
                _ if level_param::asks_for_level(msg, self.me()) => {
                    self.actions.push_back(Action::ToEdge {
                        to: Some(from.0),
                        msg: level_param::level_value(self.level()),
                    });
                }
                _ => {
                    if let Some(set) = level_param::parse_set_level(msg, self.me()) {
                        self.set_level(from, set);
                        return;
                    }
                    let out = self.receiver.handle(now.mono, from, msg);
                    self.receiver_outputs(now.mono, out);
                }
            },
            Input::Autopilot { from, msg } => self.on_autopilot(now.mono, from, msg),
        }
    }

    /// Advances time to `now`.
    pub fn handle_timeout(&mut self, now: Now) {
        let t = now.mono;
        self.start(t);
        if self.receiver.poll_timeout().is_some_and(|d| d <= t) {
            let out = self.receiver.handle_timeout(t);
            self.receiver_outputs(t, out);
        }
        let due = self
            .ap
            .as_ref()
            .and_then(|a| a.upload.as_ref())
            .and_then(MissionSender::poll_timeout)
            .is_some_and(|d| d <= t);
        if due {
            let out = self
                .ap
                .as_mut()
                .and_then(|a| a.upload.as_mut())
                .map(|s| s.handle_timeout(t))
                .unwrap_or_default();
            self.sender_outputs(out);
        }
        let Some(timers) = self.timers.as_mut() else {
            return;
        };
        // A timer that fell behind (a stalled loop) runs once, not once per
        // missed period.
        let next = |at: Instant, period: Duration| {
            let n = at + period;
            if n <= t { t + period } else { n }
        };
        let mut flew = None;
        if t >= timers.flight {
            flew = Some(t.saturating_duration_since(timers.flown).as_secs_f64());
            timers.flown = t;
            timers.flight = next(timers.flight, FLIGHT_STEP);
        }
        let beat = t >= timers.heartbeat;
        if beat {
            timers.heartbeat = next(timers.heartbeat, HEARTBEAT);
        }
        let telemetry = t >= timers.telemetry;
        if telemetry {
            timers.telemetry = next(timers.telemetry, TELEMETRY);
        }
        if let Some(dt) = flew {
            if self.kin.step(dt) && self.ap.is_none() {
                self.arrived();
                self.actions.push_back(Action::ToEdge {
                    to: None,
                    msg: MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 0 }),
                });
            }
        }
        if beat {
            self.actions.push_back(Action::ToEdge {
                to: None,
                msg: heartbeat(),
            });
            if let Some(ap) = &self.ap {
                self.actions.push_back(Action::ToAutopilot {
                    to: ap.peer.0,
                    msg: heartbeat(),
                });
            }
        }
        if telemetry {
            let position = self.position_msg(t);
            self.actions.push_back(Action::ToEdge {
                to: None,
                msg: position,
            });
            if self.telemetry_ticks % 4 == 0 {
                let battery = self.battery_msg();
                self.actions.push_back(Action::ToEdge {
                    to: None,
                    msg: battery,
                });
            }
            // Every telemetry tick (4 Hz): the edge's level controller
            // degrades on the first report that shows a queue, so the
            // report period is most of its reaction time.
            if let Some(v) = self.link {
                let boot = self.boot.unwrap_or(t);
                let us = t.saturating_duration_since(boot).as_micros() as u64;
                self.actions.push_back(Action::ToEdge {
                    to: None,
                    msg: level_param::link_report(v, us),
                });
            }
            self.telemetry_ticks += 1;
        }
    }

    fn me(&self) -> (u8, u8) {
        (self.setup.system_id, AGENT_COMPONENT)
    }

    /// The level in force: a watcher's, `None` for any other role.
    pub fn level(&self) -> Option<a2uav_common::CompressionLevel> {
        self.applied.as_ref().and_then(|a| a.assignment.level)
    }

    /// A `PARAM_SET A2_LEVEL` from `from`: a watcher takes a valid level at
    /// once; a bad value, or a UAV with no level, keeps what it has. Either
    /// way the answer is the value in force.
    fn set_level(&mut self, from: Peer, set: Result<a2uav_common::CompressionLevel, f32>) {
        let id = self.setup.system_id;
        match (set, self.applied.as_mut()) {
            (Ok(level), Some(a)) if a.assignment.level.is_some() => {
                let was = a.assignment.level;
                if was != Some(level) {
                    a.assignment.level = Some(level);
                    let applied = self.applied.clone();
                    self.actions.push_back(Action::Applied(applied));
                    self.event(
                        "level_changed",
                        json!({ "uav": id, "from": was.map(|l| l.get()), "to": level.get() }),
                    );
                    info!(from = ?was, to = %level, "A2_LEVEL set");
                }
            }
            (Ok(level), _) => {
                warn!(%level, "A2_LEVEL set on a UAV that is not watching; ignored");
            }
            (Err(v), _) => {
                warn!(
                    value = v,
                    "A2_LEVEL must be a whole number 1..=100; keeping the level"
                );
            }
        }
        self.actions.push_back(Action::ToEdge {
            to: Some(from.0),
            msg: level_param::level_value(self.level()),
        });
    }

    fn event(&mut self, name: &'static str, data: Value) {
        self.actions.push_back(Action::Event { name, data });
    }

    fn position_msg(&self, t: Instant) -> MavMessage {
        let p = self.position();
        let (lat, lon) = self.setup.home.to_global(p);
        let alt_mm = self
            .applied
            .as_ref()
            .map_or(0, |a| (a.assignment.altitude_m * 1000.0) as i32);
        let (vx, vy) = self.kin.velocity;
        let boot = self.boot.unwrap_or(t);
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: t.saturating_duration_since(boot).as_millis() as u32,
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

    fn receiver_outputs(&mut self, t: Instant, out: Vec<Output>) {
        for o in out {
            match o {
                Output::Send { peer, msg } => self.actions.push_back(Action::ToEdge {
                    to: Some(peer.0),
                    msg,
                }),
                Output::Completed {
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                    items,
                } => self.apply(t, &items),
                Output::Completed { mission_type, .. } => {
                    info!(?mission_type, "stored (not used by the agent)");
                }
                Output::Cleared {
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                } => {
                    let id = self.setup.system_id;
                    self.event("assignment_cleared", json!({ "uav": id }));
                    info!("mission cleared; idle");
                    self.applied = None;
                    self.actions.push_back(Action::Applied(None));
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

    fn apply(&mut self, t: Instant, items: &[MISSION_ITEM_INT_DATA]) {
        let a = match mission_items::decode(items, self.setup.home) {
            Ok(a) => a,
            Err(e) => {
                // The receiver's check refuses these; keep the assignment anyway.
                warn!(error = %e, "mission is not an assignment; keeping the current one");
                return;
            }
        };
        let pos = self.position();
        let id = self.setup.system_id;
        self.event(
            "assignment",
            json!({
                "uav": id,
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
        // A new next hop, level or target at the place it holds already
        // (a repair re-routing an orphan): no flight, and it stays on
        // station, so a watcher does not pause streaming.
        let stays = self
            .applied
            .as_ref()
            .is_some_and(|p| p.on_station && p.assignment.position.dist(goal) < 0.5);
        self.applied = Some(Applied {
            assignment: a,
            on_station: stays,
        });
        self.actions
            .push_back(Action::Applied(self.applied.clone()));
        if stays {
            // Item 0 is reached (it was already): the edge, which marks a
            // UAV off station with every new mission, hears it again.
            self.actions.push_back(Action::ToEdge {
                to: None,
                msg: MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 0 }),
            });
            return;
        }
        match &mut self.ap {
            Some(ap) => {
                let flight = autopilot_items(items);
                let mut s = MissionSender::new(
                    ap.peer,
                    MavMissionType::MAV_MISSION_TYPE_MISSION,
                    &flight,
                    t,
                );
                let out = s.start();
                ap.upload = Some(s);
                self.sender_outputs(out);
            }
            None => self.kin.go_to(goal),
        }
    }

    /// The one place the autopilot's mission sender is drained.
    fn sender_outputs(&mut self, out: Vec<SenderOutput>) {
        for o in out {
            match o {
                SenderOutput::Send { peer, msg } => {
                    self.actions
                        .push_back(Action::ToAutopilot { to: peer.0, msg });
                }
                SenderOutput::Finished(r) => {
                    match r {
                        Ok(()) => info!("waypoint forwarded to the autopilot"),
                        Err(e) => warn!(error = %e, "autopilot did not take the waypoint"),
                    }
                    if let Some(ap) = self.ap.as_mut() {
                        ap.upload = None;
                    }
                }
            }
        }
    }

    fn arrived(&mut self) {
        let Some(a) = self.applied.as_mut() else {
            return;
        };
        if a.on_station {
            return;
        }
        a.on_station = true;
        let applied = self.applied.clone();
        self.actions.push_back(Action::Applied(applied));
        let p = self.position();
        let id = self.setup.system_id;
        self.event("on_station", json!({ "uav": id, "position": [p.x, p.y] }));
        info!(x = p.x, y = p.y, "on station");
    }

    fn on_autopilot(&mut self, t: Instant, from: Peer, msg: &MavMessage) {
        let Some(ap) = self.ap.as_mut() else { return };
        match msg {
            MavMessage::HEARTBEAT(_) if ap.upload.is_none() => ap.peer = from,
            MavMessage::GLOBAL_POSITION_INT(p) => {
                ap.position = Some(self.setup.home.to_local(p.lat, p.lon));
            }
            MavMessage::BATTERY_STATUS(b) => ap.battery = Some(b.clone()),
            MavMessage::MISSION_ITEM_REACHED(r) => {
                self.actions.push_back(Action::ToEdge {
                    to: None,
                    msg: msg.clone(),
                });
                if r.seq == 0 {
                    self.arrived();
                }
                return;
            }
            _ => {}
        }
        let out = self
            .ap
            .as_mut()
            .and_then(|a| a.upload.as_mut())
            .map(|s| s.handle(t, from, msg))
            .unwrap_or_default();
        self.sender_outputs(out);
    }
}

#[cfg(test)]
mod tests;
