//! Sweep `g`: a relay of the Greedy formation fails mid-mission, and the
//! fleet answers with no repair, the local repair, or a full re-plan
//! (`a2uav-edge evaluate --sweep g`; docs/evaluation.md).
//!
//! One run per seed and response, all three on the same mission, the same
//! failure and the same task images (paired):
//! 1. Greedy-A²-TPP plans 20 UAVs × 4 targets (sweep d's instance). The
//!    relay with the most watchers behind it ([`failing_relay`]; ties: the
//!    lowest id) dies at [`FAIL_AT_S`]: in ns-3 its radio goes silent, and
//!    whatever it holds is lost. A seed whose formation has no relay is
//!    skipped (and counted).
//! 2. The edge notices after the loss timeout ([`DETECT_S`], the daemon's
//!    `--lost-after-s` default) and pushes the repair ([`PUSH_S`], measured
//!    in docs/fleet-control.md). The response ([`recover`]) is
//!    - `none`: nothing; the orphaned watchers keep sending into the dead
//!      relay, and their tasks expire at the UAV;
//!    - `local`: [`repair::local_repair`], the nearest idle UAV takes the
//!      relay's place (fails when no idle UAV can reach it);
//!    - `full`: Greedy over the survivors, each starting where it is.
//!
//!    A UAV whose assignment changes stops its own stream when the push
//!    reaches it and flies at [`SPEED_M_S`]; the new formation is in place
//!    when the last one arrives (`applied_at_s`), when every changed UAV
//!    switches its next hop (tasks not yet handed to TCP move to the new
//!    connection, as the agents' uplinks retarget; the old connection's
//!    buffer is lost with it) and the new watchers start their streams.
//!    A UAV re-levelled in place only stops its own stream; it keeps
//!    relaying.
//! 3. Tasks ([`spliced_tasks`]): each target's frames k = 0, 1, … with the
//!    image of frame k the same in every response; frame k comes from the
//!    UAV that watches the target at its creation time (none while the
//!    watcher flies).
//!
//! Scores, all at Δ = 0.1 s and as shares of the nominal frames of the
//! targets the formation covered before the failure: over the whole
//! mission, before the failure, after [`AFTER_FROM_S`] (every response in
//! place), and after it for the orphaned targets only; and the time from
//! the failure to the first on-time delivery of an orphaned target's task.
//!
//! What this leaves out: flight is out of radio range from the push until
//! `applied_at_s` (a UAV in flight neither relays nor streams), then a jump
//! into place; the push is a constant delay (the MAVLink traffic is not
//! simulated).

use std::path::Path;

use a2uav_common::planning::formation::Formation;
use a2uav_common::planning::mission::{LinkModel, Mission};
use a2uav_common::planning::qtable::QTable;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use serde::{Deserialize, Serialize};

use crate::evaluation::evaluate::{
    NetParams, SimResult, SimTask, mean_ci95, scenario_text, simulate, tasks_for,
};
use crate::evaluation::sweeps::{Geometry, file_sha256, ns3_sha256, place_reachable, sha256_hex};
use crate::planner::milp::MilpOptions;
use crate::planner::{PlannerKind, plan_with, repair};

/// When the relay dies, s of simulated time.
pub const FAIL_AT_S: f64 = 5.0;
/// The edge's loss timeout (`serve --lost-after-s` default).
pub const DETECT_S: f64 = 3.0;
/// From the decision to the UAVs holding their new mission.
pub const PUSH_S: f64 = 0.3;
/// Flight speed of a repositioned UAV, m/s.
pub const SPEED_M_S: f64 = 10.0;
/// The "after" window starts here (every response is in place by then in
/// the runs measured; a later `applied_at_s` is reported).
pub const AFTER_FROM_S: f64 = 15.0;
/// The deadline scored.
pub const DELTA_S: f64 = 0.1;
/// The sweep's instance (sweep d's).
pub const UAVS: usize = 20;
pub const TARGETS: usize = 4;
/// Sequence numbers of the repaired formation's tasks start here.
const PHASE2_SEQ: u64 = 1 << 32;
/// Bumped whenever a cached [`FailureRun`]'s meaning changes.
const SCHEMA: u32 = 1;

/// How the fleet answers the failure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Response {
    None,
    Local,
    Full,
}

impl Response {
    pub const ALL: [Self; 3] = [Self::None, Self::Local, Self::Full];

    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Local => "local",
            Self::Full => "full",
        }
    }
}

