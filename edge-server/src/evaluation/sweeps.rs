//! The paper's evaluation figures as sweeps of [`crate::evaluation::evaluate`] runs.
//!
//! | sweep | varies | fixed |
//! |---|---|---|
//! | `a` | scenario (every target the same one) | 20 UAVs, 4 targets, Δ = 0.1 s |
//! | `b` | Δ ∈ {0.06 … 0.1} s (one simulation per Δ: tasks drop at Δ) | Urban, 20 UAVs, 4 targets |
//! | `c` | UAVs ∈ {6, 12, 18, 24, 30} | 6 targets, Δ = 0.1 s |
//! | `d` | channel error ψ ∈ {0, 0.05, 0.1, 0.15} | 20 UAVs, 4 targets, Δ = 0.1 s |
//! | `e` | targets ∈ {10 … 50} | 50 UAVs, Δ = 0.1 s |
//! | `f` | instance size (UAVs = targets ∈ {5 … 50}) | planner compute time only |
//! | `point` | nothing: one instance from the command line | |
//!
//! Runs go in parallel on every core (each ns-3 process is
//! single-threaded); each run's result is cached as JSON under
//! `OUT/cache/`, named by a hash of every input that can change it (see
//! `CacheInputs`), so an interrupted sweep resumes, and a changed Q table,
//! option, ns-3 program or build never serves stale numbers (figures are
//! redrawn from the CSV with `evaluate --replot`, [`from_csv`]).
//! Opt runs only on instances with at most `opt_max_uavs` UAVs, under its
//! time limit.

use std::path::{Path, PathBuf};
use std::time::Instant;

use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::QTable;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::evaluation::evaluate::{
    NetParams, accomplished, mean_ci95, scenario_text, simulate, tasks_for,
};
use crate::planner::{PlannerKind, milp::MilpOptions, plan_with};

/// The deadlines sweep `b` scores; every other sweep scores the last.
pub const DELTAS: [f64; 5] = [0.06, 0.07, 0.08, 0.09, 0.1];

/// Indices into [`DELTAS`] that a sweep scores.
fn scored_deltas(sweep: &str) -> Vec<usize> {
    if sweep == "b" {
        (0..DELTAS.len()).collect()
    } else {
        vec![DELTAS.len() - 1]
    }
}

#[derive(Clone, Debug)]
pub struct SweepOptions {
    pub seeds: u64,
    pub tasks_per_target: usize,
    pub planners: Vec<PlannerKind>,
    pub opt_max_uavs: usize,
    pub milp: MilpOptions,
    pub net: NetParams,
    pub ns3: PathBuf,
    pub out: PathBuf,
    /// For `point`: (uavs, targets, scenario or empty for round robin).
    pub point: (usize, usize, String),
    /// For `point`: side of the square area, m (the paper: 500); the
    /// instance is the paper's, scaled.
    pub point_area_m: f64,
    /// The link rate the planners assume, bytes/s (calibrated to what the
    /// simulated 802.11n chains carry; see docs/evaluation.md).
    pub link_bytes_per_s: f64,
    /// Cross-fitting folds ([`crate::evaluation::holdout`]): seed s plans with the Q
    /// table of the images outside fold s mod K and is scored on fold
    /// s mod K. 1 = plan and score on the same images (overlap).
    pub folds: usize,
    /// Where targets are placed ([`Geometry`]).
    pub geometry: Geometry,
}

/// Where a sweep's targets are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Geometry {
    /// The paper's: uniform over the 500 × 500 m area, so with 16 m radios
    /// most targets of a small fleet are out of reach.
    Paper,
    /// Within reach: each target uniform over the half-disc around σ of
    /// radius r_com × ⌊UAVs / targets⌋ (at least r_com). A target at
    /// distance d needs ⌈d / r_com⌉ UAVs (a watcher and the relays between
    /// it and σ), so every target is reachable on the whole number of UAVs
    /// that is its share of the fleet, and the paper's absolute levels
    /// (where every target is watched) can be compared.
    Reachable,
}

impl Geometry {
    /// The name `--geometry` takes, written in CSVs and figure titles.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Reachable => "reachable",
        }
    }

    /// The geometry a CSV names (`None` for any other text).
    pub fn from_name(s: &str) -> Option<Self> {
        use clap::ValueEnum;
        Self::value_variants()
            .iter()
            .copied()
            .find(|g| g.name() == s)
    }
}

/// Moves `m`'s targets into reach ([`Geometry::Reachable`]), seeded.
pub fn place_reachable(m: &mut Mission, seed: u64) {
    use rand::{Rng, SeedableRng};
    // Whole UAVs: with 20 UAVs for 6 targets a target gets 3, which reach
    // 3 r_com, not 3.33 r_com.
    let share = (m.uavs.len() / m.targets.len().max(1)).max(1);
    let radius = m.r_com * share as f64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_0000_0000_0001);
    let (w, h) = (m.area[0], m.area[1]);
    for t in &mut m.targets {
        // Uniform over the disc (√u radius), upper half, clipped to the area.
        let r = radius * rng.random_range(0.0f64..1.0).sqrt();
        let a = rng.random_range(0.0..std::f64::consts::PI);
        t.x = (m.edge.x + r * a.cos()).clamp(0.0, w);
        t.y = (m.edge.y + r * a.sin()).clamp(0.0, h);
    }
}

