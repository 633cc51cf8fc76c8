//! `a2uav-edge`: the edge-server daemon and tools. See the `a2uav_edge` docs.

use std::path::PathBuf;
use std::process::ExitCode;

use a2uav_common::daemon;
use a2uav_edge::config::{ServeConfig, ServeSettings};
use anyhow::Context;
use clap::{Parser, Subcommand};

/// A²-UAV edge server: receives tasks from the UAV fleet, classifies them
/// with an ONNX model and reports accomplished tasks.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// Log as JSON lines instead of text.
    #[arg(long, global = true)]
    log_json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Receive tasks, classify them, report accomplished tasks (SIGUSR1 prints the report).
    Serve {
        /// Edge TOML (flags override its fields).
        #[arg(long, short, env = "A2UAV_EDGE_CONFIG")]
        config: Option<PathBuf>,
        #[command(flatten)]
        settings: ServeSettings,
    },
    /// Check an edge TOML and its model (loads the model) and exit.
    Validate {
        #[arg(long, short)]
        config: Option<PathBuf>,
        #[command(flatten)]
        settings: ServeSettings,
    },
}

fn default_model() -> PathBuf {
    // Next to the binary's repository checkout, else the installed location.
    let repo =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/models/efficientnet-lite0.toml");
    if repo.exists() {
        repo
    } else {
        PathBuf::from("/etc/a2uav/models/efficientnet-lite0.toml")
    }
}

fn serve_config(config: Option<&PathBuf>, settings: ServeSettings) -> anyhow::Result<ServeConfig> {
    let file = match config {
        Some(p) => ServeSettings::load(p)?,
        None => ServeSettings::default(),
    };
    ServeConfig::resolve(settings.or(file), default_model())
}

async fn report_on_sigusr1() -> tokio::sync::mpsc::Receiver<()> {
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    daemon::init_tracing("info,ort=warn", cli.log_json);
    let result = (|| -> anyhow::Result<()> {
        match cli.command {
            Command::Serve { config, settings } => {
                let cfg = serve_config(config.as_ref(), settings)?;
                let rt = tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(2)
                    .enable_all()
                    .build()
                    .context("starting the async runtime")?;
                let report = rt.block_on(async {
                    let reports = report_on_sigusr1().await;
                    a2uav_edge::serve::run(cfg, daemon::shutdown_signal(), reports).await
                })?;
                eprint!("{}", report.table());
                a2uav_common::events::emit("report", serde_json::to_value(&report)?);
                Ok(())
            }
            Command::Validate { config, settings } => {
                let cfg = serve_config(config.as_ref(), settings)?;
                let clf = a2uav_edge::classifier::Classifier::load(&cfg.model, 1)?;
                println!(
                    "configuration OK: model {} ({} classes, input {}), Δ = {} ms",
                    clf.spec().name,
                    clf.labels().len(),
                    clf.spec().input_size,
                    cfg.deadline_us / 1000
                );
                Ok(())
            }
        }
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("a2uav-edge: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
