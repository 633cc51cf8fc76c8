//! `a2uav-edge plan` and `plan check`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

use super::*;

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub(crate) struct PlanArgs {
    #[command(subcommand)]
    pub(crate) command: Option<PlanCommand>,
    /// Mission TOML or JSON (see docs/planning.md).
    #[arg(long, conflicts_with = "random_mission")]
    pub(crate) mission: Option<PathBuf>,
    /// A paper-parameter instance: `seed=S,uavs=N,targets=M[,scenario=NAME]`.
    #[arg(long)]
    pub(crate) random_mission: Option<String>,
    /// The Q table from `analyze`.
    #[arg(long, env = "A2UAV_QTABLE", required = true)]
    pub(crate) qtable: Option<PathBuf>,
    /// Planner (repeatable; default greedy).
    #[arg(long = "planner", value_enum)]
    pub(crate) planners: Vec<a2uav_edge::planner::PlannerKind>,
    /// Run every planner.
    #[arg(long)]
    pub(crate) all: bool,
    /// Write the plan JSON here (one planner), or PLANNER.json into this folder (several).
    #[arg(long, default_value = "out/plan.json")]
    pub(crate) out: PathBuf,
    /// Draw the formation as SVG.
    #[arg(long)]
    pub(crate) svg: Option<PathBuf>,
    /// Draw the formation as PNG.
    #[arg(long)]
    pub(crate) png: Option<PathBuf>,
    /// Also write the generated mission here (with --random-mission).
    #[arg(long)]
    pub(crate) save_mission: Option<PathBuf>,
    /// Also write a QGroundControl `.plan` per active UAV into this folder.
    #[arg(long)]
    pub(crate) qgc: Option<PathBuf>,
    /// Geodetic position of σ for --qgc, `LAT,LON` in degrees.
    #[arg(long, default_value = "47.397742,8.545594")]
    pub(crate) home: String,
    /// Flight altitude for --qgc, metres above home.
    #[arg(long, default_value_t = 20.0)]
    pub(crate) altitude: f32,
    /// Opt: solver time limit in seconds.
    #[arg(long, default_value_t = 30.0)]
    pub(crate) time_limit: f64,
    /// Opt: relative MIP gap at which to stop.
    #[arg(long, default_value_t = 0.01)]
    pub(crate) mip_gap: f64,
}

#[derive(Subcommand, Debug)]
pub(crate) enum PlanCommand {
    /// Check a saved or hand-edited plan against its mission; exit status 1
    /// and one line per violation if it breaks the mission (run it before `push`).
    Check {
        /// Plan JSON (from `plan`, or edited by hand).
        #[arg(long)]
        plan: PathBuf,
        /// The mission TOML or JSON the plan is for.
        #[arg(long)]
        mission: PathBuf,
        /// The Q table (link loads come from its mean bytes per level).
        #[arg(long, env = "A2UAV_QTABLE")]
        qtable: PathBuf,
        /// Accept links overloaded only by targets the plan itself declares
        /// overloaded (fixed-level baselines such as H-STBA, or Greedy when
        /// even level 100 does not fit). Off by default: a plan file can
        /// declare anything.
        #[arg(long)]
        allow_declared_overload: bool,
    },
}

/// `plan check`: `Ok(true)` when the plan is valid.
pub(crate) fn plan_check(
    plan: &std::path::Path,
    mission: &std::path::Path,
    qtable: &PathBuf,
    allow_declared_overload: bool,
) -> anyhow::Result<bool> {
    use a2uav_common::planning::formation::{Formation, OverloadPolicy};
    let q = read_table(qtable)?;
    let m: a2uav_common::planning::mission::Mission =
        a2uav_common::config::load_toml_or_json(mission)?;
    let text = std::fs::read_to_string(plan)
        .with_context(|| format!("{}: cannot read", plan.display()))?;
    let f: Formation =
        serde_json::from_str(&text).with_context(|| format!("{}: not a plan", plan.display()))?;
    let policy = if allow_declared_overload {
        OverloadPolicy::AllowDeclared
    } else {
        OverloadPolicy::Strict
    };
    let v = f.violations(&m, &q, policy);
    for e in &v {
        println!("{}: {e}", plan.display());
    }
    if v.is_empty() {
        let active = f.active_uavs().count();
        println!(
            "{}: valid for {} ({} active UAVs, {} targets)",
            plan.display(),
            mission.display(),
            active,
            m.targets.len()
        );
    } else {
        eprintln!("{}: {} violation(s)", plan.display(), v.len());
    }
    Ok(v.is_empty())
}

pub(crate) fn parse_random(
    spec: &str,
    q: &a2uav_common::planning::qtable::QTable,
) -> anyhow::Result<a2uav_common::planning::mission::Mission> {
    let (mut seed, mut uavs, mut targets, mut scenario) = (1u64, 20usize, 4usize, None::<String>);
    for kv in spec.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("--random-mission: expected key=value, got {kv:?}"))?;
        let num = || {
            v.parse::<u64>()
                .map_err(|_| anyhow::anyhow!("--random-mission: {k} expects a number, got {v:?}"))
        };
        match k {
            "seed" => seed = num()?,
            "uavs" => uavs = num()? as usize,
            "targets" => targets = num()? as usize,
            "scenario" => scenario = Some(v.to_owned()),
            _ => {
                anyhow::bail!("--random-mission: unknown key {k:?} (seed, uavs, targets, scenario)")
            }
        }
    }
    let names: Vec<String> = match scenario {
        Some(s) => vec![s],
        None => {
            let named: Vec<String> = q
                .scenarios
                .keys()
                .filter(|k| *k != "all")
                .cloned()
                .collect();
            if named.is_empty() {
                q.scenarios.keys().cloned().collect()
            } else {
                named
            }
        }
    };
    Ok(a2uav_common::planning::mission::Mission::random(
        seed, uavs, targets, &names,
    ))
}