/// The relay with the most watchers behind it (ties: lowest id), and those watchers.
pub fn failing_relay(f: &Formation) -> Option<(u32, Vec<u32>)> {
    let parent = |id: u32| match f.uavs.iter().find(|u| u.id == id)?.next_hop {
        Some(NextHop::Uav(p)) => Some(p),
        _ => None,
    };
    let behind = |relay: u32| -> Vec<u32> {
        f.active_uavs()
            .filter(|w| w.role == Role::Watch)
            .filter(|w| {
                let mut at = parent(w.id);
                for _ in 0..f.uavs.len() {
                    match at {
                        Some(p) if p == relay => return true,
                        Some(p) => at = parent(p),
                        None => return false,
                    }
                }
                false
            })
            .map(|w| w.id)
            .collect()
    };
    f.active_uavs()
        .filter(|u| u.role == Role::Relay)
        .map(|u| (u.id, behind(u.id)))
        .filter(|(_, w)| !w.is_empty())
        .max_by(|(a, wa), (b, wb)| wa.len().cmp(&wb.len()).then(b.cmp(a)))
}

/// A response's formation, the UAVs it changes and when it is in place.
#[derive(Clone, Debug)]
pub struct Recovery {
    pub formation: Formation,
    pub changed: Vec<u32>,
    /// The changed UAVs that fly or change what they watch: they stop their
    /// own stream when the push reaches them. (One that only changes its
    /// next hop keeps streaming on its old route until `applied_at_s`.)
    pub moving: Vec<u32>,
    pub applied_at_s: f64,
}

/// The survivors of `failed`, each starting where `f` has it.
pub fn survivors(f: &Formation, m: &Mission, failed: u32) -> Mission {
    let mut s = m.clone();
    s.uavs.retain(|u| u.id != failed);
    for u in &mut s.uavs {
        if let Some(p) = f.uavs.iter().find(|p| p.id == u.id) {
            (u.x, u.y) = (p.x, p.y);
        }
    }
    s
}

/// The formation after `response` (`Ok(None)` for [`Response::None`]);
/// an error when the response is impossible (no idle UAV for `local`).
pub fn recover(
    f: &Formation,
    m: &Mission,
    q: &QTable,
    failed: u32,
    response: Response,
    milp: &MilpOptions,
) -> Result<Option<Recovery>, String> {
    let s = survivors(f, m, failed);
    let after = match response {
        Response::None => return Ok(None),
        Response::Local => {
            repair::local_repair(f, &s, &[failed])
                .ok_or("no idle UAV can reach the failed relay's place")?
                .0
        }
        Response::Full => {
            plan_with(PlannerKind::Greedy, &s, q, milp).map_err(|e| format!("re-plan: {e}"))?
        }
    };
    after
        .validate(&s, q)
        .map_err(|e| format!("{}: invalid repaired formation: {e}", response.name()))?;
    let changed = repair::changed(f, &after);
    let moving: Vec<u32> = changed
        .iter()
        .copied()
        .filter(|id| {
            let (a, b) = (
                f.uavs.iter().find(|u| u.id == *id),
                after.uavs.iter().find(|u| u.id == *id),
            );
            match (a, b) {
                (Some(a), Some(b)) => {
                    a.pos().dist(b.pos()) > 1e-6
                        || (a.role, a.target, a.level) != (b.role, b.target, b.level)
                }
                _ => true,
            }
        })
        .collect();
    let flight = changed
        .iter()
        .filter_map(|id| {
            let a = f.uavs.iter().find(|u| u.id == *id)?;
            let b = after.uavs.iter().find(|u| u.id == *id)?;
            Some(a.pos().dist(b.pos()) / SPEED_M_S)
        })
        .fold(0.0, f64::max);
    // On the µs grid the scenario file's task times are written on, so a
    // task and the switch are never ordered differently here and in ns-3.
    let applied_at_s = ((FAIL_AT_S + DETECT_S + PUSH_S + flight) * 1e6).round() / 1e6;
    Ok(Some(Recovery {
        formation: after,
        changed,
        moving,
        applied_at_s,
    }))
}

