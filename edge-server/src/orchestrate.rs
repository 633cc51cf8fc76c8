//! `a2uav-edge serve --mission FILE`: the whole loop of the paper's system.
//!
//! 1. Start the task listener and the inference workers (tasks may arrive
//!    as soon as a UAV is on station).
//! 2. Open the MAVLink endpoint and wait for the mission's UAVs to
//!    heartbeat (up to a timeout; a UAV that stays silent is left out of the
//!    plan and named in the log).
//! 3. Plan with the chosen planner (Greedy-A²-TPP by default) on the Q
//!    table, over the UAVs that answered, and validate the formation.
//! 4. Push every UAV its assignment as a mission, all in parallel, and wait
//!    for the ACKs.
//! 5. Serve until SIGTERM; the report comes out as in plain `serve`.
//!
//! Plans are in the mission's metres; MAVLink positions are metres from σ
//! around the fleet's `[mavlink] home`, so each position is shifted by σ
//! before encoding.

use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::{Duration, Instant};

use a2uav_common::events::emit;
use a2uav_common::mav::mavlink_link::{Endpoint, Link, SigningKey};
use a2uav_common::mav::mission_items::{Assignment, encode, scenario_tag};
use a2uav_common::planning::formation::{Formation, FormationError, UavPlan};
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::QTable;
use a2uav_common::planning::vocabulary::{Home, NextHop, Role};
use serde_json::json;
use tokio::sync::{mpsc, oneshot, watch};
use tracing::{info, warn};

use crate::closed_loop::ClosedLoop;
use crate::config::ServeConfig;
use crate::control::{
    self, AGENT_COMPONENT, Control, ControlEvent, ControllerConfig, EDGE, FleetState, Push,
};
use crate::planner::{PlannerKind, milp::MilpOptions, plan_with};
use crate::report::Report;
use crate::serve::{self, ReportRequests, ServeError};
use a2uav_common::mav::timesync::ClockOffsets;

/// Everything `serve --mission` needs besides the serve configuration.
#[derive(Debug, Clone)]
pub struct MissionServe {
    pub mission: Mission,
    pub q: QTable,
    pub endpoint: Endpoint,
    pub home: Home,
    pub altitude_m: f32,
    pub key: Option<SigningKey>,
    pub planner: PlannerKind,
    pub milp: MilpOptions,
    /// How long to wait for the mission's UAVs to heartbeat.
    pub wait_for_fleet: Duration,
    /// Liveness and debounce timing of the control plane.
    pub control: ControllerConfig,
    /// How to repair the formation when a planned UAV is lost (`None`:
    /// only log it).
    pub repair: Option<crate::planner::repair::RepairOptions>,
    /// The operator's control socket ([`crate::operator`]) and whether it
    /// was asked for explicitly (then failing to bind it is an error; the
    /// default path only warns, e.g. when another edge holds it). `None`: off.
    pub control_socket: Option<(std::path::PathBuf, bool)>,
    /// Closed-loop compression ([`crate::closed_loop`]) with these
    /// thresholds; `None`: the plan's levels for the whole mission.
    pub closed_loop: Option<crate::level_controller::ControllerConfig>,
}

