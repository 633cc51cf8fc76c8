//! The edge's MAVLink control plane: one UDP endpoint for the whole fleet.
//!
//! - Tracks every UAV by its heartbeat; a UAV is lost after 5 s of silence
//!   and found again on its next heartbeat (`uav_seen` / `uav_lost` events).
//! - Keeps each UAV's last position (`GLOBAL_POSITION_INT`), battery
//!   (`BATTERY_STATUS`) and arrival (`MISSION_ITEM_REACHED`).
//! - Estimates each UAV's clock offset with `TIMESYNC` at 1 Hz
//!   ([`OffsetEstimator`]); the task listener uses [`ClockOffsets`] to put
//!   task creation times on the edge clock before the deadline check.
//! - Uploads missions to many UAVs at once: one [`MissionSender`] per UAV,
//!   all driven from this one loop, each finishing on its own `MISSION_ACK`
//!   (or failing after its retries), with per-UAV progress.
//!
//! The edge speaks as system 254, component 190 (`MAV_COMP_ID_MISSIONPLANNER`).

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, PoisonError, RwLock};
use std::time::{Duration, Instant};

use a2uav_common::events::emit;
use a2uav_common::geometry::Point;
use a2uav_common::mavlink_link::Link;
use a2uav_common::mission_items::Home;
use a2uav_common::mission_protocol::Peer;
use a2uav_common::mission_upload::{MissionSender, SenderOutput, UploadError};
use a2uav_common::timesync::OffsetEstimator;
use mavlink::dialects::common::{
    MISSION_ITEM_INT_DATA, MavMessage, MavMissionType, MavType, TIMESYNC_DATA,
};
use serde::Serialize;
use serde_json::json;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::time::{MissedTickBehavior, interval};
use tracing::{debug, info, warn};

/// The edge's MAVLink address.
pub const EDGE: Peer = (254, 190);
/// The agents' component id (onboard computer).
pub const AGENT_COMPONENT: u8 = 191;
/// A UAV is lost after this long without a heartbeat.
pub const LOST_AFTER: Duration = Duration::from_secs(5);

/// Per-UAV clock offsets, shared with the task listener.
#[derive(Clone, Debug, Default)]
pub struct ClockOffsets(Arc<RwLock<HashMap<u32, OffsetEstimator>>>);

impl ClockOffsets {
    /// A UAV-clock timestamp (µs) on the edge clock; unchanged for a UAV
    /// with no estimate yet.
    pub fn to_edge_us(&self, uav: u32, uav_us: u64) -> u64 {
        let m = self.0.read().unwrap_or_else(PoisonError::into_inner);
        m.get(&uav).map_or(uav_us, |e| e.to_edge_us(uav_us))
    }

    fn add(&self, uav: u32, t0: i64, tc1: i64, t3: i64) -> Option<i64> {
        let mut m = self.0.write().unwrap_or_else(PoisonError::into_inner);
        let e = m.entry(uav).or_default();
        e.add(t0, tc1, t3).then(|| e.offset_ns()).flatten()
    }

    /// UAV − edge offset in ns, if estimated.
    pub fn offset_ns(&self, uav: u32) -> Option<i64> {
        let m = self.0.read().unwrap_or_else(PoisonError::into_inner);
        m.get(&uav).and_then(OffsetEstimator::offset_ns)
    }
}

/// What the edge knows about one UAV.
#[derive(Clone, Debug, Serialize)]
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
    #[serde(skip)]
    last_heartbeat: Option<Instant>,
}

/// The fleet as seen from the edge.
pub type FleetState = Arc<RwLock<BTreeMap<u8, UavStatus>>>;

/// One UAV's upload result.
pub type UploadResult = (u8, Result<(), UploadError>);

/// A request to upload missions (system id → items) to several UAVs.
#[derive(Debug)]
pub struct Push {
    pub missions: Vec<(u8, Vec<MISSION_ITEM_INT_DATA>)>,
    pub done: oneshot::Sender<Vec<UploadResult>>,
}

fn now_ns() -> i64 {
    a2uav_common::clock::now_us() as i64 * 1000
}

fn edge_heartbeat() -> MavMessage {
    a2uav_common::mavlink_link::heartbeat(MavType::MAV_TYPE_GCS)
}

