//! The edge's fleet controller, sans-IO: everything the MAVLink control
//! plane decides, with no socket, clock or task inside.
//!
//! Messages and requests come in through [`FleetController::handle`], time
//! through [`FleetController::handle_timeout`] (call it when
//! [`FleetController::poll_timeout`] is due), and what to do comes out of
//! [`FleetController::poll_action`]: send a MAVLink message, emit an event,
//! report an upload, ask for a repair. [`crate::control`] is the thin loop
//! that owns the UDP socket and the timers; the tests drive the same core
//! in virtual time.
//!
//! It owns:
//! - **Liveness**: a UAV is lost after [`ControllerConfig::lost_after`]
//!   without a heartbeat (default 3 s, the common MAVLink convention) and
//!   seen again on its next one.
//! - **Repair triggers, debounced**: a lost UAV that holds an active place
//!   in the current plan asks for a repair; losses within
//!   [`ControllerConfig::settle`] of the first one are reported together,
//!   so a radio shadow over three relays gives one repair, not three.
//! - **Hysteresis**: a UAV that comes back (or is first heard while a plan
//!   is in force) is only offered to the planner ([`Action::Rejoined`],
//!   [`UavStatus::available`]) after it has heartbeated without a gap for
//!   [`ControllerConfig::rejoin_after`]; a flapping UAV therefore
//!   never enters a plan, and its losses, once it is out of the plan, ask
//!   for nothing.
//! - **Battery**: the drain rate measured from `BATTERY_STATUS` while on
//!   station ([`BatteryWatch`], reset by every new mission) and the seconds
//!   it leaves ([`UavStatus::battery_s_left`]), for the energy trigger.
//! - **TIMESYNC** at every tick (1 Hz) to every live UAV, feeding
//!   [`ClockOffsets`], and the edge's own heartbeat.
//! - **Mission uploads**: a batch of [`MissionSender`]s, one per UAV, all
//!   in flight at once; a second request waits until the first is done. A
//!   UAV that refuses its mission or never answers keeps the one it has (the
//!   agent's receiver only replaces a mission that completes and decodes),
//!   is retried [`ControllerConfig::retry_after`] later, and after
//!   [`ControllerConfig::push_attempts`] failed attempts (or at once, when
//!   it is not alive when its retry is due) is **excluded**: a
//!   `uav_excluded` event, its error in [`Action::Uploaded`], and
//!   [`UavStatus::available`] false, so no plan uses it, until it is lost
//!   and comes back steady (a restarted agent gets a fresh chance). The
//!   error reported is the vehicle's refusal if it refused at any attempt,
//!   else the timeout.
//! - **Closed-loop compression** ([`a2uav_common::mav::level_param`]):
//!   each hop's `A2_LINK` report comes out as [`Action::LinkReport`] for
//!   the level controller; [`Input::SetLevels`] sends `PARAM_SET A2_LEVEL`,
//!   repeated every [`LEVEL_RETRY`] until the UAV's `PARAM_VALUE` shows the
//!   level (`level_applied`), at most [`LEVEL_TRIES`] times
//!   (`level_unconfirmed`). A newer level for the same UAV replaces one
//!   still in flight.
//! - **Mission downloads**: a batch of [`MissionFetcher`]s reading each
//!   UAV's current mission (a restarted edge learns the formation in force
//!   from the fleet instead of moving it), answered with
//!   [`Action::Downloaded`].

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::{Duration, Instant};

use a2uav_common::CompressionLevel;
use a2uav_common::mav::level_param::{self, LinkValues};
use a2uav_common::mav::mission_download::{FetchOutput, MissionFetcher};
use a2uav_common::mav::mission_protocol::Peer;
use a2uav_common::mav::mission_upload::{MissionSender, SenderOutput, UploadError};
use a2uav_common::mav::timesync::ClockOffsets;
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::vocabulary::Home;
use mavlink::dialects::common::{
    MISSION_ITEM_INT_DATA, MavMessage, MavMissionType, MavType, TIMESYNC_DATA,
};
use serde::Serialize;
use serde_json::{Value, json};