#[derive(Debug, thiserror::Error)]
pub enum OrchestrateError {
    #[error(transparent)]
    Serve(#[from] ServeError),
    #[error("MAVLink endpoint {endpoint}: {source}")]
    Link {
        endpoint: String,
        source: std::io::Error,
    },
    #[error("{0}")]
    Plan(String),
}

/// UAV `u`'s assignment in `f`, positions relative to σ (MAVLink
/// positions are metres from σ around the fleet's home).
pub fn assignment_of(f: &Formation, u: &UavPlan, altitude_m: f32) -> Assignment {
    let scenario = u
        .target
        .and_then(|t| f.targets.iter().find(|x| x.id == t))
        .map(|t| scenario_tag(&t.scenario));
    Assignment {
        position: control::relative_to(f.edge, u.pos()),
        altitude_m,
        role: u.role,
        target: u.target,
        level: u.level,
        next_hop: u.next_hop.unwrap_or(NextHop::Edge),
        scenario_tag: scenario,
    }
}

/// UAV `u`'s MAVLink system id.
pub fn system_id(u: &UavPlan) -> Result<u8, String> {
    u8::try_from(u.id)
        .ok()
        .filter(|&s| s > 0)
        .ok_or_else(|| format!("UAV {} is not a MAVLink system id (1..=255)", u.id))
}

/// The assignment items for every UAV of `f`, addressed to its system id.
pub fn missions(
    f: &Formation,
    home: Home,
    altitude_m: f32,
) -> Result<Vec<(u8, Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>)>, String> {
    f.uavs
        .iter()
        .map(|u| {
            let sys = system_id(u)?;
            // An idle UAV's missing hop is σ (it sends nothing); a relay's
            // or watcher's is a broken plan, not a link to σ.
            if u.role != Role::Idle && u.next_hop.is_none() {
                return Err(format!(
                    "{}; `a2uav-edge plan check` lists what is wrong with the plan",
                    FormationError::MissingNextHop(u.id)
                ));
            }
            let a = assignment_of(f, u, altitude_m);
            Ok((sys, encode(&a, home, (sys, AGENT_COMPONENT))))
        })
        .collect()
}

/// Waits until every UAV in `want` is alive and has a clock offset (so its
/// first task is already judged on the edge clock), or `limit` passes;
/// returns the UAVs alive by then.
async fn wait_for_fleet(fleet: &FleetState, want: &[u8], limit: Duration) -> Vec<u8> {
    let start = Instant::now();
    loop {
        let ready = control::synced(fleet);
        if want.iter().all(|w| ready.contains(w)) || start.elapsed() >= limit {
            let alive = control::alive(fleet);
            return want.iter().copied().filter(|w| alive.contains(w)).collect();
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A running control loop and the handles to drive it.
struct Running {
    fleet: FleetState,
    requests: mpsc::Sender<control::Request>,
    events: mpsc::UnboundedReceiver<ControlEvent>,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Running {
    async fn start(
        endpoint: &Endpoint,
        key: Option<&SigningKey>,
        home: Home,
        clocks: ClockOffsets,
        config: ControllerConfig,
    ) -> Result<Self, OrchestrateError> {
        let link =
            Link::open(endpoint, EDGE, key)
                .await
                .map_err(|source| OrchestrateError::Link {
                    endpoint: endpoint.to_string(),
                    source,
                })?;
        info!(%endpoint, signed = key.is_some(), "MAVLink endpoint up");
        let fleet = FleetState::default();
        let (stop, stop_rx) = watch::channel(false);
        let (requests, request_rx) = mpsc::channel(1);
        let (events_tx, events) = mpsc::unbounded_channel();
        let task = tokio::spawn(
            Control {
                link: Arc::new(link),
                fleet: fleet.clone(),
                clocks,
                home,
                config,
                events: Some(events_tx),
            }
            .run(request_rx, stop_rx),
        );
        Ok(Self {
            fleet,
            requests,
            events,
            stop,
            task,
        })
    }

    /// Uploads every mission at once; each UAV's result. `plan`: the
    /// active UAVs of the plan now in force.
    async fn push(
        &self,
        missions: Vec<(u8, Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>)>,
        plan: Option<BTreeSet<u8>>,
    ) -> Result<Vec<control::UploadResult>, OrchestrateError> {
        self.push_adopting(missions, plan, Vec::new()).await
    }

    /// [`Self::push`], telling the control plane that `on_station` hold
    /// their places already.
    async fn push_adopting(
        &self,
        missions: Vec<(u8, Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>)>,
        plan: Option<BTreeSet<u8>>,
        on_station: Vec<u8>,
    ) -> Result<Vec<control::UploadResult>, OrchestrateError> {
        let stopped = || OrchestrateError::Plan("control plane stopped".into());
        let (done, done_rx) = oneshot::channel();
        self.requests
            .send(control::Request::Push(Push {
                missions,
                plan,
                on_station,
                done,
            }))
            .await
            .map_err(|_| stopped())?;
        done_rx.await.map_err(|_| stopped())
    }

    /// Reads every UAV's current mission at once; each UAV's result.
    async fn fetch(&self, uavs: Vec<u8>) -> Result<Vec<control::Downloaded>, OrchestrateError> {
        let stopped = || OrchestrateError::Plan("control plane stopped".into());
        let (done, done_rx) = oneshot::channel();
        self.requests
            .send(control::Request::Fetch(control::Fetch { uavs, done }))
            .await
            .map_err(|_| stopped())?;
        done_rx.await.map_err(|_| stopped())
    }

    async fn stop(self) {
        let _ = self.stop.send(true);
        let _ = self.task.await;
    }
}

/// How long the old routes stay valid after a new plan is pushed.
pub const ROUTE_GRACE: Duration = Duration::from_secs(5);
static ROUTE_GENERATION: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

fn active_set(f: &Formation) -> BTreeSet<u8> {
    f.active_uavs()
        .filter_map(|u| u8::try_from(u.id).ok())
        .collect()
}

/// The `plan` event: a summary per UAV, and the whole formation (the
/// dashboard draws it; the mission record keeps it).
fn emit_plan(f: &Formation, fps: f64, plan_ms: f64, reason: &str) {
    // A declared overload is a plan, not an error (the printed Alg. 2 of
    // `greedy` and the fixed-level STBAs make them): its watcher sends a
    // load (level 100, or the STBA's fixed level) into a link that cannot
    // carry it, and the agents drop what waits past Δ. Said once per plan, so an operator can pick another
    // planner (`greedy-archive` shares links among targets instead).
    let overloaded = f.declared_overloaded();
    if !overloaded.is_empty() {
        warn!(planner = %f.planner, reason, targets = ?overloaded,
            "the plan declares targets overloaded: their level's load exceeds a link on their path");
    }
    let roles: Vec<serde_json::Value> = f
        .uavs
        .iter()
        .map(|u| json!({ "uav": u.id, "role": u.role, "target": u.target, "level": u.level.map(|l| l.get()), "next_hop": u.next_hop }))
        .collect();
    emit(
        "plan",
        json!({
            "planner": f.planner,
            "reason": reason,
            "uavs": roles,
            "expected_accomplished_per_s": f.expected_accomplished_per_s,
            "active": f.active_uavs().count(),
            "plan_ms": plan_ms,
            "fps": fps,
            "formation": f,
        }),
    );
}

/// The plan in force and the mission it serves (the UAVs it may use).
struct Plan {
    formation: Formation,
    mission: Mission,
    /// When the mission began at this edge (its first plan or adoption):
    /// what is left of `mission.duration_s` is counted from here.
    started: Instant,
}

/// Pushes `only` (or every UAV) of `f`; returns the UAVs that never took
/// theirs (the control plane retried each and excluded it: see
/// [`crate::fleet_controller`]).
async fn push_formation(
    ctl: &Running,
    f: &Formation,
    only: Option<&[u32]>,
    m: &MissionServe,
) -> Result<Vec<u8>, OrchestrateError> {
    let mut all = missions(f, m.home, m.altitude_m).map_err(OrchestrateError::Plan)?;
    if let Some(only) = only {
        all.retain(|(id, _)| only.contains(&u32::from(*id)));
    }
    let results = ctl.push(all, Some(active_set(f))).await?;
    let failed: Vec<u8> = results
        .iter()
        .filter(|r| r.1.is_err())
        .map(|r| r.0)
        .collect();
    let accepted = results.len() - failed.len();
    if !failed.is_empty() {
        warn!(
            ?failed,
            "some UAVs did not take their mission and are excluded"
        );
    }
    emit(
        "plan_pushed",
        json!({ "accepted": accepted, "failed": failed }),
    );
    if failed.is_empty() {
        info!(uavs = accepted, "every UAV accepted its mission");
    }
    Ok(failed)
}

/// The survivors of `plan` without `lost`, as the control plane sees them
/// now (see [`crate::planner::repair::survivors`]).
fn survivors(ctl: &Running, plan: &Plan, lost: &[u32]) -> Mission {
    crate::planner::repair::survivors(&plan.mission, &control::snapshot(&ctl.fleet), lost)
}

/// What is left of `mission` now: the rest of the duration and of each
/// battery ([`crate::planner::repair::remaining`]); what a new plan must fit.
fn remaining(ctl: &Running, plan: &Plan, mission: &Mission) -> Mission {
    crate::planner::repair::remaining(
        mission,
        &control::snapshot(&ctl.fleet),
        plan.started.elapsed().as_secs_f64(),
    )
}

/// Makes `new` the plan in force: routes, then the missions of `changed`.
/// Returns the UAVs that never took theirs (excluded by the control plane).
async fn adopt(
    ctl: &Running,
    m: &MissionServe,
    plan: &mut Plan,
    new: Plan,
    changed: &[u32],
    routes: &a2uav_common::wire::admission::Routes,
) -> Result<Vec<u32>, OrchestrateError> {
    let hops = |f: &Formation| -> Vec<(u32, NextHop)> {
        f.uavs
            .iter()
            .filter_map(|u| u.next_hop.map(|h| (u.id, h)))
            .collect()
    };
    // Old and new routes are both valid while UAVs switch over, and for
    // ROUTE_GRACE after: frames already queued on an old route still drain.
    routes.also(hops(&new.formation));
    let failed = push_formation(ctl, &new.formation, Some(changed), m).await?;
    let generation = ROUTE_GENERATION.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
    let (routes2, settled) = (routes.clone(), hops(&new.formation));
    tokio::spawn(async move {
        tokio::time::sleep(ROUTE_GRACE).await;
        // Only if no newer plan was adopted meanwhile.
        if ROUTE_GENERATION.load(std::sync::atomic::Ordering::SeqCst) == generation {
            routes2.replace(settled);
        }
    });
    *plan = new;
    Ok(failed.into_iter().map(u32::from).collect())
}

/// Repairs `plan` after `lost` (and after any UAV that then refuses its
/// new mission, excluded like a lost one).
async fn repair_after(
    ctl: &Running,
    m: &MissionServe,
    plan: &mut Plan,
    mut lost: Vec<u32>,
    opts: &crate::planner::repair::RepairOptions,
    routes: &a2uav_common::wire::admission::Routes,
) -> Result<(), OrchestrateError> {
    // Each round removes at least one UAV from the plan's fleet: it ends.
    while !lost.is_empty() {
        let started = Instant::now();
        let survivors = survivors(ctl, plan, &lost);
        let now = remaining(ctl, plan, &survivors);
        let r = match crate::planner::repair::repair(&plan.formation, &now, &m.q, &lost, opts) {
            Ok(r) => r,
            Err(e) => {
                // The mission goes on with the formation it has.
                warn!(?lost, error = %e, "repair failed; keeping the current formation");
                emit(
                    "repair_failed",
                    json!({ "lost": lost, "error": e.to_string() }),
                );
                return Ok(());
            }
        };
        let plan_ms = started.elapsed().as_secs_f64() * 1e3;
        emit(
            "repair",
            json!({
                "lost": lost,
                "kind": r.kind,
                "changed": r.changed,
                "promoted": r.promoted,
                "local_expected_per_s": r.local_expected,
                "full_expected_per_s": r.full_expected,
                "plan_ms": plan_ms,
            }),
        );
        info!(?lost, kind = ?r.kind, changed = ?r.changed, plan_ms, "repairing the formation");
        emit_plan(&r.formation, m.mission.fps, plan_ms, "repair");
        let new = Plan {
            formation: r.formation,
            mission: survivors,
            started: plan.started,
        };
        lost = adopt(ctl, m, plan, new, &r.changed, routes).await?;
    }
    Ok(())
}

/// The formation the UAVs of `mission` are flying, read back from their
/// missions (mission download) and validated; `Err` says why not (a UAV
/// silent or without an assignment, assignments that are no formation of
/// this mission).
async fn adopt_in_force(
    ctl: &Running,
    m: &MissionServe,
    mission: &Mission,
) -> Result<Result<Formation, String>, OrchestrateError> {
    let ids: Vec<u8> = mission
        .uavs
        .iter()
        .filter_map(|u| u8::try_from(u.id).ok())
        .collect();
    let mut assignments = std::collections::BTreeMap::new();
    let fleet = control::snapshot(&ctl.fleet);
    for (uav, r) in ctl.fetch(ids).await? {
        let items = match r {
            Ok(items) => items,
            Err(e) => return Ok(Err(format!("UAV {uav}: mission download failed: {e}"))),
        };
        if items.is_empty() {
            // Nothing assigned (an agent restarted too): idle where it is.
            let at = fleet
                .iter()
                .find(|s| s.id == uav)
                .and_then(|s| s.position)
                .unwrap_or([0.0, 0.0]);
            assignments.insert(
                u32::from(uav),
                Assignment {
                    position: a2uav_common::planning::geometry::Point::new(at[0], at[1]),
                    altitude_m: m.altitude_m,
                    role: Role::Idle,
                    target: None,
                    level: None,
                    next_hop: NextHop::Edge,
                    scenario_tag: None,
                },
            );
            continue;
        }
        match a2uav_common::mav::mission_items::decode(&items, m.home) {
            Ok(a) => {
                assignments.insert(u32::from(uav), a);
            }
            Err(e) => return Ok(Err(format!("UAV {uav}: no assignment: {e}"))),
        }
    }
    let f = match crate::planner::adopt::adopted(mission, &m.q, &assignments) {
        Ok(f) => f,
        Err(e) => return Ok(Err(e.to_string())),
    };
    Ok(f.validate(mission, &m.q)
        .map(|()| f)
        .map_err(|e| format!("invalid formation: {e}")))
}

/// Share of the need kept in reserve by the energy trigger.
pub const ENERGY_RESERVE: f64 = 0.2;
/// Speed assumed for the flight home, m/s (the paper's maximum).
pub const RETURN_SPEED_M_S: f64 = 5.0;

/// Active UAVs whose measured battery no longer covers the rest of the
/// mission plus the flight home with [`ENERGY_RESERVE`]: (UAV, seconds
/// left, seconds needed).
fn low_batteries(
    ctl: &Running,
    m: &MissionServe,
    plan: &Plan,
    elapsed: Duration,
) -> Vec<(u32, f64, f64)> {
    let station_s = m.mission.duration_s - elapsed.as_secs_f64();
    let fleet = control::snapshot(&ctl.fleet);
    plan.formation
        .active_uavs()
        .filter_map(|u| {
            let s = fleet.iter().find(|s| u32::from(s.id) == u.id && s.alive)?;
            let left = s.battery_s_left?;
            let home_m = s
                .position
                .map_or_else(|| u.pos().dist(m.mission.edge), |p| p[0].hypot(p[1]));
            let need = crate::battery_watch::Need {
                station_s,
                home_m,
                speed_m_s: RETURN_SPEED_M_S,
                reserve: ENERGY_RESERVE,
            };
            (left < need.seconds()).then_some((u.id, left, need.seconds()))
        })
        .collect()
}

/// Replaces `low` (repair around them), then sends each home to σ.
async fn send_home(
    ctl: &Running,
    m: &MissionServe,
    plan: &mut Plan,
    low: Vec<(u32, f64, f64)>,
    routes: &a2uav_common::wire::admission::Routes,
) -> Result<(), OrchestrateError> {
    for (uav, left, need) in &low {
        warn!(
            uav,
            seconds_left = left,
            seconds_needed = need,
            "battery low: replacing the UAV and sending it home"
        );
    }
    let Some(opts) = &m.repair else {
        for (uav, left, need) in &low {
            warn!(
                uav,
                seconds_left = left,
                seconds_needed = need,
                "battery low and repair is off (--on-loss none): the UAV stays"
            );
            emit(
                "battery_low",
                json!({ "uav": uav, "seconds_left": left, "seconds_needed": need }),
            );
        }
        return Ok(());
    };
    let ids: Vec<u32> = low.iter().map(|l| l.0).collect();
    repair_after(ctl, m, plan, ids.clone(), opts, routes).await?;
    // Only UAVs the repair took out of the plan go home; one a failed
    // repair kept stays on station.
    let replaced: Vec<u32> = ids
        .iter()
        .copied()
        .filter(|id| plan.formation.uavs.iter().all(|u| u.id != *id))
        .collect();
    if replaced.is_empty() {
        return Ok(());
    }
    // Home: an idle mission at σ, pushed to these UAVs only, with the plan
    // in force as the controller's active set.
    let mut home = plan.formation.clone();
    home.uavs.extend(replaced.iter().map(|&id| UavPlan {
        id,
        x: m.mission.edge.x,
        y: m.mission.edge.y,
        role: Role::Idle,
        target: None,
        next_hop: None,
        level: None,
    }));
    let refused = push_formation(ctl, &home, Some(&replaced), m).await?;
    for (uav, left, need) in low.into_iter().filter(|l| replaced.contains(&l.0)) {
        let ok = !refused.contains(&u8::try_from(uav).unwrap_or(0));
        emit(
            "uav_home",
            json!({ "uav": uav, "seconds_left": left, "seconds_needed": need, "accepted": ok }),
        );
    }
    Ok(())
}

/// Applies an operator command: edits the mission, re-plans the fleet in
/// force over it and pushes the UAVs whose assignment changed.
async fn operate(
    ctl: &Running,
    m: &MissionServe,
    plan: &mut Plan,
    command: &crate::mission_edit::OperatorCommand,
    routes: &a2uav_common::wire::admission::Routes,
) -> Result<serde_json::Value, OrchestrateError> {
    use crate::mission_edit::{Edit, apply};
    let status = |plan: &Plan| {
        json!({
            "ok": true,
            "targets": plan.mission.targets.iter().map(|t| t.id).collect::<Vec<_>>(),
            "active": active_set(&plan.formation),
            "expected_accomplished_per_s": plan.formation.expected_accomplished_per_s,
        })
    };
    let (edited, edit) = match apply(&plan.mission, &m.q, command) {
        Ok(x) => x,
        Err(e) => {
            warn!(error = %e, "operator command refused");
            emit("operator_refused", json!({ "error": e.to_string() }));
            return Ok(json!({ "ok": false, "error": e.to_string() }));
        }
    };
    if edit == Edit::Nothing {
        return Ok(status(plan));
    }
    let started = Instant::now();
    let mut edited = edited;
    edited.uavs = survivors(ctl, plan, &[]).uavs;
    let now = remaining(ctl, plan, &edited);
    // A plan that fails or does not validate is the operator's answer,
    // not the mission's end: the formation in force stays.
    let f = match plan_with(m.planner, &now, &m.q, &m.milp) {
        Ok(f) => match f.validate(&now, &m.q) {
            Ok(()) => f,
            Err(e) => {
                return Ok(
                    json!({ "ok": false, "error": format!("{}: invalid formation: {e}", m.planner.name()) }),
                );
            }
        },
        Err(e) => {
            return Ok(json!({ "ok": false, "error": format!("{}: {e}", m.planner.name()) }));
        }
    };
    let plan_ms = started.elapsed().as_secs_f64() * 1e3;
    let changed = crate::planner::repair::changed(&plan.formation, &f);
    match &edit {
        Edit::TargetAdded(id) => {
            let t = edited.targets.iter().find(|t| t.id == *id);
            emit(
                "target_added",
                json!({ "target": id, "x": t.map(|t| t.x), "y": t.map(|t| t.y), "scenario": t.map(|t| &t.scenario) }),
            );
        }
        Edit::TargetRemoved(id) => emit("target_removed", json!({ "target": id })),
        Edit::Nothing => {}
    }
    emit_plan(&f, m.mission.fps, plan_ms, "operator");
    let new = Plan {
        formation: f,
        mission: edited,
        started: plan.started,
    };
    let refused = adopt(ctl, m, plan, new, &changed, routes).await?;
    if !refused.is_empty() {
        if let Some(opts) = &m.repair {
            repair_after(ctl, m, plan, refused, opts, routes).await?;
        }
    }
    let mut out = status(plan);
    out["edit"] = json!(edit);
    out["changed"] = json!(changed);
    Ok(out)
}

/// One step of the closed loop: follows the formation in force, then a
/// link report (or, without one, a tick); sends the levels that change.
async fn follow_levels(
    ctl: &Running,
    l: &mut ClosedLoop,
    plan: &Plan,
    q: &QTable,
    report: Option<(u8, a2uav_common::mav::level_param::LinkValues)>,
) -> Result<(), OrchestrateError> {
    let resend = match l.follow(&plan.formation, &plan.mission, q) {
        Ok(Some(resend)) => {
            info!("closed loop follows the new formation (its levels are the ceiling)");
            resend
        }
        Ok(None) => Vec::new(),
        Err(e) => {
            warn!(error = %e, "closed loop cannot follow the new formation; levels stay");
            return Ok(());
        }
    };
    let rebuilt = resend.len();
    let mut changes = resend;
    changes.extend(match report {
        Some((uav, v)) => l.report(uav, v),
        None => l.tick(),
    });
    if changes.is_empty() {
        return Ok(());
    }
    let mut sets = Vec::new();
    for (i, c) in changes.iter().enumerate() {
        let Ok(uav) = u8::try_from(c.uav) else {
            continue;
        };
        let planned = plan
            .formation
            .uavs
            .iter()
            .find(|u| u.id == c.uav)
            .and_then(|u| u.level)
            .map(|l| l.get());
        let cause = match report {
            _ if i < rebuilt => json!("formation"),
            Some((from, v)) => json!({ "link": from, "goodput_bytes_per_s": v.goodput_bytes_per_s,
                                        "queueing_delay_s": v.queueing_delay_s, "queued": v.queued }),
            None => json!("probe"),
        };
        info!(uav, level = %c.level, ?planned, "level change");
        emit(
            "level_changed",
            json!({ "uav": uav, "level": c.level.get(), "planned": planned, "cause": cause }),
        );
        sets.push((uav, c.level));
    }
    ctl.requests
        .send(control::Request::SetLevels(sets))
        .await
        .map_err(|_| OrchestrateError::Plan("control plane stopped".into()))
}

/// `serve --mission` after the first plan: repairs the formation on every
/// loss the control plane reports, offers rejoined UAVs to the next plan,
/// and applies operator commands.
async fn keep_formation(
    ctl: &mut Running,
    m: &MissionServe,
    mut plan: Plan,
    routes: &a2uav_common::wire::admission::Routes,
    mut operator: mpsc::Receiver<crate::operator::Request>,
) -> Result<(), OrchestrateError> {
    let mut energy_tick = tokio::time::interval(Duration::from_secs(1));
    energy_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // Each UAV's low battery is acted on (or warned about) once.
    let mut low_seen: BTreeSet<u32> = BTreeSet::new();
    let mut levels = match &m.closed_loop {
        Some(cfg) => match ClosedLoop::new(cfg.clone(), &plan.formation, &plan.mission, &m.q) {
            Ok(l) => {
                info!("closed-loop compression on");
                Some(l)
            }
            Err(e) => return Err(OrchestrateError::Plan(format!("--closed-loop: {e}"))),
        },
        None => None,
    };
    loop {
        let ev = tokio::select! {
            ev = ctl.events.recv() => match ev {
                Some(ev) => ev,
                None => return Ok(()),
            },
            _ = energy_tick.tick() => {
                if let Some(l) = levels.as_mut() {
                    follow_levels(ctl, l, &plan, &m.q, None).await?;
                }
                let low: Vec<_> = low_batteries(ctl, m, &plan, plan.started.elapsed())
                    .into_iter()
                    .filter(|l| low_seen.insert(l.0))
                    .collect();
                if !low.is_empty() {
                    send_home(ctl, m, &mut plan, low, routes).await?;
                }
                continue;
            }
            Some(req) = operator.recv() => {
                let answer = operate(ctl, m, &mut plan, &req.command, routes).await?;
                let _ = req.reply.send(answer);
                continue;
            }
        };
        match ev {
            ControlEvent::LinkReport { uav, values } => {
                if let Some(l) = levels.as_mut() {
                    follow_levels(ctl, l, &plan, &m.q, Some((uav, values))).await?;
                }
            }
            ControlEvent::LevelUnconfirmed { uav, level } => {
                // Still the level the loop wants, and the UAV still heard
                // (a lost one is the repair's business): send it again.
                let alive = control::alive(&ctl.fleet).contains(&uav);
                if alive && levels.as_ref().and_then(|l| l.level(uav)) == Some(level) {
                    warn!(uav, %level, "level never confirmed; sending it again");
                    ctl.requests
                        .send(control::Request::SetLevels(vec![(uav, level)]))
                        .await
                        .map_err(|_| OrchestrateError::Plan("control plane stopped".into()))?;
                }
            }
            ControlEvent::Rejoined { uav } => {
                // Back in the mission's fleet as an idle UAV.
                let Some(spec) = m.mission.uavs.iter().find(|u| u.id == u32::from(uav)) else {
                    continue;
                };
                if plan.mission.uavs.iter().all(|u| u.id != spec.id) {
                    // It may still hold the role it had before it was lost,
                    // next to its replacement: tell it to idle where it is.
                    let here = control::snapshot(&ctl.fleet)
                        .into_iter()
                        .find(|s| s.id == uav)
                        .and_then(|s| s.position)
                        .map_or((spec.x, spec.y), |p| {
                            (m.mission.edge.x + p[0], m.mission.edge.y + p[1])
                        });
                    let mut spec = spec.clone();
                    (spec.x, spec.y) = here;
                    let idle = UavPlan {
                        id: spec.id,
                        x: here.0,
                        y: here.1,
                        role: Role::Idle,
                        target: None,
                        next_hop: None,
                        level: None,
                    };
                    plan.mission.uavs.push(spec);
                    plan.formation.uavs.push(idle);
                    emit("uav_available", json!({ "uav": uav }));
                    let f = plan.formation.clone();
                    push_formation(ctl, &f, Some(&[u32::from(uav)]), m).await?;
                }
            }
            ControlEvent::Repair { lost } => {
                let lost: Vec<u32> = lost.into_iter().map(u32::from).collect();
                match &m.repair {
                    Some(opts) => repair_after(ctl, m, &mut plan, lost, opts, routes).await?,
                    None => warn!(?lost, "planned UAVs lost; repair is off (--on-loss none)"),
                }
            }
        }
    }
}

/// Plans, pushes and serves until `shutdown`.
pub async fn run(
    m: MissionServe,
    cfg: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
    reports: ReportRequests,
) -> Result<Report, OrchestrateError> {
    // The data plane judges tasks on the offsets the control plane
    // measures, and checks QUIC peers against the routes it pushes.
    let mut shared = crate::config::Shared::for_config(&cfg);
    let routes = shared.routes.clone();
    // Under MAVLink control the fleet file's routes are only a fallback the
    // UAVs do not follow, and a restarted edge's fleet may still fly the
    // previous plan: until this edge plans or adopts a formation it knows
    // only who belongs to the mission (see docs/security.md).
    routes.members_only(m.mission.uavs.iter().map(|u| u.id));
    let mut ctl = Running::start(
        &m.endpoint,
        m.key.as_ref(),
        m.home,
        shared.clocks.clone(),
        m.control,
    )
    .await?;
    let fleet_state = ctl.fleet.clone();
    let (operator_tx, operator_rx) = mpsc::channel(4);
    shared.fleet = Some(fleet_state.clone());
    shared.operator = Some(operator_tx.clone());
    let socket = match &m.control_socket {
        Some((path, explicit)) => match crate::operator::listen(path, operator_tx).await {
            Ok(task) => Some((path.clone(), task)),
            Err(e) if !explicit => {
                warn!(socket = %path.display(), error = %e, "no operator control socket (pass --control-socket PATH)");
                None
            }
            Err(e) => {
                return Err(OrchestrateError::Plan(format!(
                    "--control-socket {}: {e}",
                    path.display()
                )));
            }
        },
        None => None,
    };

    // The data plane first: UAVs stream as soon as they are on station.
    let (serve_stop_tx, mut serve_stop_rx) = watch::channel(false);
    let serving = tokio::spawn(serve::run(
        cfg,
        shared,
        async move {
            let _ = serve_stop_rx.changed().await;
        },
        reports,
    ));
    tokio::pin!(shutdown);

    let plan_and_push = async {
        let want: Vec<u8> = m
            .mission
            .uavs
            .iter()
            .filter_map(|u| u8::try_from(u.id).ok())
            .collect();
        info!(
            uavs = want.len(),
            timeout_s = m.wait_for_fleet.as_secs_f64(),
            "waiting for the fleet's heartbeats and clock offsets"
        );
        let alive = wait_for_fleet(&fleet_state, &want, m.wait_for_fleet).await;
        let missing: Vec<u8> = want
            .iter()
            .copied()
            .filter(|w| !alive.contains(w))
            .collect();
        if alive.is_empty() {
            return Err(OrchestrateError::Plan(format!(
                "no UAV of the mission sent a heartbeat within {:?}",
                m.wait_for_fleet
            )));
        }
        if !missing.is_empty() {
            warn!(?missing, "planning without UAVs that stayed silent");
        }
        let mut mission = m.mission.clone();
        mission
            .uavs
            .retain(|u| u8::try_from(u.id).is_ok_and(|i| alive.contains(&i)));
        // Plan from where the UAVs are: after an edge restart they are on
        // station, and the assignment (which minimises travel) gives each
        // its place back instead of moving the fleet.
        let reported = control::snapshot(&fleet_state);
        let mut away = Vec::new();
        for u in &mut mission.uavs {
            if let Some(p) = reported
                .iter()
                .find(|s| u32::from(s.id) == u.id)
                .and_then(|s| s.position)
            {
                (u.x, u.y) = (mission.edge.x + p[0], mission.edge.y + p[1]);
                if p[0].hypot(p[1]) > 1.0 {
                    away.push(u.id);
                }
            }
        }
        if !away.is_empty() {
            info!(
                ?away,
                "UAVs away from σ (edge restart?): reading their missions"
            );
            let started = Instant::now();
            match adopt_in_force(&ctl, &m, &mission).await? {
                Ok(f) => {
                    let plan_ms = started.elapsed().as_secs_f64() * 1e3;
                    emit(
                        "resumed",
                        json!({ "away_from_sigma": away, "adopted": true }),
                    );
                    info!(
                        expected_per_s = f.expected_accomplished_per_s,
                        "adopted the formation the fleet is flying"
                    );
                    emit_plan(&f, m.mission.fps, plan_ms, "resumed");
                    routes.replace(f.uavs.iter().filter_map(|u| u.next_hop.map(|h| (u.id, h))));
                    // Nothing to push: the controller learns the plan in
                    // force, and that its UAVs stand where it puts them.
                    let fleet = control::snapshot(&ctl.fleet);
                    let placed: Vec<u8> = f
                        .uavs
                        .iter()
                        .filter(|u| {
                            fleet.iter().any(|s| {
                                u32::from(s.id) == u.id
                                    && s.position.is_some_and(|p| {
                                        (mission.edge.x + p[0] - u.x)
                                            .hypot(mission.edge.y + p[1] - u.y)
                                            < 1.0
                                    })
                            })
                        })
                        .filter_map(|u| u8::try_from(u.id).ok())
                        .collect();
                    ctl.push_adopting(Vec::new(), Some(active_set(&f)), placed)
                        .await?;
                    let plan = Plan {
                        formation: f,
                        mission,
                        started: Instant::now(),
                    };
                    return keep_formation(&mut ctl, &m, plan, &routes, operator_rx).await;
                }
                Err(why) => {
                    warn!(%why, "cannot adopt the fleet's missions; planning from the reported positions");
                    emit(
                        "resumed",
                        json!({ "away_from_sigma": away, "adopted": false, "why": why }),
                    );
                }
            }
        }
        let started = Instant::now();
        let f = plan_with(m.planner, &mission, &m.q, &m.milp)
            .map_err(|e| OrchestrateError::Plan(format!("{}: {e}", m.planner.name())))?;
        f.validate(&mission, &m.q).map_err(|e| {
            OrchestrateError::Plan(format!("{}: invalid formation: {e}", m.planner.name()))
        })?;
        emit_plan(
            &f,
            m.mission.fps,
            started.elapsed().as_secs_f64() * 1e3,
            "initial",
        );
        info!(planner = %f.planner, expected_per_s = f.expected_accomplished_per_s, "plan ready; pushing missions");
        // QUIC peers are checked against the pushed tree.
        routes.replace(f.uavs.iter().filter_map(|u| u.next_hop.map(|h| (u.id, h))));
        let refused = push_formation(&ctl, &f, None, &m).await?;
        let mut plan = Plan {
            formation: f,
            mission,
            started: Instant::now(),
        };
        if !refused.is_empty() {
            let refused: Vec<u32> = refused.into_iter().map(u32::from).collect();
            if let Some(opts) = &m.repair {
                repair_after(&ctl, &m, &mut plan, refused, opts, &routes).await?;
            }
        }
        keep_formation(&mut ctl, &m, plan, &routes, operator_rx).await
    };

    let work = async {
        tokio::select! {
            r = plan_and_push => r?,
            () = &mut shutdown => return Ok(()),
        }
        (&mut shutdown).await;
        Ok::<(), OrchestrateError>(())
    };
    let mut serving = serving;
    let (outcome, report) = tokio::select! {
        r = work => {
            let _ = serve_stop_tx.send(true);
            (r, (&mut serving).await)
        }
        // The listener stopped on its own: it could not start.
        r = &mut serving => (Ok(()), r),
    };
    let report =
        report.map_err(|e| OrchestrateError::Plan(format!("task listener panicked: {e}")))?;
    ctl.stop().await;
    if let Some((path, task)) = socket {
        task.abort();
        let _ = std::fs::remove_file(path);
    }
    emit("fleet", json!({ "uavs": control::snapshot(&fleet_state) }));
    outcome?;
    Ok(report?)
}

/// `a2uav-edge push`: uploads a saved plan to the fleet and returns each
/// UAV's result (no task listener).
pub async fn push_plan(
    f: &Formation,
    endpoint: &Endpoint,
    home: Home,
    altitude_m: f32,
    key: Option<&SigningKey>,
    wait: Duration,
) -> Result<Vec<control::UploadResult>, OrchestrateError> {
    let ctl = Running::start(
        endpoint,
        key,
        home,
        ClockOffsets::default(),
        ControllerConfig::default(),
    )
    .await?;
    let all = missions(f, home, altitude_m).map_err(OrchestrateError::Plan)?;
    let want: Vec<u8> = all.iter().map(|m| m.0).collect();
    let alive = wait_for_fleet(&ctl.fleet, &want, wait).await;
    let missing: Vec<u8> = want
        .iter()
        .copied()
        .filter(|w| !alive.contains(w))
        .collect();
    if !missing.is_empty() {
        warn!(
            ?missing,
            "no heartbeat; pushing anyway (the upload retries)"
        );
    }
    let results = ctl.push(all, None).await;
    ctl.stop().await;
    results
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_with_an_active_uav_without_a_next_hop_is_not_pushed() {
        let m = a2uav_common::planning::mission::Mission::random(
            1,
            20,
            3,
            &["maritime".to_string(), "tools".to_string()],
        );
        let q = crate::planner::tests::test_q();
        let mut f = crate::planner::plan(crate::planner::PlannerKind::Greedy, &m, &q).unwrap();
        assert!(missions(&f, Home::default(), 10.0).is_ok());
        let u = f
            .uavs
            .iter_mut()
            .find(|u| u.role != Role::Idle)
            .expect("the plan covers a target");
        u.next_hop = None;
        let id = u.id;
        let err = missions(&f, Home::default(), 10.0).unwrap_err();
        assert!(
            err.starts_with(&format!("UAV {id} has a role but no next hop")),
            "{err}"
        );
    }
}
