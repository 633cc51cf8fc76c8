//! The edge's MAVLink control plane: one UDP endpoint for the whole fleet,
//! a thin loop around the sans-IO [`FleetController`].
//!
//! The loop owns the socket, the timer and the progress bar; the
//! controller decides (liveness, repair triggers, TIMESYNC, uploads). After
//! every step the loop publishes the controller's view into [`FleetState`]
//! for the rest of the edge, sends what it was told to send, and hands
//! repair requests to whoever plans ([`ControlEvent`]).
//!
//! The edge speaks as system 254, component 190 (`MAV_COMP_ID_MISSIONPLANNER`).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::{Arc, PoisonError, RwLock};
use std::time::Instant;

use a2uav_common::events::emit;
use a2uav_common::mav::mavlink_link::Link;
use a2uav_common::mav::mission_upload::UploadError;
use a2uav_common::mav::timesync::ClockOffsets;
use a2uav_common::planning::vocabulary::Home;
use mavlink::dialects::common::MISSION_ITEM_INT_DATA;
use tokio::sync::{mpsc, oneshot, watch};
use tracing::{debug, info, warn};

pub use crate::fleet_controller::Downloaded;
pub use crate::fleet_controller::{
    AGENT_COMPONENT, ControllerConfig, EDGE, UavStatus, relative_to,
};
use crate::fleet_controller::{Action, FleetController, Input, Now};

/// The fleet as seen from the edge.
pub type FleetState = Arc<RwLock<BTreeMap<u8, UavStatus>>>;

/// One UAV's upload result.
pub type UploadResult = (u8, Result<(), UploadError>);

/// A request to upload missions (system id → items) to several UAVs.
#[derive(Debug)]
pub struct Push {
    pub missions: Vec<(u8, Vec<MISSION_ITEM_INT_DATA>)>,
    /// The active UAVs of the plan these missions belong to (all of it, not
    /// only the UAVs pushed to); `None` leaves the plan in force unchanged.
    pub plan: Option<BTreeSet<u8>>,
    /// UAVs known to hold their places already (an adopted formation).
    pub on_station: Vec<u8>,
    pub done: oneshot::Sender<Vec<UploadResult>>,
}

/// A request to read several UAVs' current missions.
#[derive(Debug)]
pub struct Fetch {
    pub uavs: Vec<u8>,
    pub done: oneshot::Sender<Vec<Downloaded>>,
}

/// What the rest of the edge asks of the control plane.
#[derive(Debug)]
pub enum Request {
    Push(Push),
    Fetch(Fetch),
    /// Set watchers' compression levels (`A2_LEVEL`, confirmed or given up
    /// in the events `level_applied` / `level_unconfirmed`).
    SetLevels(Vec<(u8, a2uav_common::CompressionLevel)>),
}

/// What the control plane tells the planner.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlEvent {
    /// Planned UAVs lost (debounced): repair the formation.
    Repair { lost: Vec<u8> },
    /// A UAV back and steady: it can be planned again.
    Rejoined { uav: u8 },
    /// What a UAV's uplink measured (its `A2_LINK` report, 4 Hz).
    LinkReport {
        uav: u8,
        values: a2uav_common::mav::level_param::LinkValues,
    },
    /// A level set was never echoed (after every resend).
    LevelUnconfirmed {
        uav: u8,
        level: a2uav_common::CompressionLevel,
    },
}

fn now() -> Now {
    Now::read()
}

/// Requests waiting for their answer, by batch.
#[derive(Debug, Default)]
struct Waiting {
    pushes: HashMap<u64, oneshot::Sender<Vec<UploadResult>>>,
    fetches: HashMap<u64, oneshot::Sender<Vec<Downloaded>>>,
}

/// The control loop; runs until `stop` is raised.
#[derive(Debug)]
pub struct Control {
    pub link: Arc<Link>,
    pub fleet: FleetState,
    pub clocks: ClockOffsets,
    pub home: Home,
    pub config: ControllerConfig,
    /// Where repair requests go (none: they are only logged).
    pub events: Option<mpsc::UnboundedSender<ControlEvent>>,
}

