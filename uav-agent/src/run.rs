//! Wires an agent together: relay listener, uplink, and (for a watcher)
//! the task generator, with an orderly shutdown.
//!
//! Shutdown (SIGTERM): stop generating and accepting children, let the
//! uplink keep sending for at most the flush time, count whatever is left as
//! dropped for shutdown, close.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use a2uav_common::config::load_toml;
use a2uav_common::fleet::Role;
use a2uav_common::labels::LabelMap;
use a2uav_common::scenario::{ALL, Scenarios};
use serde_json::json;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};

use crate::config::{AgentConfig, SourceSpec};
use crate::generator::{self, GeneratorConfig};
use crate::relay;
use crate::source::{DatasetSource, FrameSource, TestPattern};
use crate::stats::{AgentStats, StatsHandle};
use crate::uplink::{self, UplinkConfig};
use a2uav_common::events::emit;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: String,
        source: std::io::Error,
    },
    #[error("{0}")]
    Source(String),
}

/// Builds the frame source for a watcher.
pub fn open_source(cfg: &AgentConfig) -> Result<Box<dyn FrameSource>, RunError> {
    let scenario = cfg.entry.scenario.clone().unwrap_or_else(|| ALL.into());
    match &cfg.source {
        SourceSpec::TestPattern { width, height } => {
            Ok(Box::new(TestPattern::new(*width, *height)))
        }
        SourceSpec::Dataset {
            folder,
            scenarios,
            labels,
        } => {
            let text = std::fs::read_to_string(labels).map_err(|e| {
                RunError::Source(format!("{}: cannot read label map: {e}", labels.display()))
            })?;
            let labels_map = LabelMap::from_tsv(&text)
                .map_err(|e| RunError::Source(format!("{}: {e}", labels.display())))?;
            let scen: Option<Scenarios> = match scenarios {
                Some(p) => Some(load_toml(p).map_err(|e| RunError::Source(e.to_string()))?),
                None => None,
            };
            let classes = match (&scen, scenario.as_str()) {
                (_, ALL) => None,
                (Some(s), name) => s.classes(name).map_err(RunError::Source)?,
                (None, name) => {
                    return Err(RunError::Source(format!(
                        "scenario {name:?} needs a scenarios file (--scenarios config/scenarios.toml)"
                    )));
                }
            };
            let src = DatasetSource::load(folder, &scenario, classes, &labels_map, cfg.seed)
                .map_err(|e| RunError::Source(e.to_string()))?;
            for (path, why) in src.skipped() {
                warn!(path = %path.display(), reason = %why, "skipping image");
            }
            Ok(Box::new(src))
        }
    }
}

/// Runs the agent until `shutdown` resolves; returns the final counters.
pub async fn run(
    cfg: AgentConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<AgentStats, RunError> {
    let listener = TcpListener::bind(&cfg.listen)
        .await
        .map_err(|source| RunError::Bind {
            addr: cfg.listen.clone(),
            source,
        })?;
    let local: SocketAddr = listener.local_addr().map_err(|source| RunError::Bind {
        addr: cfg.listen.clone(),
        source,
    })?;
    let mut source = match cfg.entry.role {
        Role::Watch => Some(open_source(&cfg)?),
        Role::Relay => None,
    };
    let stats = StatsHandle::default();
    let (tx, rx) = mpsc::channel(cfg.queue);
    let (stop_tx, stop_rx) = watch::channel(false);
    let uplink = tokio::spawn(uplink::run(
        UplinkConfig {
            upstream: cfg.upstream.clone(),
            deadline_us: cfg.deadline_us,
            flush: cfg.flush,
        },
        rx,
        stop_rx.clone(),
        stats.clone(),
    ));
    let relay = tokio::spawn(relay::accept(
        listener,
        tx.clone(),
        cfg.limits,
        stop_rx,
        stats.clone(),
    ));

    let stop_gen = Arc::new(AtomicBool::new(false));
    let generator = match (cfg.entry.role, source.take()) {
        (Role::Watch, Some(mut src)) => {
            let gcfg = GeneratorConfig {
                uav_id: cfg.entry.id,
                target_id: cfg.entry.target.unwrap_or(0),
                scenario: cfg.entry.scenario.clone().unwrap_or_else(|| ALL.into()),
                level: cfg
                    .entry
                    .level
                    .unwrap_or(a2uav_common::CompressionLevel::BEST),
                fps: cfg.fps,
                tasks: cfg.tasks,
            };
            info!(source = %src.describe(), level = %gcfg.level, target = gcfg.target_id, "watching");
            let (tx, stop, st) = (tx.clone(), stop_gen.clone(), stats.clone());
            Some(tokio::task::spawn_blocking(move || {
                let n = generator::run(&gcfg, src.as_mut(), &tx, &stop, &st);
                emit(
                    "generation_done",
                    json!({ "uav": gcfg.uav_id, "generated": n }),
                );
                n
            }))
        }
        _ => None,
    };
    drop(tx);

    emit(
        "listening",
        json!({ "uav": cfg.entry.id, "data_addr": local.to_string(), "upstream": cfg.upstream }),
    );
    info!(uav = cfg.entry.id, listen = %local, upstream = %cfg.upstream, role = ?cfg.entry.role, "agent ready");
    a2uav_common::daemon::notify_ready();

    shutdown.await;
    a2uav_common::daemon::notify_stopping();
    stop_gen.store(true, Ordering::Relaxed);
    let _ = stop_tx.send(true);
    if let Some(g) = generator {
        let _ = g.await;
    }
    let mut readers = relay.await.unwrap_or_default();
    // Children may still be draining their sockets; the uplink bounds the
    // flush, then the readers are stopped.
    let _ = uplink.await;
    readers.abort_all();
    while readers.join_next().await.is_some() {}
    let final_stats = stats.snapshot();
    emit(
        "stats",
        json!({ "uav": cfg.entry.id, "stats": final_stats }),
    );
    info!(
        generated = final_stats.generated,
        relayed_in = final_stats.relayed_in,
        sent = final_stats.sent,
        dropped = final_stats.dropped_total(),
        "agent stopped"
    );
    Ok(final_stats)
}