/// The mission's tasks under a response (see the module doc, item 3).
pub fn spliced_tasks(before: &[SimTask], after: Option<(&Recovery, &[SimTask])>) -> Vec<SimTask> {
    let Some((rec, later)) = after else {
        return before.to_vec();
    };
    let leave = FAIL_AT_S + DETECT_S + PUSH_S;
    let mut out: Vec<SimTask> = before
        .iter()
        .filter(|t| {
            let stop = if rec.moving.contains(&t.src) {
                leave
            } else {
                rec.applied_at_s
            };
            t.created_s < stop
        })
        .cloned()
        .collect();
    out.extend(
        later
            .iter()
            .filter(|t| t.created_s >= rec.applied_at_s)
            .map(|t| SimTask {
                seq: t.seq + PHASE2_SEQ,
                ..t.clone()
            }),
    );
    out
}

/// The ns-3 input: the formation before, the failure, the response's moves and reroutes.
pub fn scenario(
    before: &Formation,
    rec: Option<&Recovery>,
    failed: u32,
    tasks: &[SimTask],
    net: &NetParams,
    r_com: f64,
    seed: u64,
) -> String {
    use std::fmt::Write as _;
    let mut s = scenario_text(before, tasks, net, r_com, seed);
    // Every UAV is a node in every response, silent while idle: the same
    // nodes draw the same random streams, so the three responses share one
    // realisation until the failure (an idle node added to one of them
    // alone changed how the start-up contention went, and with it scores
    // long before the failure).
    for u in before.uavs.iter().filter(|u| u.role == Role::Idle) {
        let _ = writeln!(s, "node {} {} {}", u.id, u.x, u.y);
    }
    let _ = writeln!(s, "fail {FAIL_AT_S} {failed}");
    let Some(rec) = rec else { return s };
    // A UAV that flies (a new place, or home to idle) goes silent when the
    // push reaches it (it neither relays nor streams in flight) and
    // reappears where the repair puts it. One re-levelled in place only
    // stops its own stream; it keeps relaying.
    let leave = FAIL_AT_S + DETECT_S + PUSH_S;
    let flies = |id: u32| {
        let b = before.uavs.iter().find(|u| u.id == id);
        let a = rec.formation.uavs.iter().find(|u| u.id == id);
        match (b, a) {
            (Some(b), _) if b.role == Role::Idle => false,
            (Some(b), Some(a)) => a.role == Role::Idle || b.pos().dist(a.pos()) > 1e-6,
            _ => false,
        }
    };
    for &id in &rec.moving {
        if flies(id) {
            let far = 1e7 + f64::from(id) * 1e3;
            let _ = writeln!(s, "move {leave} {id} {far} {far}");
        }
    }
    for id in &rec.changed {
        let (Some(b), Some(a)) = (
            before.uavs.iter().find(|u| u.id == *id),
            rec.formation.uavs.iter().find(|u| u.id == *id),
        ) else {
            continue;
        };
        if a.role == Role::Idle {
            continue;
        }
        if b.pos().dist(a.pos()) > 1e-6 || flies(*id) {
            let _ = writeln!(s, "move {} {} {} {}", rec.applied_at_s, a.id, a.x, a.y);
        }
        let nh = match a.next_hop {
            Some(NextHop::Uav(p)) => p,
            _ => 0,
        };
        let _ = writeln!(s, "reroute {} {} {nh}", rec.applied_at_s, a.id);
    }
    s
}

/// One run of sweep `g`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailureRun {
    pub seed: u64,
    pub response: Response,
    pub failed: Option<u32>,
    /// Watchers behind the failed relay, and their targets.
    pub orphans: Vec<u32>,
    pub orphan_targets: Vec<u32>,
    /// Why the run has no scores (no relay; no local repair possible).
    pub skipped: Option<String>,
    pub changed: Vec<u32>,
    pub applied_at_s: Option<f64>,
    pub all_pct: f64,
    pub before_pct: f64,
    pub after_pct: f64,
    pub orphaned_after_pct: f64,
    /// Failure → first on-time delivery of an orphaned target's task.
    pub recover_s: Option<f64>,
    pub tasks: usize,
    pub delivered: usize,
    pub sim_wall_ms: u64,
}

/// The sweep's settings.
#[derive(Clone, Debug)]
pub struct FailureOptions {
    pub tasks_per_target: usize,
    pub net: NetParams,
    pub link_bytes_per_s: f64,
    pub folds: usize,
    pub geometry: Geometry,
    pub milp: MilpOptions,
    pub ns3: std::path::PathBuf,
    pub out: std::path::PathBuf,
}