struct Batch {
    senders: BTreeMap<u8, MissionSender>,
    results: Vec<UploadResult>,
    done: Option<oneshot::Sender<Vec<UploadResult>>>,
    bar: indicatif::ProgressBar,
}

/// The control loop; runs until `stop` is raised.
#[derive(Debug)]
pub struct Control {
    pub link: Arc<Link>,
    pub fleet: FleetState,
    pub clocks: ClockOffsets,
    pub home: Home,
}

impl Control {
    fn status(map: &mut BTreeMap<u8, UavStatus>, id: u8) -> &mut UavStatus {
        map.entry(id).or_insert_with(|| UavStatus {
            id,
            alive: false,
            silent_s: f64::INFINITY,
            position: None,
            battery_percent: None,
            on_station: false,
            clock_offset_ms: None,
            last_heartbeat: None,
        })
    }

    fn on_message(&self, from: Peer, msg: &MavMessage) {
        if from == EDGE {
            return;
        }
        let id = from.0;
        let mut fleet = self.fleet.write().unwrap_or_else(PoisonError::into_inner);
        match msg {
            MavMessage::HEARTBEAT(_) if from.1 == AGENT_COMPONENT => {
                let s = Self::status(&mut fleet, id);
                if !s.alive {
                    s.alive = true;
                    info!(uav = id, "UAV seen");
                    emit("uav_seen", json!({ "uav": id }));
                }
                s.last_heartbeat = Some(Instant::now());
                s.silent_s = 0.0;
            }
            MavMessage::GLOBAL_POSITION_INT(p) => {
                let q = self.home.to_local(p.lat, p.lon);
                Self::status(&mut fleet, id).position = Some([q.x, q.y]);
            }
            MavMessage::BATTERY_STATUS(b) => {
                Self::status(&mut fleet, id).battery_percent = Some(b.battery_remaining);
            }
            MavMessage::MISSION_ITEM_REACHED(_) => {
                let s = Self::status(&mut fleet, id);
                if !s.on_station {
                    s.on_station = true;
                    emit(
                        "uav_on_station",
                        json!({ "uav": id, "position": s.position }),
                    );
                }
            }
            MavMessage::TIMESYNC(t) if t.tc1 != 0 => {
                if let Some(o) = self.clocks.add(u32::from(id), t.ts1, t.tc1, now_ns()) {
                    Self::status(&mut fleet, id).clock_offset_ms = Some(o as f64 / 1e6);
                }
            }
            _ => {}
        }
    }

    fn check_liveness(&self) {
        let mut fleet = self.fleet.write().unwrap_or_else(PoisonError::into_inner);
        for s in fleet.values_mut() {
            if let Some(t) = s.last_heartbeat {
                s.silent_s = t.elapsed().as_secs_f64();
                if s.alive && t.elapsed() > LOST_AFTER {
                    s.alive = false;
                    warn!(uav = s.id, silent_s = s.silent_s, "UAV lost");
                    emit("uav_lost", json!({ "uav": s.id }));
                }
            }
        }
    }

    async fn send_all(&self, out: Vec<SenderOutput>, id: u8, batch: &mut Batch) {
        for o in out {
            match o {
                SenderOutput::Send { peer, msg } => {
                    if let Err(e) = self.link.send(Some(peer.0), &msg).await {
                        warn!(uav = peer.0, error = %e, "cannot send");
                    }
                }
                SenderOutput::Finished(r) => {
                    match &r {
                        Ok(()) => info!(uav = id, "mission accepted"),
                        Err(e) => warn!(uav = id, error = %e, "mission upload failed"),
                    }
                    emit(
                        "mission_pushed",
                        json!({ "uav": id, "ok": r.is_ok(), "error": r.err().map(|e| e.to_string()) }),
                    );
                    batch.bar.inc(1);
                    batch.results.push((id, r));
                }
            }
        }
    }

