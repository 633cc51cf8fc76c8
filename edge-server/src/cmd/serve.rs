//! `a2uav-edge serve`: settings (also used by `validate`), the `--mission`
//! options, the MAVLink control link, and the daemon's run.

use std::path::PathBuf;

use a2uav_common::daemon;
use anyhow::Context;

use super::*;

#[derive(clap::Args, Debug)]
pub(crate) struct MissionArgs {
    /// Plan this mission (TOML/JSON) and push each UAV its assignment over
    /// MAVLink before serving; needs the fleet file's `[mavlink]` section or --mavlink.
    #[arg(long)]
    pub(crate) mission: Option<PathBuf>,
    /// Q table for planning; if the file does not exist it is analysed from --dataset first.
    #[arg(long, env = "A2UAV_QTABLE", requires = "mission")]
    pub(crate) qtable: Option<PathBuf>,
    /// Dataset to analyse a missing Q table from.
    #[arg(long, requires = "mission")]
    pub(crate) dataset: Option<PathBuf>,
    /// Planner for --mission: `greedy` is Algorithm 1 with Alg. 2 as printed,
    /// which can leave targets behind a shared link overloaded (logged as a
    /// warning per plan); `greedy-archive` shares each link among its targets.
    #[arg(long, value_enum, default_value = "greedy")]
    pub(crate) planner: a2uav_edge::planner::PlannerKind,
    /// MAVLink endpoint (default: `udpin:` on the fleet file's `[mavlink] edge`).
    #[arg(long)]
    pub(crate) mavlink: Option<String>,
    /// Seconds to wait for the mission's UAVs to heartbeat before planning.
    #[arg(long, default_value_t = 30.0)]
    pub(crate) wait_fleet_s: f64,
    /// Seconds without a heartbeat before a UAV is lost (and, if it holds a
    /// place in the plan, the formation is repaired).
    #[arg(long, default_value_t = 3.0)]
    pub(crate) lost_after_s: f64,
    /// What to do when a planned UAV is lost: `repair` (local repair or
    /// full re-plan, see docs/fleet-control.md) or `none` (log it only).
    #[arg(long, default_value = "repair", value_parser = ["repair", "none"])]
    pub(crate) on_loss: String,
    /// Take the local repair when its expected accomplished rate is within
    /// this share of a full re-plan's (0..1).
    #[arg(long, default_value_t = 0.1)]
    pub(crate) repair_margin: f64,
    /// Unix socket for operator commands (`a2uav-edge mission …`); default
    /// $XDG_RUNTIME_DIR/a2uav-edge.sock, else in /tmp ("none": off).
    #[arg(long)]
    pub(crate) control_socket: Option<String>,
    /// Closed-loop compression: the watchers' levels follow what each hop
    /// is measured to carry (`A2_LINK` reports in, `A2_LEVEL` parameter
    /// sets out; the plan's levels stay the ceiling). See docs/closed-loop.md.
    #[arg(long, requires = "mission")]
    pub(crate) closed_loop: bool,
}

pub(crate) fn default_model() -> PathBuf {
    // Next to the binary's repository checkout, else the installed location.
    let repo =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/models/efficientnet-lite0.toml");
    if repo.exists() {
        repo
    } else {
        PathBuf::from("/etc/a2uav/models/efficientnet-lite0.toml")
    }
}

pub(crate) fn merged_settings(
    config: Option<&PathBuf>,
    settings: ServeSettings,
) -> anyhow::Result<ServeSettings> {
    let file = match config {
        Some(p) => ServeSettings::load(p)?,
        None => ServeSettings::default(),
    };
    Ok(settings.or(file))
}

pub(crate) fn serve_config(
    config: Option<&PathBuf>,
    settings: ServeSettings,
) -> anyhow::Result<ServeConfig> {
    ServeConfig::resolve(merged_settings(config, settings)?, default_model())
}

/// Loads the Q table, analysing it first from `dataset` when the file is missing.
pub(crate) fn load_or_analyze(
    q: &PathBuf,
    dataset: Option<&PathBuf>,
) -> anyhow::Result<a2uav_common::planning::qtable::QTable> {
    if !q.exists() {
        let Some(ds) = dataset else {
            anyhow::bail!(
                "--qtable {}: no such file; run `a2uav-edge analyze` or pass --dataset to analyse it now",
                q.display()
            );
        };
        tracing::info!(qtable = %q.display(), "no Q table yet; running A²-TA first");
        analyze(AnalyzeArgs {
            dataset: ds.clone(),
            scenarios: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios.toml"),
            model: None,
            levels: "1..100".into(),
            only: Vec::new(),
            out: q.clone(),
            csv: None,
            plots: None,
            threads: None,
            batch: 16,
            every: 1,
            cache: None,
            no_cache: false,
        })?;
    }
    read_table(q)
}

/// Where and how the edge speaks MAVLink, from the fleet file and flags.
pub(crate) struct ControlLink {
    pub(crate) endpoint: a2uav_common::mav::mavlink_link::Endpoint,
    pub(crate) home: a2uav_common::planning::vocabulary::Home,
    pub(crate) altitude_m: f32,
    pub(crate) key: Option<a2uav_common::mav::mavlink_link::SigningKey>,
}