use crate::battery_watch::BatteryWatch;

pub use a2uav_common::clock::Now;
pub use a2uav_common::mav::{AGENT_COMPONENT, EDGE};

/// How long a `PARAM_SET A2_LEVEL` waits for its `PARAM_VALUE`.
pub const LEVEL_RETRY: Duration = Duration::from_millis(500);
/// Sends of one level before it is given up as unconfirmed.
pub const LEVEL_TRIES: u32 = 5;

/// Missions to upload: system id → items.
pub type Missions = Vec<(u8, Vec<MISSION_ITEM_INT_DATA>)>;

/// Timing of the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    /// A UAV is lost after this long without a heartbeat.
    pub lost_after: Duration,
    /// Losses this close to the first one go into the same repair.
    pub settle: Duration,
    /// A returning UAV is offered to the planner after this long alive.
    pub rejoin_after: Duration,
    /// Heartbeat and TIMESYNC period.
    pub tick: Duration,
    /// Upload attempts per UAV and batch before the UAV is excluded.
    pub push_attempts: u32,
    /// Wait between a failed attempt and the next.
    pub retry_after: Duration,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            lost_after: Duration::from_secs(3),
            settle: Duration::from_millis(300),
            rejoin_after: Duration::from_secs(5),
            tick: Duration::from_secs(1),
            push_attempts: 3,
            retry_after: Duration::from_secs(1),
        }
    }
}

/// What comes in.
#[derive(Debug)]
pub enum Input<'a> {
    /// A MAVLink message from `from`.
    Mavlink { from: Peer, msg: &'a MavMessage },
    /// Upload these missions (system id → items); `batch` names the
    /// request in [`Action::UploadDone`].
    Upload { batch: u64, missions: Missions },
    /// The UAVs that hold an active place (relay or watcher) in the plan
    /// now in force; losing one of them asks for a repair.
    Plan { active: BTreeSet<u8> },
    /// Read these UAVs' current missions; answered by
    /// [`Action::Downloaded`] with the same `batch`.
    Download { batch: u64, uavs: Vec<u8> },
    /// These UAVs hold their places already (a restarted edge adopted the
    /// formation they fly; their one `MISSION_ITEM_REACHED` went to the
    /// edge before): on station, so their battery drain is measured.
    OnStation { uavs: Vec<u8> },
    /// Set these watchers' compression levels (`A2_LEVEL`).
    SetLevels { levels: Vec<(u8, CompressionLevel)> },
}

/// One UAV's downloaded mission, or why not.
pub type Downloaded = (u8, Result<Vec<MISSION_ITEM_INT_DATA>, UploadError>);

/// What the caller must do.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Send `msg` to UAV `to`, or to every peer when `None`.
    Send { to: Option<u8>, msg: MavMessage },
    /// A JSON-line event (`a2uav_common::events::emit`).
    Event { name: &'static str, data: Value },
    /// A batch started uploading to `uavs` UAVs.
    UploadStarted { batch: u64, uavs: usize },
    /// One UAV of the running batch finished.
    Uploaded {
        uav: u8,
        result: Result<(), UploadError>,
        progress: usize,
    },
    /// A batch is complete: every UAV's result.
    UploadDone {
        batch: u64,
        results: Vec<(u8, Result<(), UploadError>)>,
    },
    /// These planned UAVs are lost: the formation needs repairing.
    Repair { lost: Vec<u8> },
    /// A UAV is back and has stayed up for `rejoin_after`.
    Rejoined { uav: u8 },
    /// A download batch is complete: every UAV's mission.
    Downloaded {
        batch: u64,
        results: Vec<Downloaded>,
    },
    /// UAV `uav`'s uplink measured this (its `A2_LINK` report).
    LinkReport { uav: u8, values: LinkValues },
    /// `level` was sent `LEVEL_TRIES` times and never echoed.
    LevelUnconfirmed { uav: u8, level: CompressionLevel },
}

/// A level on its way to a watcher.
#[derive(Debug)]
struct LevelSet {
    level: CompressionLevel,
    next_at: Instant,
    sent: u32,
}