    /// Runs the loop: receive, track, time-sync, upload.
    pub async fn run(self, mut pushes: mpsc::Receiver<Push>, mut stop: watch::Receiver<bool>) {
        let mut tick = interval(Duration::from_millis(100));
        tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let mut ticks = 0u64;
        let mut batch: Option<Batch> = None;
        loop {
            tokio::select! {
                r = self.link.recv() => match r {
                    Ok(r) => {
                        self.on_message(r.from, &r.msg);
                        if let Some(b) = batch.as_mut() {
                            if let Some(s) = b.senders.get_mut(&r.from.0) {
                                let out = s.handle(Instant::now(), r.from, &r.msg);
                                b.bar.set_message(format!("UAV {} item {}", r.from.0, s.progress));
                                self.send_all(out, r.from.0, b).await;
                            }
                        }
                    }
                    Err(e) => {
                        warn!(error = %e, "MAVLink receive failed");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                },
                p = pushes.recv(), if batch.is_none() => {
                    let Some(p) = p else { continue };
                    let now = Instant::now();
                    let bar = indicatif::ProgressBar::new(p.missions.len() as u64).with_style(
                        indicatif::ProgressStyle::with_template("{spinner} pushing missions [{bar:30}] {pos}/{len} UAVs {msg}")
                            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                            .progress_chars("=> "),
                    );
                    {
                        let mut fleet = self.fleet.write().unwrap_or_else(PoisonError::into_inner);
                        for (id, _) in &p.missions {
                            Self::status(&mut fleet, *id).on_station = false;
                        }
                    }
                    let mut b = Batch { senders: BTreeMap::new(), results: Vec::new(), done: Some(p.done), bar };
                    for (id, items) in p.missions {
                        let mut s = MissionSender::new((id, AGENT_COMPONENT), MavMissionType::MAV_MISSION_TYPE_MISSION, &items, now);
                        let out = s.start();
                        b.senders.insert(id, s);
                        self.send_all(out, id, &mut b).await;
                    }
                    batch = Some(b);
                }
                _ = tick.tick() => {
                    ticks += 1;
                    if let Some(b) = batch.as_mut() {
                        let now = Instant::now();
                        let ids: Vec<u8> = b.senders.keys().copied().collect();
                        for id in ids {
                            let out = match b.senders.get_mut(&id) {
                                Some(s) if s.poll_timeout().is_some_and(|t| t <= now) => s.handle_timeout(now),
                                _ => continue,
                            };
                            self.send_all(out, id, b).await;
                        }
                    }
                    if ticks % 10 == 0 {
                        self.check_liveness();
                        let _ = self.link.send(None, &edge_heartbeat()).await;
                        let alive: Vec<u8> = self.fleet.read().unwrap_or_else(PoisonError::into_inner)
                            .values().filter(|s| s.alive).map(|s| s.id).collect();
                        for id in alive {
                            let req = MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: now_ns(), target_system: id, target_component: AGENT_COMPONENT });
                            let _ = self.link.send(Some(id), &req).await;
                        }
                    }
                }
                _ = stop.changed() => break,
            }
            if let Some(b) = batch.as_mut() {
                if b.results.len() == b.senders.len() {
                    b.bar.finish_and_clear();
                    if let Some(done) = b.done.take() {
                        let _ = done.send(std::mem::take(&mut b.results));
                    }
                    batch = None;
                }
            }
        }
        debug!("control plane stopped");
    }
}

/// UAV ids alive now.
pub fn alive(fleet: &FleetState) -> Vec<u8> {
    fleet
        .read()
        .unwrap_or_else(PoisonError::into_inner)
        .values()
        .filter(|s| s.alive)
        .map(|s| s.id)
        .collect()
}

/// UAV ids alive now whose clock offset is known.
pub fn synced(fleet: &FleetState) -> Vec<u8> {
    fleet
        .read()
        .unwrap_or_else(PoisonError::into_inner)
        .values()
        .filter(|s| s.alive && s.clock_offset_ms.is_some())
        .map(|s| s.id)
        .collect()
}

/// A snapshot for reports and logs.
pub fn snapshot(fleet: &FleetState) -> Vec<UavStatus> {
    fleet
        .read()
        .unwrap_or_else(PoisonError::into_inner)
        .values()
        .cloned()
        .collect()
}

/// A planned position relative to σ.
pub fn relative_to(edge: Point, p: Point) -> Point {
    Point::new(p.x - edge.x, p.y - edge.y)
}
