//! `a2uav-edge`: the edge-server daemon and tools. See the `a2uav_edge` docs.

use std::path::PathBuf;
use std::process::ExitCode;

use a2uav_common::daemon;
use a2uav_edge::config::ServeSettings;
use clap::{Parser, Subcommand};

mod cmd;
use cmd::*;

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
        #[command(flatten)]
        mission: MissionArgs,
    },
    /// A²-TA: profile accuracy and JPEG size per scenario and compression level.
    Analyze(AnalyzeArgs),
    /// Inspect or plot Q tables written by `analyze`.
    Q {
        #[command(subcommand)]
        command: QCommand,
    },
    /// Plan a formation (Greedy-A²-TPP or an STBA baseline) for a mission.
    Plan(PlanArgs),
    /// Reproduce the paper's experiments: plan, simulate with ns-3, score (see docs/evaluation.md).
    Evaluate(EvalArgs),
    /// Upload a saved plan (from `plan`) to the fleet over MAVLink and exit.
    Push(PushArgs),
    /// Fleet CA and certificates for QUIC with mutual TLS.
    Certs {
        #[command(subcommand)]
        command: CertsCommand,
    },
    /// Change the mission of a running `serve --mission` (over its control socket).
    Mission {
        #[command(subcommand)]
        command: MissionCommand,
        /// The edge's control socket (default: $XDG_RUNTIME_DIR/a2uav-edge.sock, else /tmp).
        #[arg(long, global = true)]
        socket: Option<PathBuf>,
    },
    /// Print the report of a mission record (`serve --record FILE`), also of
    /// an edge that is still running or was killed.
    Report {
        /// The record's SQLite file.
        #[arg(long)]
        db: PathBuf,
        /// Print the runs, the report and every event as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Check an edge TOML and its model (loads the model) and exit.
    Validate {
        #[arg(long, short)]
        config: Option<PathBuf>,
        #[command(flatten)]
        settings: ServeSettings,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // HiGHS reports "reached the time limit" as a warning on every
    // time-limited Opt solve (an expected outcome: the plan carries the
    // MIP gap); it flooded sweep logs. RUST_LOG overrides this default.
    daemon::init_tracing("info,ort=warn,highs=error", cli.log_json);
    // `plan check` answers with its own exit status: 1 = violations.
    if let Command::Plan(PlanArgs {
        command:
            Some(PlanCommand::Check {
                plan,
                mission,
                qtable,
                allow_declared_overload,
            }),
        ..
    }) = &cli.command
    {
        return match plan_check(plan, mission, qtable, *allow_declared_overload) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("a2uav-edge: error: {e:#}");
                ExitCode::from(2)
            }
        };
    }
    let result: anyhow::Result<()> = match cli.command {
        Command::Serve {
            config,
            settings,
            mission,
        } => serve_command(config, settings, mission),
        Command::Analyze(a) => analyze(a),
        Command::Q { command } => q_command(command),
        Command::Plan(a) => plan_command(a),
        Command::Push(a) => push_command(a),
        Command::Evaluate(a) => evaluate_command(a),
        Command::Certs { command } => certs_command(command),
        Command::Mission { command, socket } => mission_command(command, socket),
        Command::Report { db, json } => report_command(&db, json),
        Command::Validate { config, settings } => validate_command(config, settings),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("a2uav-edge: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