#[derive(Debug)]
struct Fetches {
    id: u64,
    fetchers: BTreeMap<u8, MissionFetcher>,
    results: Vec<Downloaded>,
}

/// What the edge knows about one UAV.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct UavStatus {
    pub id: u8,
    pub alive: bool,
    /// Seconds since the last heartbeat.
    pub silent_s: f64,
    /// Metres from σ (x east, y north).
    pub position: Option<[f64; 2]>,
    pub battery_percent: Option<i8>,
    pub on_station: bool,
    pub clock_offset_ms: Option<f64>,
    /// Times this UAV was declared lost.
    pub losses: u32,
    /// Refused or missed its mission `push_attempts` times in a row; not
    /// offered to the planner until it is lost and rejoins.
    pub excluded: bool,
    /// Alive and, if it was lost or joined late, steady for `rejoin_after`:
    /// a UAV the planner may use.
    pub available: bool,
    /// Seconds until its battery is empty at the drain rate measured from
    /// `BATTERY_STATUS` ([`BatteryWatch`]), once known.
    pub battery_s_left: Option<f64>,
}

#[derive(Debug)]
struct Uav {
    status: UavStatus,
    battery: BatteryWatch,
    last_heartbeat: Option<Instant>,
    /// Alive without a gap since; `None` while lost.
    up_since: Option<Instant>,
    /// Lost at least once and not yet offered back.
    returning: bool,
}

#[derive(Debug)]
struct Batch {
    id: u64,
    senders: BTreeMap<u8, MissionSender>,
    /// Each UAV's items, for a retry.
    items: BTreeMap<u8, Vec<MISSION_ITEM_INT_DATA>>,
    /// Attempts started per UAV.
    attempts: BTreeMap<u8, u32>,
    /// Failed UAVs waiting for their next attempt.
    retry_at: BTreeMap<u8, Instant>,
    /// The first refusal per UAV: what a later timeout reports instead
    /// (the vehicle's own answer says more than its silence after it).
    refusal: BTreeMap<u8, UploadError>,
    results: Vec<(u8, Result<(), UploadError>)>,
}

/// The fleet controller; see the module doc.
#[derive(Debug)]
pub struct FleetController {
    cfg: ControllerConfig,
    home: Home,
    clocks: ClockOffsets,
    uavs: BTreeMap<u8, Uav>,
    active: BTreeSet<u8>,
    /// Lost planned UAVs not yet reported, and when the first was lost.
    pending_lost: Vec<u8>,
    settle_at: Option<Instant>,
    batch: Option<Batch>,
    queued: VecDeque<(u64, Missions)>,
    fetches: Option<Fetches>,
    queued_fetches: VecDeque<(u64, Vec<u8>)>,
    next_tick: Option<Instant>,
    level_sets: BTreeMap<u8, LevelSet>,
    actions: VecDeque<Action>,
    /// Time zero of the battery histories: the first input's time.
    origin: Option<Instant>,
}

impl FleetController {
    pub fn new(cfg: ControllerConfig, home: Home, clocks: ClockOffsets) -> Self {
        Self {
            cfg,
            home,
            clocks,
            uavs: BTreeMap::new(),
            active: BTreeSet::new(),
            pending_lost: Vec::new(),
            settle_at: None,
            batch: None,
            queued: VecDeque::new(),
            fetches: None,
            queued_fetches: VecDeque::new(),
            next_tick: None,
            level_sets: BTreeMap::new(),
            actions: VecDeque::new(),
            origin: None,
        }
    }

    fn uav(&mut self, id: u8) -> &mut Uav {
        self.uavs.entry(id).or_insert_with(|| Uav {
            status: UavStatus {
                id,
                alive: false,
                silent_s: f64::INFINITY,
                position: None,
                battery_percent: None,
                on_station: false,
                clock_offset_ms: None,
                losses: 0,
                excluded: false,
                available: false,
                battery_s_left: None,
            },
            battery: BatteryWatch::default(),
            last_heartbeat: None,
            up_since: None,
            returning: false,
        })
    }