/// One instance of a sweep (before seeds and planners).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    pub sweep: String,
    /// The x value plotted (scenario index for `a`).
    pub x: f64,
    pub label: String,
    pub uavs: usize,
    pub targets: usize,
    /// Targets' scenarios, round robin.
    pub scenarios: Vec<String>,
    pub psi: f64,
}

/// One run's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub instance: Instance,
    pub seed: u64,
    pub planner: String,
    /// The deadlines this run was simulated and scored at (empty for sweep
    /// `f`): one simulation per Δ, since a UAV drops a task still unsent at Δ.
    pub deltas_s: Vec<f64>,
    /// Accomplished % at each of `deltas_s`, of every task the instance's
    /// targets generate (covered or not): the coverage-aware metric.
    pub accomplished_pct: Vec<f64>,
    /// Accomplished % at each of `deltas_s`, of the tasks generated by the
    /// targets the formation covers: the paper's metric.
    #[serde(default)]
    pub covered_pct: Vec<f64>,
    /// The paper's upper bound for this run: % of its tasks the model gets
    /// right uncompressed (the best level) with no latency.
    #[serde(default)]
    pub upper_bound_pct: f64,
    pub plan_ms: f64,
    pub covered: usize,
    pub tasks: usize,
    /// Tasks that reached σ in the simulation of the last of `deltas_s`
    /// (the largest Δ scored).
    pub delivered: usize,
    /// ns-3 wall time, summed over the simulations of `deltas_s`.
    pub sim_wall_ms: u64,
    /// Where the targets were placed; `None` in results written before
    /// the field.
    #[serde(default)]
    pub geometry: Option<Geometry>,
}

impl RunResult {
    /// The paper's metric (accomplished % of the covered targets' tasks) at
    /// deadline `delta`; `None` when the run was not scored at it or covered
    /// nothing (no task was generated to score).
    pub fn covered_pct_at(&self, delta: f64) -> Option<f64> {
        if self.tasks == 0 {
            return None;
        }
        let j = self
            .deltas_s
            .iter()
            .position(|d| (d - delta).abs() < 1e-12)?;
        self.covered_pct.get(j).copied()
    }

    /// Accomplished % at deadline `delta`, if this run was scored at it.
    pub fn pct_at(&self, delta: f64) -> Option<f64> {
        let j = self
            .deltas_s
            .iter()
            .position(|d| (d - delta).abs() < 1e-12)?;
        self.accomplished_pct.get(j).copied()
    }
}

/// The instances of a sweep.
pub fn instances(sweep: &str, all: &[String], o: &SweepOptions) -> Result<Vec<Instance>, String> {
    let inst = |x: f64, label: String, uavs, targets, scenarios: Vec<String>, psi| Instance {
        sweep: sweep.to_string(),
        x,
        label,
        uavs,
        targets,
        scenarios,
        psi,
    };
    Ok(match sweep {
        "a" => all
            .iter()
            .enumerate()
            .map(|(i, s)| inst(i as f64, s.clone(), 20, 4, vec![s.clone()], o.net.psi))
            .collect(),
        "b" => {
            let urban = deadline_scenario(all)?;
            vec![inst(0.0, urban.clone(), 20, 4, vec![urban], o.net.psi)]
        }
        "c" => [6, 12, 18, 24, 30]
            .iter()
            .map(|&u| inst(u as f64, format!("{u} UAVs"), u, 6, all.to_vec(), o.net.psi))
            .collect(),
        "d" => [0.0, 0.05, 0.1, 0.15]
            .iter()
            .map(|&p| inst(p, format!("ψ = {p}"), 20, 4, all.to_vec(), p))
            .collect(),
        "e" => [10, 20, 30, 40, 50]
            .iter()
            .map(|&t| {
                inst(
                    t as f64,
                    format!("{t} targets"),
                    50,
                    t,
                    all.to_vec(),
                    o.net.psi,
                )
            })
            .collect(),
        "f" => [5, 10, 20, 30, 40, 50]
            .iter()
            .map(|&n| inst(n as f64, format!("{n}×{n}"), n, n, all.to_vec(), o.net.psi))
            .collect(),
        "point" => {
            let (u, t, s) = &o.point;
            let sc = if s.is_empty() {
                all.to_vec()
            } else {
                vec![s.clone()]
            };
            vec![inst(
                0.0,
                format!("{u} UAVs × {t} targets"),
                *u,
                *t,
                sc,
                o.net.psi,
            )]
        }
        _ => return Err(format!("unknown sweep {sweep:?} (a, b, c, d, e, f, point)")),
    })
}