pub(crate) fn control_link(
    fleet_path: &std::path::Path,
    mavlink: Option<&str>,
) -> anyhow::Result<ControlLink> {
    use a2uav_common::mav::mavlink_link::{Endpoint, SigningKey};
    let fleet: a2uav_common::fleet::Fleet = a2uav_common::config::load_toml(fleet_path)?;
    let section = fleet.mavlink.clone();
    let endpoint: Endpoint = match (mavlink, &section) {
        (Some(e), _) => e.parse().map_err(|e| anyhow::anyhow!("--mavlink: {e}"))?,
        (None, Some(s)) => format!("udpin:{}", s.edge)
            .parse()
            .map_err(|e| anyhow::anyhow!("{}: `mavlink.edge`: {e}", fleet_path.display()))?,
        (None, None) => anyhow::bail!(
            "{}: no [mavlink] section; add one (edge = \"IP:PORT\") or pass --mavlink udpin:IP:PORT",
            fleet_path.display()
        ),
    };
    let key = match &section {
        Some(m) => SigningKey::from_fleet(m, fleet_path).map_err(anyhow::Error::msg)?,
        None => None,
    };
    let link = ControlLink {
        endpoint,
        home: section.as_ref().map_or_else(Default::default, |s| s.home()),
        altitude_m: section.as_ref().map_or(20.0, |s| s.altitude_m),
        key,
    };
    Ok(link)
}

pub(crate) fn mission_serve(
    m: MissionArgs,
    mission: &std::path::Path,
    settings: &ServeSettings,
) -> anyhow::Result<a2uav_edge::orchestrate::MissionServe> {
    let fleet_path = settings.fleet.as_ref().ok_or_else(|| {
        anyhow::anyhow!("--mission needs the fleet file (--fleet or `fleet` in edge.toml)")
    })?;
    let link = control_link(fleet_path, m.mavlink.as_deref())?;
    let qpath = m
        .qtable
        .clone()
        .ok_or_else(|| anyhow::anyhow!("--mission needs --qtable FILE"))?;
    anyhow::ensure!(m.wait_fleet_s > 0.0, "--wait-fleet-s: expected seconds > 0");
    anyhow::ensure!(
        m.lost_after_s.is_finite() && m.lost_after_s > 0.0,
        "--lost-after-s: expected seconds > 0, got {}",
        m.lost_after_s
    );
    anyhow::ensure!(
        (0.0..1.0).contains(&m.repair_margin),
        "--repair-margin: expected a share in [0, 1), got {}",
        m.repair_margin
    );
    let repair = (m.on_loss == "repair").then(|| a2uav_edge::planner::repair::RepairOptions {
        planner: m.planner,
        margin: m.repair_margin,
        ..Default::default()
    });
    let closed_loop = if m.closed_loop {
        let deadline_ms = match settings.deadline_ms {
            Some(d) => d,
            None => {
                a2uav_common::config::load_toml::<a2uav_common::fleet::Fleet>(fleet_path)?
                    .deadline_ms
            }
        };
        let cfg = a2uav_edge::level_controller::ControllerConfig::for_deadline(deadline_ms * 1000);
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("--closed-loop: {e}"))?;
        Some(cfg)
    } else {
        None
    };
    Ok(a2uav_edge::orchestrate::MissionServe {
        closed_loop,
        mission: a2uav_common::config::load_toml_or_json(mission)?,
        q: load_or_analyze(&qpath, m.dataset.as_ref())?,
        endpoint: link.endpoint,
        home: link.home,
        altitude_m: link.altitude_m,
        key: link.key,
        planner: m.planner,
        milp: a2uav_edge::planner::milp::MilpOptions::default(),
        wait_for_fleet: std::time::Duration::from_secs_f64(m.wait_fleet_s),
        control: a2uav_edge::control::ControllerConfig {
            lost_after: std::time::Duration::from_secs_f64(m.lost_after_s),
            ..Default::default()
        },
        repair,
        control_socket: match m.control_socket.as_deref() {
            Some("none") => None,
            Some(p) => Some((PathBuf::from(p), true)),
            None => Some((a2uav_edge::operator::default_socket(), false)),
        },
    })
}

pub(crate) async fn report_on_sigusr1() -> tokio::sync::mpsc::Receiver<()> {
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    if let Ok(mut sig) =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::user_defined1())
    {
        tokio::spawn(async move {
            while sig.recv().await.is_some() {
                let _ = tx.try_send(());
            }
        });
    }
    rx
}

/// `serve`: the daemon. With `--mission` it plans, pushes and re-plans
/// (`orchestrate`); without, it classifies what arrives (`serve::run`).
/// On exit (SIGTERM, SIGINT) it prints and emits the run's report.
pub(crate) fn serve_command(
    config: Option<PathBuf>,
    settings: ServeSettings,
    mission: MissionArgs,
) -> anyhow::Result<()> {
    let settings = merged_settings(config.as_ref(), settings)?;
    let mut cfg = ServeConfig::resolve(settings.clone(), default_model())?;
    cfg.open_record(settings.record.as_deref())?;
    let plan = match mission.mission.clone() {
        Some(p) => Some(mission_serve(mission, &p, &settings)?),
        None => None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let report = rt.block_on(async {
        let reports = report_on_sigusr1().await;
        match plan {
            Some(p) => a2uav_edge::orchestrate::run(p, cfg, daemon::shutdown_signal(), reports)
                .await
                .map_err(anyhow::Error::from),
            None => {
                let shared = a2uav_edge::config::Shared::for_config(&cfg);
                a2uav_edge::serve::run(cfg, shared, daemon::shutdown_signal(), reports)
                    .await
                    .map_err(anyhow::Error::from)
            }
        }
    })?;
    // The last handle on the record goes: SQLite closes it and
    // checkpoints the WAL into the file.
    a2uav_edge::record::stop_recording_events();
    eprint!("{}", report.table());
    a2uav_common::events::emit("report", serde_json::to_value(&report)?);
    Ok(())
}