    fn event(&mut self, name: &'static str, data: Value) {
        self.actions.push_back(Action::Event { name, data });
    }

    /// The next action, if any.
    pub fn poll_action(&mut self) -> Option<Action> {
        self.actions.pop_front()
    }

    /// Feeds one input.
    pub fn handle(&mut self, now: Now, input: Input<'_>) {
        self.origin.get_or_insert(now.mono);
        if self.next_tick.is_none() {
            self.next_tick = Some(now.mono);
        }
        match input {
            Input::Mavlink { from, msg } => self.on_message(now, from, msg),
            Input::Upload { batch, missions } => {
                self.queued.push_back((batch, missions));
                self.start_next_batch(now.mono);
            }
            Input::OnStation { uavs } => {
                for id in uavs {
                    let s = &mut self.uav(id).status;
                    if !s.on_station {
                        s.on_station = true;
                        let position = s.position;
                        self.event("uav_on_station", json!({ "uav": id, "position": position }));
                    }
                }
            }
            Input::Download { batch, uavs } => {
                self.queued_fetches.push_back((batch, uavs));
                self.start_fetches(now.mono);
            }
            Input::SetLevels { levels } => {
                for (uav, level) in levels {
                    self.level_sets.insert(
                        uav,
                        LevelSet {
                            level,
                            next_at: now.mono + LEVEL_RETRY,
                            sent: 1,
                        },
                    );
                    self.send_level(uav, level);
                }
            }
            Input::Plan { active } => {
                self.pending_lost.retain(|u| active.contains(u));
                if self.pending_lost.is_empty() {
                    self.settle_at = None;
                }
                self.active = active;
            }
        }
        self.finish_batch(now.mono);
    }

    fn send_level(&mut self, uav: u8, level: CompressionLevel) {
        self.actions.push_back(Action::Send {
            to: Some(uav),
            msg: level_param::set_level((uav, AGENT_COMPONENT), level),
        });
    }

    fn on_message(&mut self, now: Now, from: Peer, msg: &MavMessage) {
        if from == EDGE {
            return;
        }
        let id = from.0;
        if let Some(f) = self.fetches.as_mut().and_then(|f| f.fetchers.get_mut(&id)) {
            let out = f.handle(now.mono, from, msg);
            self.fetch_outputs(now.mono, id, out);
        }
        if let Some(b) = self.batch.as_mut() {
            if let Some(s) = b.senders.get_mut(&id) {
                let out = s.handle(now.mono, from, msg);
                let progress = s.progress;
                self.sender_outputs(now.mono, id, out, progress);
            }
        }
        match msg {
            MavMessage::HEARTBEAT(_) if from.1 == AGENT_COMPONENT => {
                // A UAV first heard while a plan is in force joins late: it
                // is offered to the planner once steady, like a returning one.
                // (Telemetry may arrive before the first heartbeat: "first
                // heard" is the first heartbeat, not the first message.)
                let late = !self.active.is_empty()
                    && self
                        .uavs
                        .get(&id)
                        .is_none_or(|u| u.last_heartbeat.is_none());
                let u = self.uav(id);
                u.last_heartbeat = Some(now.mono);
                u.status.silent_s = 0.0;
                if late {
                    u.returning = true;
                }
                if !u.status.alive {
                    u.status.alive = true;
                    u.status.available = !u.returning && !u.status.excluded;
                    u.up_since = Some(now.mono);
                    let losses = u.status.losses;
                    self.event("uav_seen", json!({ "uav": id, "losses": losses }));
                }
            }
            MavMessage::GLOBAL_POSITION_INT(p) => {
                let q = self.home.to_local(p.lat, p.lon);
                self.uav(id).status.position = Some([q.x, q.y]);
            }
            MavMessage::BATTERY_STATUS(b) => {
                let t = self.seconds(now.mono);
                let u = self.uav(id);
                u.status.battery_percent = Some(b.battery_remaining);
                // Only on station: flying drains faster than staying.
                if u.status.on_station {
                    u.battery.add(t, f64::from(b.battery_remaining));
                }
            }
            MavMessage::MISSION_ITEM_REACHED(_) => {
                let s = &mut self.uav(id).status;
                if !s.on_station {
                    s.on_station = true;
                    let position = s.position;
                    self.event("uav_on_station", json!({ "uav": id, "position": position }));
                }
            }
            MavMessage::DEBUG_VECT(_) if from.1 == AGENT_COMPONENT => {
                if let Some(values) = level_param::parse_link_report(msg) {
                    self.actions
                        .push_back(Action::LinkReport { uav: id, values });
                }
            }
            MavMessage::PARAM_VALUE(_) if from.1 == AGENT_COMPONENT => {
                let in_force = level_param::parse_level_value(msg).flatten();
                let confirmed = self
                    .level_sets
                    .get(&id)
                    .is_some_and(|s| Some(s.level) == in_force);
                if confirmed {
                    let sent = self.level_sets.remove(&id).map_or(0, |s| s.sent);
                    let level = in_force.map(CompressionLevel::get);
                    self.event(
                        "level_applied",
                        json!({ "uav": id, "level": level, "sends": sent }),
                    );
                }
            }
            MavMessage::TIMESYNC(t) if t.tc1 != 0 => {
                if let Some(o) = self.clocks.add(u32::from(id), t.ts1, t.tc1, now.wall_ns) {
                    self.uav(id).status.clock_offset_ms = Some(o as f64 / 1e6);
                }
            }
            _ => {}
        }
    }