/// Sweep b's scenario: the paper's Urban, or its widened pool
/// (`config/scenarios-widened.toml`) in a Q table made from that file.
fn deadline_scenario(all: &[String]) -> Result<String, String> {
    ["urban", "urban-wide"]
        .iter()
        .find(|u| all.iter().any(|s| s == *u))
        .map(|u| (*u).to_string())
        .ok_or_else(|| {
            format!(
                "sweep b runs the Urban scenario: the Q table holds neither \"urban\" nor \"urban-wide\" (it holds {})",
                all.join(", ")
            )
        })
}

/// Bumped whenever the meaning of a cached [`RunResult`] changes in a way
/// the other key inputs do not capture, or its fields change (6: it
/// records its geometry; also refuses job files written before the drop
/// rule's parameters joined `NetParams`).
pub(crate) const RUN_SCHEMA: u32 = 6;

pub(crate) fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// SHA-256 of a file's contents, computed once per path and process.
pub(crate) fn file_sha256(path: &Path) -> String {
    static SEEN: std::sync::Mutex<Vec<(PathBuf, String)>> = std::sync::Mutex::new(Vec::new());
    let mut seen = SEEN
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((_, h)) = seen.iter().find(|(p, _)| p == path) {
        return h.clone();
    }
    // An unreadable file still gets a stable, distinct key.
    let h = std::fs::read(path).map_or_else(
        |e| format!("unreadable:{}:{e}", path.display()),
        |b| sha256_hex(&b),
    );
    seen.push((path.to_path_buf(), h.clone()));
    h
}

/// The scenario program and the ns-3 libraries it runs on (the PyPI wheel's
/// `ns3/lib64` beside it, as `deploy/setup.sh` lays them out): a new wheel
/// is a new simulator.
pub(crate) fn ns3_sha256(program: &Path) -> String {
    let mut parts = vec![file_sha256(program)];
    let lib = program
        .parent()
        .map(|d| d.join("ns3").join("lib64"))
        .unwrap_or_default();
    let mut libs: Vec<PathBuf> = std::fs::read_dir(&lib)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    libs.sort();
    parts.extend(libs.iter().map(|p| file_sha256(p)));
    sha256_hex(parts.join(",").as_bytes())
}

/// Everything that can change one run's result. Its hash names the cache
/// file, so a result is served again only for the very same inputs: the
/// instance, seed and planner, the options (tasks, area, link rate, network
/// parameters including the drop rule, the MILP's limits, levels and
/// weights), the Q table (its whole content, so also the model and images it
/// was measured with), the ns-3 scenario program and the libraries it links, and this
/// program itself (the running executable: any rebuild recomputes).
#[derive(Serialize)]
struct CacheInputs<'a> {
    schema: u32,
    instance: &'a Instance,
    seed: u64,
    planner: &'a str,
    tasks_per_target: usize,
    area_m: f64,
    link_bytes_per_s: f64,
    net: &'a NetParams,
    milp: String,
    deltas: &'a [f64],
    folds: usize,
    geometry: Geometry,
    qtable_sha256: String,
    ns3_sha256: String,
    code_sha256: String,
}

fn cache_path(o: &SweepOptions, i: &Instance, seed: u64, planner: &str, q: &QTable) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    let inputs = CacheInputs {
        schema: RUN_SCHEMA,
        instance: i,
        seed,
        planner,
        tasks_per_target: o.tasks_per_target,
        area_m: if i.sweep == "point" {
            o.point_area_m
        } else {
            500.0
        },
        link_bytes_per_s: o.link_bytes_per_s,
        net: &o.net,
        // Only Opt reads the solver settings.
        milp: if planner == PlannerKind::Opt.name() {
            format!("{:?}", o.milp)
        } else {
            String::new()
        },
        deltas: &DELTAS,
        folds: o.folds,
        geometry: o.geometry,
        qtable_sha256: sha256_hex(q.to_json().as_bytes()),
        ns3_sha256: ns3_sha256(&o.ns3),
        code_sha256: file_sha256(&exe),
    };
    let key = sha256_hex(
        serde_json::to_string(&inputs)
            .unwrap_or_default()
            .as_bytes(),
    );
    o.out
        .join("cache")
        .join(format!("{}-{planner}-s{seed}-{}.json", i.sweep, &key[..24]))
}