/// The seed's mission (sweep d's instance, scenarios round robin).
pub fn mission(seed: u64, q: &QTable, o: &FailureOptions) -> Mission {
    let all: Vec<String> = q
        .scenarios
        .keys()
        .filter(|s| *s != "all")
        .cloned()
        .collect();
    let mut m = Mission::random(seed, UAVS, TARGETS, &all);
    m.link = LinkModel::Constant {
        bytes_per_s: o.link_bytes_per_s,
    };
    if o.geometry == Geometry::Reachable {
        place_reachable(&mut m, seed);
    }
    m
}

/// Share of `targets`' nominal frames in `[from, to)` accomplished, %.
fn share(
    tasks: &[SimTask],
    sim: &SimResult,
    target_of: &dyn Fn(&SimTask) -> Option<u32>,
    targets: &[u32],
    (from, to): (f64, f64),
    nominal: usize,
) -> f64 {
    if nominal == 0 {
        return 0.0;
    }
    let ok = tasks
        .iter()
        .filter(|t| t.created_s >= from && t.created_s < to && t.correct)
        .filter(|t| target_of(t).is_some_and(|g| targets.contains(&g)))
        .filter(|t| {
            sim.delivered
                .get(&(t.src, t.seq))
                .is_some_and(|&at| at - t.created_s <= DELTA_S + 1e-9)
        })
        .count();
    100.0 * ok as f64 / nominal as f64
}

fn skipped(seed: u64, response: Response, why: String) -> FailureRun {
    FailureRun {
        seed,
        response,
        failed: None,
        orphans: Vec::new(),
        orphan_targets: Vec::new(),
        skipped: Some(why),
        changed: Vec::new(),
        applied_at_s: None,
        all_pct: 0.0,
        before_pct: 0.0,
        after_pct: 0.0,
        orphaned_after_pct: 0.0,
        recover_s: None,
        tasks: 0,
        delivered: 0,
        sim_wall_ms: 0,
    }
}

/// Everything that changes a run's result; its hash names the cache file.
#[derive(Serialize)]
struct Key<'a> {
    schema: u32,
    seed: u64,
    response: Response,
    tasks_per_target: usize,
    net: &'a NetParams,
    link_bytes_per_s: f64,
    folds: usize,
    geometry: Geometry,
    milp: String,
    constants: [f64; 6],
    instance: (usize, usize),
    qtable_sha256: String,
    ns3_sha256: String,
    code_sha256: String,
}

/// Plans, fails, responds and simulates one run (cached under `OUT/cache`).
pub fn run_one(
    seed: u64,
    response: Response,
    q: &QTable,
    o: &FailureOptions,
) -> Result<FailureRun, String> {
    let key = Key {
        schema: SCHEMA,
        seed,
        response,
        tasks_per_target: o.tasks_per_target,
        net: &o.net,
        link_bytes_per_s: o.link_bytes_per_s,
        folds: o.folds,
        geometry: o.geometry,
        milp: format!("{:?}", o.milp),
        constants: [
            FAIL_AT_S,
            DETECT_S,
            PUSH_S,
            SPEED_M_S,
            AFTER_FROM_S,
            DELTA_S,
        ],
        instance: (UAVS, TARGETS),
        qtable_sha256: sha256_hex(q.to_json().as_bytes()),
        ns3_sha256: ns3_sha256(&o.ns3),
        code_sha256: file_sha256(&std::env::current_exe().unwrap_or_default()),
    };
    let hash = sha256_hex(serde_json::to_string(&key).unwrap_or_default().as_bytes());
    let cache = o.out.join("cache").join(format!(
        "g-{}-s{seed}-{}.json",
        response.name(),
        &hash[..24]
    ));
    if let Ok(text) = std::fs::read_to_string(&cache) {
        if let Ok(r) = serde_json::from_str::<FailureRun>(&text) {
            return Ok(r);
        }
    }
    let r = compute(seed, response, q, o, &cache)?;
    if let Some(dir) = cache.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    let _ = std::fs::write(&cache, serde_json::to_string(&r).unwrap_or_default());
    Ok(r)
}

