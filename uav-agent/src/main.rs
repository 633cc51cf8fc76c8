//! `a2uav-agent`: the UAV-side daemon. See the crate docs of `a2uav_agent`.

use std::path::PathBuf;
use std::process::ExitCode;

use a2uav_agent::config::{AgentConfig, AgentSettings};
use a2uav_common::daemon;
use anyhow::Context;
use clap::Parser;

/// A²-UAV agent: turns camera (or replayed dataset) frames into JPEG tasks at
/// the assigned compression level and relays them hop by hop to the edge.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// Agent TOML (flags override its fields).
    #[arg(long, short, env = "A2UAV_AGENT_CONFIG")]
    config: Option<PathBuf>,
    /// Log as JSON lines instead of text.
    #[arg(long)]
    log_json: bool,
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    settings: AgentSettings,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Check the configuration (agent TOML, fleet, scenarios, dataset) and exit.
    Validate,
}

fn settings(cli: &Cli) -> anyhow::Result<AgentSettings> {
    let file = match &cli.config {
        Some(p) => AgentSettings::load(p)?,
        None => AgentSettings::default(),
    };
    Ok(cli.settings.clone().or(file))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    daemon::init_tracing("info", cli.log_json);
    let result = (|| -> anyhow::Result<()> {
        let cfg = AgentConfig::resolve(settings(&cli)?)?;
        if cfg.clock_skew_ms != 0 {
            a2uav_common::clock::set_skew_us(cfg.clock_skew_ms * 1000);
            tracing::warn!(skew_ms = cfg.clock_skew_ms, "clock deliberately skewed");
        }
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .context("starting the async runtime")?;
        if matches!(cli.command, Some(Command::Validate)) {
            if cfg.entry.role == a2uav_common::planning::vocabulary::Role::Watch {
                a2uav_agent::run::open_source(
                    &cfg,
                    cfg.entry
                        .scenario
                        .as_deref()
                        .unwrap_or(a2uav_common::planning::scenario::ALL),
                )?;
            }
            println!(
                "configuration OK: UAV {} ({:?}) -> {}",
                cfg.entry.id, cfg.entry.role, cfg.upstream
            );
            return Ok(());
        }
        rt.block_on(a2uav_agent::run::run(cfg, daemon::shutdown_signal()))?;
        Ok(())
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("a2uav-agent: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