/// Plans and (except for sweep `f`) simulates one run.
pub fn run_one(
    i: &Instance,
    seed: u64,
    kind: PlannerKind,
    q: &QTable,
    o: &SweepOptions,
) -> Result<RunResult, String> {
    let cache = cache_path(o, i, seed, kind.name(), q);
    if let Ok(text) = std::fs::read_to_string(&cache) {
        if let Ok(r) = serde_json::from_str::<RunResult>(&text) {
            return Ok(r);
        }
    }
    let mut m = Mission::random(seed, i.uavs, i.targets, &i.scenarios);
    if i.sweep == "point" && (o.point_area_m - m.area[0]).abs() > 1e-9 {
        let k = o.point_area_m / m.area[0];
        m.area = [o.point_area_m, o.point_area_m];
        m.edge = a2uav_common::planning::geometry::Point::new(m.edge.x * k, m.edge.y * k);
        for t in &mut m.targets {
            (t.x, t.y) = (t.x * k, t.y * k);
        }
        for u in &mut m.uavs {
            (u.x, u.y) = (u.x * k, u.y * k);
        }
    }
    m.link = a2uav_common::planning::mission::LinkModel::Constant {
        bytes_per_s: o.link_bytes_per_s,
    };
    if o.geometry == Geometry::Reachable {
        place_reachable(&mut m, seed);
    }
    // The planner learns from the train fold; tasks come from the test fold.
    let split = crate::evaluation::holdout::split(
        q,
        crate::evaluation::holdout::fold_for_seed(seed, o.folds),
        o.folds.max(1),
    )?;
    let started = Instant::now();
    let f =
        plan_with(kind, &m, &split.train, &o.milp).map_err(|e| format!("{}: {e}", kind.name()))?;
    let plan_ms = started.elapsed().as_secs_f64() * 1e3;
    f.validate(&m, &split.train)
        .map_err(|e| format!("{}: invalid formation, not simulated: {e}", kind.name()))?;
    let covered = f.predictions.iter().filter(|p| p.covered).count();
    let total = o.tasks_per_target * i.targets;
    let (deltas_s, pct, covered_pct, upper, delivered, wall, tasks) = if i.sweep == "f" {
        // Timing only; no scores (and nothing that JSON cannot hold).
        (Vec::new(), Vec::new(), Vec::new(), 0.0, 0, 0, 0)
    } else {
        let tasks = tasks_for(&f, &m, q, o.tasks_per_target, seed, &split.test)?;
        let input = cache.with_extension("ns3.txt");
        std::fs::create_dir_all(input.parent().unwrap_or(Path::new(".")))
            .map_err(|e| format!("{}: {e}", o.out.display()))?;
        let (mut deltas_s, mut pct, mut covered_pct, mut delivered, mut wall) =
            (Vec::new(), Vec::new(), Vec::new(), 0, 0);
        // The agents' rule: a task still unsent when its deadline passes is
        // dropped at the UAV, which frees the link for younger ones, so each
        // Δ is its own simulation.
        for d in scored_deltas(&i.sweep) {
            let delta = DELTAS[d];
            let net = NetParams {
                psi: i.psi,
                drop_after_s: delta,
                ..o.net.clone()
            };
            std::fs::write(&input, scenario_text(&f, &tasks, &net, m.r_com, seed))
                .map_err(|e| format!("{}: {e}", input.display()))?;
            let sim = simulate(&o.ns3, &input)?;
            deltas_s.push(delta);
            pct.extend(accomplished(&tasks, &sim, &[delta], total));
            covered_pct.extend(accomplished(&tasks, &sim, &[delta], tasks.len()));
            delivered = sim.delivered.len();
            wall += sim.wall_ms;
        }
        let _ = std::fs::remove_file(&input);
        let upper = if tasks.is_empty() {
            0.0
        } else {
            100.0 * tasks.iter().filter(|t| t.correct_best).count() as f64 / tasks.len() as f64
        };
        (
            deltas_s,
            pct,
            covered_pct,
            upper,
            delivered,
            wall,
            tasks.len(),
        )
    };
    let r = RunResult {
        instance: i.clone(),
        seed,
        planner: kind.name().to_string(),
        deltas_s,
        accomplished_pct: pct,
        covered_pct,
        upper_bound_pct: upper,
        plan_ms,
        covered,
        tasks,
        delivered,
        sim_wall_ms: wall,
        geometry: Some(o.geometry),
    };
    if let Some(dir) = cache.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    let _ = std::fs::write(&cache, serde_json::to_string(&r).unwrap_or_default());
    Ok(r)
}

/// A sweep's runs: every instance × seed × planner (Opt only up to
/// `opt_max_uavs` UAVs).
pub fn runs(
    sweep: &str,
    q: &QTable,
    o: &SweepOptions,
) -> Result<Vec<(Instance, u64, PlannerKind)>, String> {
    let all: Vec<String> = q
        .scenarios
        .keys()
        .filter(|s| *s != "all")
        .cloned()
        .collect();
    let mut jobs = Vec::new();
    for i in instances(sweep, &all, o)? {
        for seed in 1..=o.seeds {
            for &k in &o.planners {
                if k == PlannerKind::Opt && i.uavs > o.opt_max_uavs {
                    continue;
                }
                jobs.push((i.clone(), seed, k));
            }
        }
    }
    Ok(jobs)
}

/// Every run of a sweep, in parallel, with `progress(done, total)`.
pub fn run_sweep(
    sweep: &str,
    q: &QTable,
    o: &SweepOptions,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(Vec<RunResult>, Vec<String>), String> {
    let jobs = runs(sweep, q, o)?;
    let total = jobs.len() as u64;
    let done = std::sync::atomic::AtomicU64::new(0);
    let results: Vec<Result<RunResult, String>> = jobs
        .par_iter()
        .map(|(i, seed, k)| {
            let r = run_one(i, *seed, *k, q, o);
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                total,
            );
            r
        })
        .collect();
    let mut ok = Vec::new();
    let mut errors = Vec::new();
    for r in results {
        match r {
            Ok(r) => ok.push(r),
            Err(e) => errors.push(e),
        }
    }
    Ok((ok, errors))
}