fn compute(
    seed: u64,
    response: Response,
    q: &QTable,
    o: &FailureOptions,
    cache: &Path,
) -> Result<FailureRun, String> {
    let m = mission(seed, q, o);
    let split = crate::evaluation::holdout::split(
        q,
        crate::evaluation::holdout::fold_for_seed(seed, o.folds),
        o.folds.max(1),
    )?;
    let f0 = plan_with(PlannerKind::Greedy, &m, &split.train, &o.milp)
        .map_err(|e| format!("greedy: {e}"))?;
    f0.validate(&m, &split.train)
        .map_err(|e| format!("greedy: invalid formation: {e}"))?;
    let Some((failed, orphans)) = failing_relay(&f0) else {
        return Ok(skipped(seed, response, "no relay in the formation".into()));
    };
    let rec = match recover(&f0, &m, &split.train, failed, response, &o.milp) {
        Ok(r) => r,
        Err(why) => return Ok(skipped(seed, response, why)),
    };
    let before = tasks_for(&f0, &m, q, o.tasks_per_target, seed, &split.test)?;
    let later = match &rec {
        Some(r) => tasks_for(&r.formation, &m, q, o.tasks_per_target, seed, &split.test)?,
        None => Vec::new(),
    };
    let tasks = spliced_tasks(&before, rec.as_ref().map(|r| (r, later.as_slice())));
    let input = cache.with_extension("ns3.txt");
    std::fs::create_dir_all(input.parent().unwrap_or(Path::new(".")))
        .map_err(|e| format!("{}: {e}", o.out.display()))?;
    let net = NetParams {
        drop_after_s: DELTA_S,
        ..o.net.clone()
    };
    std::fs::write(
        &input,
        scenario(&f0, rec.as_ref(), failed, &tasks, &net, m.r_com, seed),
    )
    .map_err(|e| format!("{}: {e}", input.display()))?;
    let sim = simulate(&o.ns3, &input)?;
    // Kept for a look with the scenario program when asked (docs/evaluation.md).
    if std::env::var_os("A2UAV_KEEP_NS3_INPUT").is_none() {
        let _ = std::fs::remove_file(&input);
    }

    // Which target a task shows: by its watcher in the formation that made it.
    let watches = |f: &Formation, src: u32| {
        f.uavs
            .iter()
            .find(|u| u.id == src && u.role == Role::Watch)
            .and_then(|u| u.target)
    };
    let target_of = |t: &SimTask| match (&rec, t.seq >= PHASE2_SEQ) {
        (Some(r), true) => watches(&r.formation, t.src),
        _ => watches(&f0, t.src),
    };
    let covered: Vec<u32> = f0
        .active_uavs()
        .filter(|u| u.role == Role::Watch)
        .filter_map(|u| u.target)
        .collect();
    let orphan_targets: Vec<u32> = orphans.iter().filter_map(|w| watches(&f0, *w)).collect();
    let start = before.iter().map(|t| t.created_s).fold(f64::MAX, f64::min);
    let frame = |k: usize| start + k as f64 / m.fps;
    let frames_in = |(from, to): (f64, f64)| {
        (0..o.tasks_per_target)
            .filter(|&k| frame(k) >= from && frame(k) < to)
            .count()
    };
    let end = f64::MAX;
    let win_all = (0.0, end);
    let win_before = (0.0, FAIL_AT_S);
    let win_after = (AFTER_FROM_S, end);
    let pct = |targets: &[u32], win| {
        share(
            &tasks,
            &sim,
            &target_of,
            targets,
            win,
            frames_in(win) * targets.len(),
        )
    };
    let recover_s = tasks
        .iter()
        .filter(|t| t.created_s >= FAIL_AT_S)
        .filter(|t| target_of(t).is_some_and(|g| orphan_targets.contains(&g)))
        .filter_map(|t| {
            sim.delivered
                .get(&(t.src, t.seq))
                .filter(|&&at| at - t.created_s <= DELTA_S + 1e-9)
        })
        .map(|at| at - FAIL_AT_S)
        .reduce(f64::min);
    Ok(FailureRun {
        seed,
        response,
        failed: Some(failed),
        orphans,
        skipped: None,
        changed: rec.as_ref().map(|r| r.changed.clone()).unwrap_or_default(),
        applied_at_s: rec.as_ref().map(|r| r.applied_at_s),
        all_pct: pct(&covered, win_all),
        before_pct: pct(&covered, win_before),
        after_pct: pct(&covered, win_after),
        orphaned_after_pct: pct(&orphan_targets, win_after),
        orphan_targets,
        recover_s,
        tasks: tasks.len(),
        delivered: sim.delivered.len(),
        sim_wall_ms: sim.wall_ms,
    })
}

