//! `a2uav-testbed`: runs a loopback fleet over an emulated radio network.
//!
//! One network namespace per UAV and one for the edge, one veth pair per
//! link of the fleet's tree, each shaped with `tc tbf` and given packet
//! loss by nftables ([`topology`]); a schedule changes rate and loss per
//! link over time ([`schedule`]); the real `a2uav-edge` and `a2uav-agent`
//! binaries run inside ([`run`]). The namespaces are removed on exit, on
//! failure and on Ctrl-C / SIGTERM. Needs root. See docs/closed-loop.md.

mod phases;
mod run;
mod schedule;
mod topology;

use std::path::PathBuf;
use std::process::ExitCode;

use a2uav_common::fleet::Transport;
use clap::Parser;

/// A²-UAV emulated radio testbed: network namespaces, shaped veth links (tc
/// tbf), packet loss (nftables), the real edge and agent binaries.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// Fleet file whose tree (each UAV's next_hop) is the network, e.g.
    /// config/fleet-loopback.toml.
    #[arg(long)]
    fleet: PathBuf,
    /// Plan this mission and steer the fleet over MAVLink (the edge's
    /// `serve --mission`; the fleet needs [mavlink], e.g.
    /// config/fleet-mavlink.toml with config/mission-loopback.toml). The
    /// network is the planned tree, plus an unshaped control link per UAV.
    #[arg(long, requires = "qtable")]
    mission: Option<PathBuf>,
    /// Q table for --mission (`a2uav-edge analyze … --out FILE`).
    #[arg(long, requires = "mission")]
    qtable: Option<PathBuf>,
    /// Schedule TOML: `[[step]]` with at_s, link ("all" or a UAV id),
    /// rate_bytes_per_s, loss (0..1).
    #[arg(long)]
    schedule: PathBuf,
    /// open: the plan's levels throughout; closed: the edge's level
    /// controller follows the measured links (needs --mission).
    #[arg(long, value_enum, default_value = "open")]
    control: run::Control,
    /// Every UAV's uplink transport.
    #[arg(long, value_enum, default_value = "tcp")]
    transport: TransportArg,
    /// Tasks each watcher sends.
    #[arg(long, default_value_t = 240)]
    tasks: u64,
    /// Where report.json, testbed.json and the daemons' output go.
    #[arg(long)]
    out: PathBuf,
    /// Folder of the a2uav-edge and a2uav-agent binaries (default: this
    /// binary's folder).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Edge TOML (model, workers); its fleet is replaced by the testbed's.
    #[arg(long, default_value = "config/edge.toml")]
    edge_config: PathBuf,
    /// Agent TOML (dataset, labels, fps, queue); its fleet is replaced.
    #[arg(long, default_value = "config/agent.toml")]
    agent_config: PathBuf,
    /// The agents drop tasks their hop cannot carry in time.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set, value_name = "true|false")]
    hopeless_drop: bool,
    /// TCP congestion control in every namespace (Linux's default; the
    /// host's may differ, e.g. bbr).
    #[arg(long, default_value = topology::DEFAULT_TCP_CC, value_parser = ["cubic", "reno", "bbr"])]
    tcp_cc: String,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum TransportArg {
    Tcp,
    Quic,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    a2uav_common::daemon::init_tracing("info", false);
    let bin_dir = cli.bin_dir.clone().unwrap_or_else(|| {
        std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(PathBuf::from))
            .unwrap_or_else(|| PathBuf::from("."))
    });
    let args = run::Args {
        fleet: cli.fleet,
        mission: cli.mission,
        qtable: cli.qtable,
        schedule: cli.schedule,
        control: cli.control,
        transport: match cli.transport {
            TransportArg::Tcp => Transport::Tcp,
            TransportArg::Quic => Transport::Quic,
        },
        tasks: cli.tasks,
        out: cli.out,
        bin_dir,
        edge_config: cli.edge_config,
        agent_config: cli.agent_config,
        hopeless_drop: cli.hopeless_drop,
        tcp_cc: cli.tcp_cc,
    };
    let rt = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("a2uav-testbed: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let r = rt.block_on(async {
        tokio::select! {
            // The signal first: its handlers are installed before the run
            // starts building anything (a SIGINT during the synchronous
            // setup must not kill the process with the namespaces up).
            biased;
            () = a2uav_common::daemon::shutdown_signal() => Ok(None),
            r = run::run(args) => r.map(Some),
        }
    });
    match r {
        Ok(Some(s)) => {
            println!(
                "{}",
                serde_json::to_string(&serde_json::json!({
                    "event": "testbed_done",
                    "transport": s.transport,
                    "agents": s.agents.len(),
                    "applied_steps": s.applied.len(),
                }))
                .unwrap_or_default()
            );
            ExitCode::SUCCESS
        }
        Ok(None) => {
            eprintln!("a2uav-testbed: interrupted; the network was removed");
            ExitCode::from(130)
        }
        Err(e) => {
            eprintln!("a2uav-testbed: {e:#}");
            ExitCode::FAILURE
        }
    }
}