/// One aggregated row: a planner at an x (and Δ) over seeds.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub sweep: String,
    pub x: f64,
    pub label: String,
    pub planner: String,
    pub delta_s: f64,
    pub psi: f64,
    pub uavs: usize,
    pub targets: usize,
    pub seeds: usize,
    pub accomplished_pct: f64,
    pub ci95: f64,
    /// The paper's metric (of tasks of covered targets), seeds that covered
    /// nothing left out, with its 95% interval and the seeds it rests on.
    pub covered_pct: f64,
    pub covered_ci95: f64,
    pub covered_seeds: usize,
    /// Mean over those seeds of the paper's upper bound.
    pub upper_bound_pct: f64,
    pub plan_ms: f64,
    /// Where the targets were placed (`None`: a CSV written before the
    /// `geometry` column, or runs that did not all say the same).
    pub geometry: Option<Geometry>,
}

/// Rows for the sweep's figure: Δ = 0.1 s except sweep `b`, which has a
/// row per Δ (x = Δ).
pub fn aggregate(results: &[RunResult]) -> Vec<Row> {
    use std::collections::BTreeMap;
    let mut groups: BTreeMap<(String, String, i64), Vec<&RunResult>> = BTreeMap::new();
    for r in results {
        let key = (
            r.instance.sweep.clone(),
            r.planner.clone(),
            (r.instance.x * 1e6) as i64,
        );
        groups.entry(key).or_default().push(r);
    }
    let mut rows = Vec::new();
    for ((sweep, planner, _), rs) in groups {
        let i = &rs[0].instance;
        let geometry = rs[0]
            .geometry
            .filter(|g| rs.iter().all(|r| r.geometry == Some(*g)));
        let plan: Vec<f64> = rs.iter().map(|r| r.plan_ms).collect();
        for d in scored_deltas(&sweep) {
            let v: Vec<f64> = rs
                .iter()
                .map(|r| r.pct_at(DELTAS[d]).unwrap_or(f64::NAN))
                .collect();
            let (m, h) = mean_ci95(&v);
            // The paper's metric has no value for a seed that covered
            // nothing (no task was generated for it).
            let cov: Vec<(f64, f64)> = rs
                .iter()
                .filter_map(|r| Some((r.covered_pct_at(DELTAS[d])?, r.upper_bound_pct)))
                .collect();
            let (cm, ch) = mean_ci95(&cov.iter().map(|c| c.0).collect::<Vec<_>>());
            let (ub, _) = mean_ci95(&cov.iter().map(|c| c.1).collect::<Vec<_>>());
            rows.push(Row {
                sweep: sweep.clone(),
                x: if sweep == "b" { DELTAS[d] } else { i.x },
                label: if sweep == "b" {
                    format!("Δ = {} s", DELTAS[d])
                } else {
                    i.label.clone()
                },
                planner: planner.clone(),
                delta_s: DELTAS[d],
                psi: i.psi,
                uavs: i.uavs,
                targets: i.targets,
                seeds: rs.len(),
                accomplished_pct: m,
                ci95: h,
                covered_pct: cm,
                covered_ci95: ch,
                covered_seeds: cov.len(),
                upper_bound_pct: ub,
                plan_ms: mean_ci95(&plan).0,
                geometry,
            });
        }
    }
    rows.sort_by(|a, b| {
        (a.planner.as_str(), a.x)
            .partial_cmp(&(b.planner.as_str(), b.x))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    rows
}

pub fn to_csv(rows: &[Row]) -> String {
    let mut s = String::from(
        "sweep,x,label,planner,delta_s,psi,uavs,targets,seeds,accomplished_pct,ci95,plan_ms,covered_pct,covered_ci95,covered_seeds,upper_bound_pct,geometry\n",
    );
    for r in rows {
        s += &format!(
            "{},{},\"{}\",{},{},{},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{},{:.3},{}\n",
            r.sweep,
            r.x,
            r.label,
            r.planner,
            r.delta_s,
            r.psi,
            r.uavs,
            r.targets,
            r.seeds,
            r.accomplished_pct,
            r.ci95,
            r.plan_ms,
            r.covered_pct,
            r.covered_ci95,
            r.covered_seeds,
            r.upper_bound_pct,
            r.geometry.map_or("", Geometry::name)
        );
    }
    s
}

/// Rows back from [`to_csv`]'s text (`evaluate --replot`); an error names
/// the line and the field. CSVs written before the `geometry` column (16
/// fields) are read with no geometry.
pub fn from_csv(text: &str) -> Result<Vec<Row>, String> {
    const HEAD: &str = "sweep,x,label,planner,delta_s,psi,uavs,targets,seeds,accomplished_pct,ci95,plan_ms,covered_pct,covered_ci95,covered_seeds,upper_bound_pct";
    let mut lines = text.lines();
    let with_geometry = match lines.next().map(str::trim) {
        Some(h) if h == HEAD => false,
        Some(h) if h.strip_prefix(HEAD) == Some(",geometry") => true,
        _ => return Err(format!("line 1: expected the header {HEAD:?},geometry")),
    };
    // The label's quotes split a line into 2 fields before it and the rest.
    let tail_len = if with_geometry { 14 } else { 13 };
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let n = i + 2;
        // The label is the one quoted field; labels hold no quotes.
        let (head, rest) = line
            .split_once(",\"")
            .ok_or_else(|| format!("line {n}: expected a quoted label"))?;
        let (label, tail) = rest
            .split_once("\",")
            .ok_or_else(|| format!("line {n}: the label's quote is not closed"))?;
        let head: Vec<&str> = head.split(',').collect();
        let tail: Vec<&str> = tail.split(',').collect();
        if head.len() != 2 || tail.len() != tail_len {
            return Err(format!("line {n}: expected {} fields", tail_len + 3));
        }
        let f = |name: &str, v: &str| -> Result<f64, String> {
            v.parse::<f64>()
                .map_err(|_| format!("line {n}: field `{name}`: expected a number, got {v:?}"))
        };
        let u = |name: &str, v: &str| -> Result<usize, String> {
            v.parse::<usize>()
                .map_err(|_| format!("line {n}: field `{name}`: expected a count, got {v:?}"))
        };
        rows.push(Row {
            sweep: head[0].to_string(),
            x: f("x", head[1])?,
            label: label.to_string(),
            planner: tail[0].to_string(),
            delta_s: f("delta_s", tail[1])?,
            psi: f("psi", tail[2])?,
            uavs: u("uavs", tail[3])?,
            targets: u("targets", tail[4])?,
            seeds: u("seeds", tail[5])?,
            accomplished_pct: f("accomplished_pct", tail[6])?,
            ci95: f("ci95", tail[7])?,
            plan_ms: f("plan_ms", tail[8])?,
            covered_pct: f("covered_pct", tail[9])?,
            covered_ci95: f("covered_ci95", tail[10])?,
            covered_seeds: u("covered_seeds", tail[11])?,
            upper_bound_pct: f("upper_bound_pct", tail[12])?,
            geometry: match tail.get(13) {
                None | Some(&"") => None,
                Some(g) => Some(Geometry::from_name(g).ok_or_else(|| {
                    format!("line {n}: field `geometry`: expected paper or reachable, got {g:?}")
                })?),
            },
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--replot` reads back what the sweep wrote, to the CSV's precision,
    /// and names the line and field of a bad value.
    #[test]
    fn rows_survive_the_csv_and_bad_lines_are_named() {
        let row = Row {
            sweep: "a".into(),
            x: 2.0,
            label: "search-and-rescue-wide".into(),
            planner: "greedy".into(),
            delta_s: 0.1,
            psi: 0.05,
            uavs: 20,
            targets: 4,
            seeds: 12,
            accomplished_pct: 35.4321,
            ci95: 16.0,
            covered_pct: 76.0,
            covered_ci95: 9.9,
            covered_seeds: 11,
            upper_bound_pct: 96.7,
            plan_ms: 0.25,
            geometry: Some(Geometry::Reachable),
        };
        let text = to_csv(std::slice::from_ref(&row));
        let back = from_csv(&text).unwrap();
        assert_eq!(back.len(), 1);
        let b = &back[0];
        assert_eq!(
            (b.sweep.as_str(), b.label.as_str(), b.planner.as_str()),
            ("a", "search-and-rescue-wide", "greedy")
        );
        assert_eq!((b.x, b.delta_s, b.psi), (2.0, 0.1, 0.05));
        assert_eq!(
            (b.uavs, b.targets, b.seeds, b.covered_seeds),
            (20, 4, 12, 11)
        );
        assert_eq!(
            (b.accomplished_pct, b.covered_pct, b.upper_bound_pct),
            (35.432, 76.0, 96.7)
        );
        assert_eq!(b.geometry, Some(Geometry::Reachable));
        // A CSV written before the geometry column reads without one.
        let old = text
            .replace(",geometry\n", "\n")
            .replace(",reachable\n", "\n");
        assert_eq!(from_csv(&old).unwrap()[0].geometry, None);
        assert_eq!(
            from_csv(&text.replace(",reachable\n", ",nearby\n")).unwrap_err(),
            "line 2: field `geometry`: expected paper or reachable, got \"nearby\""
        );
        let bad = text.replace(",20,4,12,", ",20,four,12,");
        assert_eq!(
            from_csv(&bad).unwrap_err(),
            "line 2: field `targets`: expected a count, got \"four\""
        );
        assert!(
            from_csv("planner,x\n")
                .unwrap_err()
                .starts_with("line 1: expected the header")
        );
        let short = text.replace(",11,96.700", "");
        assert_eq!(from_csv(&short).unwrap_err(), "line 2: expected 17 fields");
    }

    fn opts() -> SweepOptions {
        SweepOptions {
            seeds: 1,
            tasks_per_target: 10,
            planners: vec![PlannerKind::Greedy],
            opt_max_uavs: 12,
            milp: MilpOptions::default(),
            net: NetParams::default(),
            ns3: PathBuf::from("/nonexistent"),
            out: std::env::temp_dir().join("a2uav-sweep-test"),
            point: (5, 2, String::new()),
            point_area_m: 500.0,
            link_bytes_per_s: 1e6,
            folds: 2,
            geometry: Geometry::Paper,
        }
    }

    #[test]
    fn reachable_targets_lie_within_their_share_of_the_fleet() {
        let scen = vec!["maritime".to_string()];
        for seed in 1..20 {
            let mut m = Mission::random(seed, 20, 4, &scen);
            let far = m.targets.iter().any(|t| {
                m.edge
                    .dist(a2uav_common::planning::geometry::Point::new(t.x, t.y))
                    > 80.0
            });
            place_reachable(&mut m, seed);
            for t in &m.targets {
                let d = m
                    .edge
                    .dist(a2uav_common::planning::geometry::Point::new(t.x, t.y));
                assert!(d <= 16.0 * 5.0 + 1e-9, "seed {seed}: {d} m");
                assert!(t.y >= m.edge.y && (0.0..=500.0).contains(&t.x));
            }
            // The paper's geometry almost always has a target farther out.
            if seed == 1 {
                assert!(far, "seed 1 of the paper geometry has a far target");
            }
            // 20 UAVs for 6 targets: 3 whole UAVs each, so within 3 r_com
            // (not 3.33 r_com, which a 3-UAV chain cannot span).
            let mut m = Mission::random(seed, 20, 6, &scen);
            place_reachable(&mut m, seed);
            let farthest = m
                .targets
                .iter()
                .map(|t| {
                    m.edge
                        .dist(a2uav_common::planning::geometry::Point::new(t.x, t.y))
                })
                .fold(0.0, f64::max);
            assert!(farthest <= 16.0 * 3.0 + 1e-9, "seed {seed}: {farthest} m");
        }
    }

    #[test]
    fn sweep_b_takes_urban_or_its_widened_pool_and_says_when_neither_is_there() {
        let o = opts();
        let paper: Vec<String> = ["maritime", "urban"].map(String::from).to_vec();
        assert_eq!(instances("b", &paper, &o).unwrap()[0].scenarios, ["urban"]);
        let wide: Vec<String> = ["maritime-wide", "urban-wide"].map(String::from).to_vec();
        let b = &instances("b", &wide, &o).unwrap()[0];
        assert_eq!(
            (b.label.as_str(), b.scenarios.as_slice()),
            ("urban-wide", &["urban-wide".to_string()][..])
        );
        let err = instances("b", &["pets".to_string()], &o).unwrap_err();
        assert_eq!(
            err,
            "sweep b runs the Urban scenario: the Q table holds neither \"urban\" nor \"urban-wide\" (it holds pets)"
        );
        // The other sweeps do not need Urban.
        assert!(instances("d", &["pets".to_string()], &o).is_ok());
    }

    #[test]
    fn the_cache_key_changes_with_every_input_that_changes_a_result() {
        let all: Vec<String> = ["maritime", "urban"].map(String::from).to_vec();
        let o = opts();
        let i = &instances("d", &all, &o).unwrap()[0];
        let q = QTable::synthetic(&[("maritime", 0.2), ("urban", 0.5)]);
        let base = cache_path(&o, i, 1, "greedy", &q);
        assert_eq!(base, cache_path(&o, i, 1, "greedy", &q), "not stable");
        let mut keys = vec![base.clone()];
        keys.push(cache_path(&o, i, 2, "greedy", &q));
        keys.push(cache_path(&o, i, 1, "stba-h", &q));
        keys.push(cache_path(
            &o,
            &instances("d", &all, &o).unwrap()[1],
            1,
            "greedy",
            &q,
        ));
        let mut q2 = q.clone();
        if let Some(p) = q2.scenarios.get_mut("urban") {
            p.levels[40].accuracy -= 0.01;
        }
        keys.push(cache_path(&o, i, 1, "greedy", &q2));
        let mut q3 = q.clone();
        q3.model = "efficientnet-lite1".into();
        keys.push(cache_path(&o, i, 1, "greedy", &q3));
        let tweak_for = |planner: &str, f: &dyn Fn(&mut SweepOptions)| {
            let mut o2 = opts();
            f(&mut o2);
            cache_path(&o2, i, 1, planner, &q)
        };
        let tweak = |f: &dyn Fn(&mut SweepOptions)| tweak_for("greedy", f);
        keys.push(tweak(&|o| o.net.tcp = "end-to-end".into()));
        keys.push(tweak(&|o| o.net.rts_cts = false));
        // The solver's settings key Opt's runs (and only Opt's).
        let opt = tweak_for("opt", &|_| {});
        keys.push(opt.clone());
        keys.push(tweak_for("opt", &|o| {
            o.milp.time_limit = std::time::Duration::from_secs(5)
        }));
        keys.push(tweak_for("opt", &|o| o.milp.beta = 0.5));
        assert_eq!(tweak(&|o| o.milp.beta = 0.5), base);
        keys.push(tweak(&|o| o.tasks_per_target = 11));
        keys.push(tweak(&|o| o.link_bytes_per_s = 2e6));
        keys.push(tweak(&|o| o.folds = 1));
        keys.push(tweak(&|o| o.geometry = Geometry::Reachable));
        // Another scenario program (here: a file that exists vs one that does not).
        keys.push(tweak(&|o| o.ns3 = std::env::current_exe().unwrap()));
        let distinct: std::collections::BTreeSet<_> = keys.iter().collect();
        assert_eq!(distinct.len(), keys.len(), "{keys:#?}");
        // Options that cannot change a run's result leave the key alone.
        assert_eq!(tweak(&|o| o.seeds = 30), base);
        assert_eq!(tweak(&|o| o.opt_max_uavs = 3), base);
    }

    #[test]
    fn sweeps_match_the_paper_figures() {
        let all: Vec<String> = ["maritime", "urban"].map(String::from).to_vec();
        let o = opts();
        assert_eq!(instances("a", &all, &o).unwrap().len(), 2);
        let d = instances("d", &all, &o).unwrap();
        assert_eq!(
            d.iter().map(|i| i.psi).collect::<Vec<_>>(),
            vec![0.0, 0.05, 0.1, 0.15]
        );
        assert!(
            instances("e", &all, &o)
                .unwrap()
                .iter()
                .all(|i| i.uavs == 50)
        );
        assert!(instances("z", &all, &o).is_err());
    }

    #[test]
    fn sweep_b_has_a_row_per_deadline_and_others_use_100_ms() {
        let i = Instance {
            sweep: "b".into(),
            x: 0.0,
            label: "urban".into(),
            uavs: 4,
            targets: 2,
            scenarios: vec!["urban".into()],
            psi: 0.0,
        };
        let r = |seed, pct: [f64; 5]| RunResult {
            instance: i.clone(),
            seed,
            planner: "greedy".into(),
            deltas_s: DELTAS.to_vec(),
            accomplished_pct: pct.to_vec(),
            // Half the targets covered: the paper's metric is twice as high.
            covered_pct: pct.map(|p| 2.0 * p).to_vec(),
            upper_bound_pct: 80.0 + seed as f64,
            plan_ms: 1.0,
            covered: 2,
            tasks: 20,
            delivered: 20,
            sim_wall_ms: 1,
            geometry: Some(Geometry::Paper),
        };
        let rows = aggregate(&[
            r(1, [10.0, 20.0, 30.0, 40.0, 50.0]),
            r(2, [20.0, 30.0, 40.0, 50.0, 60.0]),
        ]);
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[0].x, 0.06);
        assert!((rows[0].accomplished_pct - 15.0).abs() < 1e-9);
        assert!((rows[0].covered_pct - 30.0).abs() < 1e-9);
        assert!((rows[0].upper_bound_pct - 81.5).abs() < 1e-9);
        assert_eq!((rows[4].seeds, rows[4].covered_seeds), (2, 2));
        assert_eq!(rows[0].geometry, Some(Geometry::Paper));
        assert!(to_csv(&rows).lines().nth(1).unwrap().ends_with(",paper"));
        // Runs that disagree on where their targets were name no geometry.
        let mut other = r(2, [20.0, 30.0, 40.0, 50.0, 60.0]);
        other.geometry = Some(Geometry::Reachable);
        let mixed = aggregate(&[r(1, [10.0, 20.0, 30.0, 40.0, 50.0]), other]);
        assert_eq!(mixed[0].geometry, None);
        // A seed that covered nothing has no paper metric: left out of it,
        // kept (as 0 %) in the coverage-aware one.
        let mut none = r(3, [0.0; 5]);
        (none.tasks, none.covered, none.covered_pct) = (0, 0, vec![]);
        let rows = aggregate(&[
            r(1, [10.0, 20.0, 30.0, 40.0, 50.0]),
            r(2, [20.0, 30.0, 40.0, 50.0, 60.0]),
            none,
        ]);
        assert!((rows[0].accomplished_pct - 10.0).abs() < 1e-9);
        assert!((rows[0].covered_pct - 30.0).abs() < 1e-9);
        assert_eq!((rows[0].seeds, rows[0].covered_seeds), (3, 2));
        // Other sweeps simulate and score Δ = 0.1 s only.
        let mut a = r(1, [1.0, 2.0, 3.0, 4.0, 5.0]);
        a.instance.sweep = "a".into();
        (a.deltas_s, a.accomplished_pct, a.covered_pct) = (vec![0.1], vec![5.0], vec![10.0]);
        let rows = aggregate(&[a]);
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].accomplished_pct, 5.0);
        assert!(to_csv(&rows).lines().nth(1).unwrap().starts_with("a,0,"));
        assert_eq!(scored_deltas("a"), vec![DELTAS.len() - 1]);
        assert_eq!(scored_deltas("b").len(), DELTAS.len());
    }
}