/// Checks that the mission is long enough to score the after window.
pub fn check_tasks(tasks_per_target: usize, fps: f64) -> Result<(), String> {
    let need = ((AFTER_FROM_S + 3.0) * fps).ceil() as usize;
    if tasks_per_target < need {
        return Err(format!(
            "--tasks {tasks_per_target}: sweep g needs at least {need} tasks per target \
             ({} s of frames at {fps} fps: the failure at {FAIL_AT_S} s, the after window from {AFTER_FROM_S} s)",
            AFTER_FROM_S + 3.0
        ));
    }
    Ok(())
}

/// Mean ± 95 % CI of one response's metric over the scored seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub response: Response,
    pub seeds: usize,
    pub all_pct: (f64, f64),
    pub before_pct: (f64, f64),
    pub after_pct: (f64, f64),
    pub orphaned_after_pct: (f64, f64),
    pub recover_s: (f64, f64),
    /// Seeds whose orphaned targets never got an on-time task back.
    pub never_recovered: usize,
    pub applied_at_s: (f64, f64),
    pub moved_uavs: (f64, f64),
}

/// Per response, over the seeds that every response scored (so the
/// summaries and the paired differences rest on the same seeds).
pub fn summarize(runs: &[FailureRun]) -> (Vec<Summary>, Vec<u64>) {
    let seeds: Vec<u64> = {
        let mut s: Vec<u64> = runs.iter().map(|r| r.seed).collect();
        s.sort_unstable();
        s.dedup();
        s.into_iter()
            .filter(|&seed| {
                Response::ALL.iter().all(|&resp| {
                    runs.iter()
                        .any(|r| r.seed == seed && r.response == resp && r.skipped.is_none())
                })
            })
            .collect()
    };
    let out = Response::ALL
        .iter()
        .map(|&resp| {
            let rs: Vec<&FailureRun> = runs
                .iter()
                .filter(|r| r.response == resp && seeds.contains(&r.seed))
                .collect();
            let ci = |f: &dyn Fn(&FailureRun) -> f64| {
                mean_ci95(&rs.iter().map(|r| f(r)).collect::<Vec<_>>())
            };
            let rec: Vec<f64> = rs.iter().filter_map(|r| r.recover_s).collect();
            Summary {
                response: resp,
                seeds: rs.len(),
                all_pct: ci(&|r| r.all_pct),
                before_pct: ci(&|r| r.before_pct),
                after_pct: ci(&|r| r.after_pct),
                orphaned_after_pct: ci(&|r| r.orphaned_after_pct),
                recover_s: mean_ci95(&rec),
                never_recovered: rs.len() - rec.len(),
                applied_at_s: ci(&|r| r.applied_at_s.unwrap_or(f64::NAN)),
                moved_uavs: ci(&|r| r.changed.len() as f64),
            }
        })
        .collect();
    (out, seeds)
}

/// `a − b` of `metric`, paired over `seeds`: (mean, ci95, n).
pub fn paired(
    runs: &[FailureRun],
    seeds: &[u64],
    a: Response,
    b: Response,
    metric: fn(&FailureRun) -> f64,
) -> (f64, f64, usize) {
    let get = |seed: u64, resp: Response| {
        runs.iter()
            .find(|r| r.seed == seed && r.response == resp)
            .map(metric)
    };
    let d: Vec<f64> = seeds
        .iter()
        .filter_map(|&s| Some(get(s, a)? - get(s, b)?))
        .collect();
    let (m, h) = mean_ci95(&d);
    (m, h, d.len())
}

/// One line per run.
pub fn to_csv(runs: &[FailureRun]) -> String {
    let mut s = String::from(
        "seed,response,failed,orphans,skipped,changed,applied_at_s,all_pct,before_pct,after_pct,orphaned_after_pct,recover_s,tasks,delivered\n",
    );
    let ids = |v: &[u32]| v.iter().map(u32::to_string).collect::<Vec<_>>().join(" ");
    for r in runs {
        s += &format!(
            "{},{},{},{},\"{}\",{},{},{:.3},{:.3},{:.3},{:.3},{},{},{}\n",
            r.seed,
            r.response.name(),
            r.failed.map_or(String::new(), |f| f.to_string()),
            ids(&r.orphans),
            r.skipped.clone().unwrap_or_default(),
            ids(&r.changed),
            r.applied_at_s.map_or(String::new(), |t| format!("{t:.3}")),
            r.all_pct,
            r.before_pct,
            r.after_pct,
            r.orphaned_after_pct,
            r.recover_s.map_or(String::new(), |t| format!("{t:.3}")),
            r.tasks,
            r.delivered
        );
    }
    s
}

#[cfg(test)]
mod tests;