    fn sender_outputs(&mut self, now: Instant, id: u8, out: Vec<SenderOutput>, progress: usize) {
        for o in out {
            match o {
                SenderOutput::Send { peer, msg } => self.actions.push_back(Action::Send {
                    to: Some(peer.0),
                    msg,
                }),
                SenderOutput::Finished(result) => self.finished(now, id, result, progress),
            }
        }
    }

    /// One attempt of `id` ended: done, retried later, or excluded.
    fn finished(&mut self, now: Instant, id: u8, result: Result<(), UploadError>, progress: usize) {
        let (max, retry_after) = (self.cfg.push_attempts.max(1), self.cfg.retry_after);
        let Some(b) = self.batch.as_mut() else {
            return;
        };
        if b.results.iter().any(|r| r.0 == id) {
            return; // concluded already (declared lost meanwhile)
        }
        let attempt = b.attempts.get(&id).copied().unwrap_or(1);
        let error = result.err().map(|e| e.to_string());
        if let Err(e @ UploadError::Rejected(_)) = result {
            b.refusal.entry(id).or_insert(e);
        }
        let retry = result.is_err() && attempt < max;
        if retry {
            b.retry_at.insert(id, now + retry_after);
        }
        self.event(
            "mission_pushed",
            json!({ "uav": id, "ok": result.is_ok(), "error": error, "attempt": attempt, "retry": retry }),
        );
        if !retry {
            self.conclude(id, result, attempt, progress);
        }
    }

    /// `id`'s last attempt ended with `result`: report it, excluding the
    /// UAV on failure.
    fn conclude(&mut self, id: u8, result: Result<(), UploadError>, attempt: u32, progress: usize) {
        let Some(b) = self.batch.as_mut() else {
            return;
        };
        b.retry_at.remove(&id);
        let result = match (result, b.refusal.get(&id)) {
            (Err(UploadError::Timeout), Some(r)) => Err(*r),
            (r, _) => r,
        };
        b.results.push((id, result));
        let error = result.err().map(|e| e.to_string());
        if result.is_err() {
            let s = &mut self.uav(id).status;
            s.excluded = true;
            s.available = false;
            self.event(
                "uav_excluded",
                json!({ "uav": id, "attempts": attempt, "error": error }),
            );
        }
        self.actions.push_back(Action::Uploaded {
            uav: id,
            result,
            progress,
        });
    }