/// Writes `DIR/PLANNER-uav-ID.plan` for every active UAV of `f`.
pub(crate) fn write_qgc(
    f: &a2uav_common::planning::formation::Formation,
    dir: &std::path::Path,
    home: &str,
    altitude: f32,
) -> anyhow::Result<()> {
    use a2uav_common::mav::mission_items::encode;
    use a2uav_common::planning::vocabulary::{Home, Role};
    let (lat, lon) = home
        .split_once(',')
        .and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)))
        .filter(|(a, b)| a.abs() <= 90.0 && b.abs() <= 180.0)
        .ok_or_else(|| anyhow::anyhow!("--home: expected LAT,LON in degrees, got {home:?}"))?;
    let home = Home {
        lat_deg: lat,
        lon_deg: lon,
    };
    std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    for u in f.uavs.iter().filter(|u| u.role != Role::Idle) {
        let a = a2uav_edge::orchestrate::assignment_of(f, u, altitude);
        let sys = a2uav_edge::orchestrate::system_id(u).map_err(|e| anyhow::anyhow!(e))?;
        let v = a2uav_common::mav::qgc::plan_file(&encode(&a, home, (sys, 191)), home, 5.0);
        let p = dir.join(format!("{}-uav-{}.plan", f.planner, u.id));
        std::fs::write(&p, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("{}", p.display()))?;
    }
    Ok(())
}

pub(crate) fn plan_command(a: PlanArgs) -> anyhow::Result<()> {
    use a2uav_edge::planner::{PlannerKind, milp::MilpOptions, plan_with};
    anyhow::ensure!(a.time_limit > 0.0, "--time-limit: expected seconds > 0");
    anyhow::ensure!(
        (0.0..1.0).contains(&a.mip_gap),
        "--mip-gap: expected 0 <= gap < 1"
    );
    let milp = MilpOptions {
        time_limit: std::time::Duration::from_secs_f64(a.time_limit),
        mip_rel_gap: a.mip_gap,
        ..MilpOptions::default()
    };
    let qtable = a
        .qtable
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("--qtable: the Q table from `analyze` is required"))?;
    let q = read_table(qtable)?;
    let mission = match (&a.mission, &a.random_mission) {
        (Some(p), _) => a2uav_common::config::load_toml_or_json(p)?,
        (None, Some(spec)) => parse_random(spec, &q)?,
        (None, None) => {
            anyhow::bail!("give --mission FILE or --random-mission seed=S,uavs=N,targets=M")
        }
    };
    if let Some(p) = &a.save_mission {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
        }
        std::fs::write(p, serde_json::to_string_pretty(&mission)?)
            .with_context(|| format!("{}", p.display()))?;
    }
    let kinds: Vec<PlannerKind> = if a.all {
        PlannerKind::all().to_vec()
    } else if a.planners.is_empty() {
        vec![PlannerKind::Greedy]
    } else {
        a.planners.clone()
    };
    let several = kinds.len() > 1;
    println!(
        "{:<14} {:>8} {:>6} {:>7} {:>9} {:>12} {:>10} {:>8}",
        "planner", "covered", "UAVs", "σ links", "accomp/s", "share", "time (ms)", "MIP gap"
    );
    for kind in kinds {
        let f = plan_with(kind, &mission, &q, &milp)?;
        f.validate(&mission, &q)
            .map_err(|e| anyhow::anyhow!("{}: invalid formation: {e}", kind.name()))?;
        let out = if several {
            a.out.join(format!("{}.json", kind.name()))
        } else {
            a.out.clone()
        };
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(&out, serde_json::to_string_pretty(&f)?)
            .with_context(|| format!("{}", out.display()))?;
        for (img, ext) in [(&a.svg, "svg"), (&a.png, "png")] {
            if let Some(p) = img {
                let p = if several {
                    p.with_file_name(format!("{}.{ext}", kind.name()))
                } else {
                    p.clone()
                };
                a2uav_edge::plots::formation_plot(&f, mission.area, &p)
                    .map_err(anyhow::Error::msg)?;
            }
        }
        if let Some(dir) = &a.qgc {
            write_qgc(&f, dir, &a.home, a.altitude)?;
        }
        let active = f.active_uavs().count();
        let sigma_links = f
            .active_uavs()
            .filter(|u| u.next_hop == Some(a2uav_common::planning::vocabulary::NextHop::Edge))
            .count();
        println!(
            "{:<14} {:>4}/{:<3} {:>6} {:>7} {:>9.2} {:>11.1}% {:>10.2} {:>8}",
            f.planner,
            f.predictions.iter().filter(|p| p.covered).count(),
            f.targets.len(),
            active,
            sigma_links,
            f.expected_accomplished_per_s,
            100.0 * f.expected_accomplished_share,
            f.plan_time_ms,
            f.mip_gap
                .map_or("-".into(), |g| format!("{:.2}%", 100.0 * g))
        );
    }
    Ok(())
}