impl Control {
    /// Runs the loop: receive, track, time-sync, upload.
    pub async fn run(self, mut requests: mpsc::Receiver<Request>, mut stop: watch::Receiver<bool>) {
        let mut core = FleetController::new(self.config, self.home, self.clocks.clone());
        let mut done = Waiting::default();
        let mut next_batch = 0u64;
        let mut bar: Option<indicatif::ProgressBar> = None;
        core.handle_timeout(now());
        loop {
            self.drain(&mut core, &mut done, &mut bar).await;
            let deadline = core
                .poll_timeout()
                .map(tokio::time::Instant::from_std)
                .unwrap_or_else(|| tokio::time::Instant::now() + self.config.tick);
            tokio::select! {
                r = self.link.recv() => match r {
                    Ok(r) => core.handle(now(), Input::Mavlink { from: r.from, msg: &r.msg }),
                    Err(e) => {
                        warn!(error = %e, "MAVLink receive failed");
                        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                    }
                },
                r = requests.recv() => {
                    let Some(r) = r else { continue };
                    next_batch += 1;
                    match r {
                        Request::Push(p) => {
                            done.pushes.insert(next_batch, p.done);
                            if let Some(active) = p.plan {
                                core.handle(now(), Input::Plan { active });
                            }
                            if !p.on_station.is_empty() {
                                core.handle(now(), Input::OnStation { uavs: p.on_station });
                            }
                            core.handle(now(), Input::Upload { batch: next_batch, missions: p.missions });
                        }
                        Request::Fetch(f) => {
                            done.fetches.insert(next_batch, f.done);
                            core.handle(now(), Input::Download { batch: next_batch, uavs: f.uavs });
                        }
                        Request::SetLevels(levels) => {
                            core.handle(now(), Input::SetLevels { levels });
                        }
                    }
                }
                () = tokio::time::sleep_until(deadline) => core.handle_timeout(now()),
                _ = stop.changed() => break,
            }
        }
        if let Some(b) = bar {
            b.finish_and_clear();
        }
        debug!("control plane stopped");
    }

    async fn drain(
        &self,
        core: &mut FleetController,
        done: &mut Waiting,
        bar: &mut Option<indicatif::ProgressBar>,
    ) {
        while let Some(a) = core.poll_action() {
            match a {
                Action::Send { to, msg } => {
                    if let Err(e) = self.link.send(to, &msg).await {
                        warn!(uav = ?to, error = %e, "cannot send");
                    }
                }
                Action::Event { name, data } => {
                    match name {
                        "uav_lost" => warn!(%data, "UAV lost"),
                        _ => info!(%data, "{name}"),
                    }
                    emit(name, data);
                }
                Action::UploadStarted { uavs, .. } => {
                    let b = indicatif::ProgressBar::new(uavs as u64).with_style(
                        indicatif::ProgressStyle::with_template(
                            "{spinner} pushing missions [{bar:30}] {pos}/{len} UAVs {msg}",
                        )
                        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                        .progress_chars("=> "),
                    );
                    *bar = Some(b);
                }
                Action::Uploaded {
                    uav,
                    result,
                    progress,
                } => {
                    match &result {
                        Ok(()) => info!(uav, "mission accepted"),
                        Err(e) => warn!(uav, error = %e, "mission upload failed"),
                    }
                    if let Some(b) = bar {
                        b.set_message(format!("UAV {uav} item {progress}"));
                        b.inc(1);
                    }
                }
                Action::UploadDone { batch, results } => {
                    if let Some(b) = bar.take() {
                        b.finish_and_clear();
                    }
                    if let Some(tx) = done.pushes.remove(&batch) {
                        let _ = tx.send(results);
                    }
                }
                Action::Downloaded { batch, results } => {
                    if let Some(tx) = done.fetches.remove(&batch) {
                        let _ = tx.send(results);
                    }
                }
                Action::Repair { lost } => {
                    if let Some(tx) = &self.events {
                        let _ = tx.send(ControlEvent::Repair { lost });
                    }
                }
                Action::Rejoined { uav } => {
                    if let Some(tx) = &self.events {
                        let _ = tx.send(ControlEvent::Rejoined { uav });
                    }
                }
                Action::LinkReport { uav, values } => {
                    if let Some(tx) = &self.events {
                        let _ = tx.send(ControlEvent::LinkReport { uav, values });
                    }
                }
                Action::LevelUnconfirmed { uav, level } => {
                    if let Some(tx) = &self.events {
                        let _ = tx.send(ControlEvent::LevelUnconfirmed { uav, level });
                    }
                }
            }
        }
        let statuses = core.statuses(Instant::now());
        let mut fleet = self.fleet.write().unwrap_or_else(PoisonError::into_inner);
        fleet.clear();
        fleet.extend(statuses.into_iter().map(|s| (s.id, s)));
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