    fn start_fetches(&mut self, now: Instant) {
        // Never a download and an upload at once: a UAV's replies to the
        // one (its ACKs) would end the other.
        if self.fetches.is_some() || self.batch.is_some() {
            return;
        }
        let Some((id, uavs)) = self.queued_fetches.pop_front() else {
            return;
        };
        self.fetches = Some(Fetches {
            id,
            fetchers: BTreeMap::new(),
            results: Vec::new(),
        });
        for uav in uavs {
            let mut f = MissionFetcher::new(
                (uav, AGENT_COMPONENT),
                MavMissionType::MAV_MISSION_TYPE_MISSION,
                now,
            );
            let out = f.start();
            if let Some(b) = self.fetches.as_mut() {
                b.fetchers.insert(uav, f);
            }
            self.fetch_outputs(now, uav, out);
        }
        self.finish_fetches(now);
    }

    fn fetch_outputs(&mut self, now: Instant, id: u8, out: Vec<FetchOutput>) {
        for o in out {
            match o {
                FetchOutput::Send { peer, msg } => self.actions.push_back(Action::Send {
                    to: Some(peer.0),
                    msg,
                }),
                FetchOutput::Finished(r) => {
                    if let Some(f) = self.fetches.as_mut() {
                        f.results.push((id, r));
                    }
                }
            }
        }
        self.finish_fetches(now);
    }

    fn finish_fetches(&mut self, now: Instant) {
        let done = self
            .fetches
            .as_ref()
            .is_some_and(|f| f.results.len() == f.fetchers.len());
        if done {
            if let Some(f) = self.fetches.take() {
                self.actions.push_back(Action::Downloaded {
                    batch: f.id,
                    results: f.results,
                });
            }
            self.start_fetches(now);
            self.start_next_batch(now);
            if self.batch.as_ref().is_some_and(|b| b.items.is_empty()) {
                self.finish_batch(now);
            }
        }
    }

    /// Starts (or restarts) `id`'s upload in the running batch.
    fn attempt(&mut self, now: Instant, id: u8) {
        let Some(b) = self.batch.as_mut() else {
            return;
        };
        let Some(items) = b.items.get(&id) else {
            return;
        };
        let mut s = MissionSender::new(
            (id, AGENT_COMPONENT),
            MavMissionType::MAV_MISSION_TYPE_MISSION,
            items,
            now,
        );
        let out = s.start();
        *b.attempts.entry(id).or_insert(0) += 1;
        b.senders.insert(id, s);
        self.sender_outputs(now, id, out, 0);
    }

    fn start_next_batch(&mut self, now: Instant) {
        if self.batch.is_some() || self.fetches.is_some() {
            return;
        }
        let Some((id, missions)) = self.queued.pop_front() else {
            return;
        };
        self.actions.push_back(Action::UploadStarted {
            batch: id,
            uavs: missions.len(),
        });
        let uavs: Vec<u8> = missions.iter().map(|m| m.0).collect();
        self.batch = Some(Batch {
            id,
            senders: BTreeMap::new(),
            items: missions.into_iter().collect(),
            attempts: BTreeMap::new(),
            retry_at: BTreeMap::new(),
            refusal: BTreeMap::new(),
            results: Vec::new(),
        });
        for uav in uavs {
            let u = self.uav(uav);
            u.status.on_station = false;
            u.battery.reset();
            self.attempt(now, uav);
        }
    }

    fn finish_batch(&mut self, now: Instant) {
        let done = self
            .batch
            .as_ref()
            .is_some_and(|b| b.results.len() == b.items.len());
        if done {
            if let Some(b) = self.batch.take() {
                self.actions.push_back(Action::UploadDone {
                    batch: b.id,
                    results: b.results,
                });
            }
            self.start_next_batch(now);
            // An empty batch finishes at once.
            if self.batch.as_ref().is_some_and(|b| b.items.is_empty()) {
                self.finish_batch(now);
            }
            if self.batch.is_none() {
                self.start_fetches(now);
            }
        }
    }

    /// When [`Self::handle_timeout`] is next due.
    pub fn poll_timeout(&self) -> Option<Instant> {
        let lost = self
            .uavs
            .values()
            .filter(|u| u.status.alive)
            .filter_map(|u| u.last_heartbeat.map(|t| t + self.cfg.lost_after));
        let rejoin = self
            .uavs
            .values()
            .filter(|u| u.returning)
            .filter_map(|u| u.up_since.map(|t| t + self.cfg.rejoin_after));
        let uploads = self
            .batch
            .iter()
            .flat_map(|b| b.senders.values().filter_map(MissionSender::poll_timeout));
        let retries = self.batch.iter().flat_map(|b| b.retry_at.values().copied());
        let fetches = self
            .fetches
            .iter()
            .flat_map(|f| f.fetchers.values().filter_map(MissionFetcher::poll_timeout));
        let levels = self.level_sets.values().map(|s| s.next_at);
        lost.chain(rejoin)
            .chain(levels)
            .chain(uploads)
            .chain(retries)
            .chain(fetches)
            .chain(self.settle_at)
            .chain(self.next_tick)
            .min()
    }

    /// Advances time to `now`.
    pub fn handle_timeout(&mut self, now: Now) {
        let t = now.mono;
        self.origin.get_or_insert(t);
        let next_tick = *self.next_tick.get_or_insert(t);
        // Levels not yet confirmed: send again, or give up.
        let due: Vec<u8> = self
            .level_sets
            .iter()
            .filter(|(_, s)| s.next_at <= t)
            .map(|(&u, _)| u)
            .collect();
        for uav in due {
            let Some(s) = self.level_sets.get_mut(&uav) else {
                continue;
            };
            if s.sent >= LEVEL_TRIES {
                let (level, sent) = (s.level, s.sent);
                self.level_sets.remove(&uav);
                self.event(
                    "level_unconfirmed",
                    json!({ "uav": uav, "level": level.get(), "sends": sent }),
                );
                self.actions
                    .push_back(Action::LevelUnconfirmed { uav, level });
            } else {
                s.sent += 1;
                s.next_at = t + LEVEL_RETRY;
                let level = s.level;
                self.send_level(uav, level);
            }
        }
        // Liveness: `lost_after` of silence.
        let mut newly_lost = Vec::new();
        for u in self.uavs.values_mut() {
            if let Some(hb) = u.last_heartbeat {
                u.status.silent_s = t.saturating_duration_since(hb).as_secs_f64();
                if u.status.alive && t >= hb + self.cfg.lost_after {
                    u.status.alive = false;
                    u.status.available = false;
                    u.status.losses += 1;
                    u.up_since = None;
                    u.returning = true;
                    newly_lost.push((u.status.id, u.status.silent_s));
                }
            }
        }
        for &(id, _) in &newly_lost {
            // A UAV declared lost does not hold its batch up: its upload
            // (running or waiting to retry) ends now, as a timeout.
            let pending = self
                .batch
                .as_ref()
                .is_some_and(|b| b.items.contains_key(&id) && b.results.iter().all(|r| r.0 != id));
            if pending {
                let attempt = self
                    .batch
                    .as_ref()
                    .and_then(|b| b.attempts.get(&id).copied())
                    .unwrap_or(1);
                if let Some(b) = self.batch.as_mut() {
                    b.senders.remove(&id);
                }
                self.conclude(id, Err(UploadError::Timeout), attempt, 0);
            }
        }
        for (id, silent_s) in newly_lost {
            let planned = self.active.contains(&id);
            self.event(
                "uav_lost",
                json!({ "uav": id, "silent_s": silent_s, "planned": planned }),
            );
            if planned && !self.pending_lost.contains(&id) {
                self.pending_lost.push(id);
                self.settle_at.get_or_insert(t + self.cfg.settle);
            }
        }
        if self.settle_at.is_some_and(|s| t >= s) {
            self.settle_at = None;
            let lost = std::mem::take(&mut self.pending_lost);
            if !lost.is_empty() {
                self.actions.push_back(Action::Repair { lost });
            }
        }
        // Hysteresis: back and steady for `rejoin_after`.
        let mut rejoined = Vec::new();
        for u in self.uavs.values_mut() {
            if u.returning && u.up_since.is_some_and(|s| t >= s + self.cfg.rejoin_after) {
                u.returning = false;
                u.status.available = true;
                u.status.excluded = false;
                rejoined.push(u.status.id);
            }
        }
        for uav in rejoined {
            self.event("uav_rejoined", json!({ "uav": uav }));
            self.actions.push_back(Action::Rejoined { uav });
        }
        // Uploads.
        if let Some(b) = self.batch.as_mut() {
            let due: Vec<u8> = b
                .senders
                .iter()
                .filter(|(_, s)| s.poll_timeout().is_some_and(|d| d <= t))
                .map(|(id, _)| *id)
                .collect();
            for id in due {
                let Some(s) = self.batch.as_mut().and_then(|b| b.senders.get_mut(&id)) else {
                    continue;
                };
                let out = s.handle_timeout(t);
                let progress = s.progress;
                self.sender_outputs(t, id, out, progress);
            }
            let retry: Vec<u8> = self
                .batch
                .iter()
                .flat_map(|b| {
                    b.retry_at
                        .iter()
                        .filter(|(_, at)| **at <= t)
                        .map(|(id, _)| *id)
                })
                .collect();
            for id in retry {
                // A UAV lost meanwhile is not tried again: liveness has it.
                if !self.uavs.get(&id).is_some_and(|u| u.status.alive) {
                    let attempt = self
                        .batch
                        .as_ref()
                        .and_then(|b| b.attempts.get(&id).copied())
                        .unwrap_or(1);
                    self.conclude(id, Err(UploadError::Timeout), attempt, 0);
                    continue;
                }
                if let Some(b) = self.batch.as_mut() {
                    b.retry_at.remove(&id);
                }
                self.attempt(t, id);
            }
        }
        self.finish_batch(t);
        // Downloads.
        let due: Vec<u8> = self
            .fetches
            .iter()
            .flat_map(|f| {
                f.fetchers
                    .iter()
                    .filter(|(_, x)| x.poll_timeout().is_some_and(|d| d <= t))
                    .map(|(id, _)| *id)
            })
            .collect();
        for id in due {
            let out = self
                .fetches
                .as_mut()
                .and_then(|f| f.fetchers.get_mut(&id))
                .map(|x| x.handle_timeout(t))
                .unwrap_or_default();
            self.fetch_outputs(t, id, out);
        }
        // The 1 Hz tick: our heartbeat, TIMESYNC to every live UAV.
        if t >= next_tick {
            self.next_tick = Some(t + self.cfg.tick);
            self.actions.push_back(Action::Send {
                to: None,
                msg: a2uav_common::mav::mavlink_link::heartbeat(MavType::MAV_TYPE_GCS),
            });
            let alive: Vec<u8> = self
                .uavs
                .values()
                .filter(|u| u.status.alive)
                .map(|u| u.status.id)
                .collect();
            for id in alive {
                self.actions.push_back(Action::Send {
                    to: Some(id),
                    msg: MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1: 0,
                        ts1: now.wall_ns,
                        target_system: id,
                        target_component: AGENT_COMPONENT,
                    }),
                });
            }
        }
    }

    /// Seconds since the controller's first input (the battery clock).
    fn seconds(&self, t: Instant) -> f64 {
        self.origin
            .map_or(0.0, |o| t.saturating_duration_since(o).as_secs_f64())
    }

    /// Every UAV's status, `silent_s` and `battery_s_left` as of `now`.
    pub fn statuses(&self, now: Instant) -> Vec<UavStatus> {
        let t = self.seconds(now);
        self.uavs
            .values()
            .map(|u| {
                let mut s = u.status.clone();
                if let Some(hb) = u.last_heartbeat {
                    s.silent_s = now.saturating_duration_since(hb).as_secs_f64();
                }
                s.battery_s_left = u.battery.seconds_left_at(t);
                s
            })
            .collect()
    }

    /// The UAVs in the plan now in force.
    pub fn active(&self) -> &BTreeSet<u8> {
        &self.active
    }
}

/// A planned position relative to σ.
pub fn relative_to(edge: Point, p: Point) -> Point {
    Point::new(p.x - edge.x, p.y - edge.y)
}

#[cfg(test)]
mod tests;
