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
use a2uav_common::planning::labels::LabelMap;
use a2uav_common::planning::scenario::{ALL, Scenarios};
use a2uav_common::planning::vocabulary::{NextHop, Role};
use serde_json::json;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tracing::{error, info, warn};

use crate::config::{AgentConfig, SourceSpec};
use crate::control::{self, Applied};
use crate::generator::{self, GeneratorConfig, Watching};
use crate::relay;
use crate::source::{DatasetSource, FrameSource, TestPattern};
use crate::stats::{AgentStats, StatsHandle};
use crate::uplink::{self, UplinkConfig, Upstream};
use crate::uplink_quic;
use a2uav_common::events::emit;
use a2uav_common::fleet::Transport;
use a2uav_common::wire::admission::Routes;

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

/// Builds the frame source a watcher replays for `scenario`.
pub fn open_source(cfg: &AgentConfig, scenario: &str) -> Result<Box<dyn FrameSource>, RunError> {
    let scenario = scenario.to_string();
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

/// The scenario a target shows: the mission file's, else the fleet entry's, else `all`.
fn scenario_of(cfg: &AgentConfig, target: Option<u32>) -> String {
    target
        .and_then(|t| cfg.target_scenarios.get(&t).cloned())
        .or_else(|| cfg.entry.scenario.clone())
        .unwrap_or_else(|| ALL.into())
}

/// What an assignment watches: the scenario its tag names (a target added
/// while the mission runs), else the mission file's scenario of the target.
fn scenario_for(cfg: &AgentConfig, a: &a2uav_common::mav::mission_items::Assignment) -> String {
    let tagged = a.scenario_tag.and_then(|tag| {
        cfg.scenario_names
            .iter()
            .find(|n| a2uav_common::mav::mission_items::scenario_tag(n) == tag)
    });
    match (tagged, a.scenario_tag) {
        (Some(n), _) => n.clone(),
        (None, Some(tag)) if !cfg.target_scenarios.contains_key(&a.target.unwrap_or(0)) => {
            warn!(tag, target = ?a.target, "unknown scenario tag and no scenario for the target in the mission file; replaying every class");
            scenario_of(cfg, a.target)
        }
        _ => scenario_of(cfg, a.target),
    }
}

/// The data-plane address of a next hop, from the fleet roster.
fn address_of(cfg: &AgentConfig, hop: NextHop) -> Option<String> {
    match hop {
        NextHop::Edge => Some(cfg.fleet.edge.data_addr.clone()),
        NextHop::Uav(id) => cfg.fleet.uav(id).map(|u| u.data_addr.clone()),
    }
}

/// Turns what the control plane applied into data-plane settings.
async fn follow_plans(
    cfg: Arc<AgentConfig>,
    mut applied: watch::Receiver<Option<Applied>>,
    upstream: watch::Sender<Upstream>,
    watching: watch::Sender<Option<Watching>>,
) {
    while applied.changed().await.is_ok() {
        let a = applied.borrow_and_update().clone();
        let Some(Applied {
            assignment: a,
            on_station,
        }) = a
        else {
            watching.send_replace(None);
            continue;
        };
        match address_of(&cfg, a.next_hop) {
            Some(addr) => {
                let next = Upstream {
                    addr,
                    hop: a.next_hop,
                };
                upstream.send_if_modified(|u| {
                    let changed = *u != next;
                    *u = next.clone();
                    changed
                });
            }
            None => {
                warn!(next_hop = ?a.next_hop, "next hop is not in the fleet roster; keeping the current one")
            }
        }
        let w = match (a.role, a.level) {
            (Role::Watch, Some(level)) if on_station => Some(Watching {
                target_id: a.target.unwrap_or(0),
                scenario: scenario_for(&cfg, &a),
                level,
            }),
            _ => None,
        };
        watching.send_replace(w);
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
    let cfg = Arc::new(cfg);
    // Static plan from the fleet file, unless plans come over MAVLink.
    let static_watch = (cfg.control.is_none() && cfg.entry.role == Role::Watch).then(|| Watching {
        target_id: cfg.entry.target.unwrap_or(0),
        scenario: scenario_of(&cfg, cfg.entry.target),
        level: cfg
            .entry
            .level
            .unwrap_or(a2uav_common::CompressionLevel::BEST),
    });
    let generates = static_watch.is_some() || cfg.control.is_some();
    if static_watch.is_some() {
        // Fail fast on a bad dataset before announcing readiness.
        open_source(&cfg, &scenario_of(&cfg, cfg.entry.target))?;
    }
    let (watch_tx, watch_rx) = watch::channel(static_watch);
    let (up_tx, up_rx) = watch::channel(Upstream {
        addr: cfg.upstream.clone(),
        hop: cfg.upstream_hop,
    });
    let stats = StatsHandle::default();
    let (tx, rx) = mpsc::channel(uplink::HANDOFF);
    let (stop_tx, stop_rx) = watch::channel(false);
    let ucfg = UplinkConfig {
        deadline_us: cfg.deadline_us,
        flush: cfg.flush,
        tls: cfg.tcp_tls.clone(),
        queue: cfg.queue,
        hopeless_drop: cfg.hopeless_drop,
    };
    let uplink = match (cfg.transport, &cfg.tls) {
        (Transport::Quic, Some(tls)) => tokio::spawn(uplink_quic::run(
            ucfg,
            tls.clone(),
            up_rx,
            rx,
            stop_rx.clone(),
            stats.clone(),
        )),
        _ => tokio::spawn(uplink::run(ucfg, up_rx, rx, stop_rx.clone(), stats.clone())),
    };
    // The routes a child's frames are checked against: the fleet tree, or
    // with plans over MAVLink (the other UAVs' next hops unknown here) the
    // fleet's members, leaving the full check to the edge.
    let routes = || {
        if cfg.control.is_some() {
            Routes::members(cfg.fleet.uavs.iter().map(|u| u.id))
        } else {
            Routes::tree(cfg.fleet.uavs.iter().map(|u| (u.id, u.next_hop)))
                .at(NextHop::Uav(cfg.entry.id))
        }
    };
    if cfg.tcp_tls.is_none() {
        let uplink = if cfg.transport == Transport::Tcp {
            " and uplink are"
        } else {
            " is"
        };
        warn!(listen = %local, "TCP relay listener{uplink} plain TCP: unauthenticated (set `[tcp] tls = true` in the fleet file)");
    }
    let http = match &cfg.http {
        Some(addr) => Some(metrics_listener(addr, &cfg, &stats, &tx, watch_rx.clone()).await?),
        None => None,
    };
    let relay = tokio::spawn(relay::accept(
        listener,
        tx.clone(),
        cfg.limits,
        cfg.tcp_tls.clone().map(|t| (t, routes())),
        stop_rx.clone(),
        stats.clone(),
    ));
    // With a fleet CA the relay also takes QUIC children, on the same port (UDP).
    let relay_quic = match &cfg.tls {
        Some(tls) => {
            let server = tls
                .server_config(&cfg.limits)
                .map_err(|e| RunError::Source(e.to_string()))?;
            let ep = quinn::Endpoint::server(server, local).map_err(|source| RunError::Bind {
                addr: format!("{local} (UDP, QUIC)"),
                source,
            })?;
            Some(tokio::spawn(relay::accept_quic(
                ep,
                tx.clone(),
                cfg.limits,
                routes(),
                stop_rx.clone(),
                stats.clone(),
            )))
        }
        None => None,
    };
    let control = cfg.control.clone().map(|cc| {
        let (applied_tx, applied_rx) = watch::channel(None);
        tokio::spawn(follow_plans(cfg.clone(), applied_rx, up_tx, watch_tx));
        let (stop, st) = (stop_rx.clone(), stats.clone());
        tokio::spawn(async move {
            if let Err(e) = control::run(cc, applied_tx, st, stop).await {
                error!(error = %e, "MAVLink control plane failed");
            }
        })
    });

    let stop_gen = Arc::new(AtomicBool::new(false));
    let generator = generates.then(|| {
        let gcfg = GeneratorConfig {
            uav_id: cfg.entry.id,
            fps: cfg.fps,
            encode_shorter_side: cfg.encode_shorter_side,
            tasks: cfg.tasks,
        };
        let (tx, stop, st, cfg) = (tx.clone(), stop_gen.clone(), stats.clone(), cfg.clone());
        tokio::task::spawn_blocking(move || {
            let mut open = |scenario: &str| match open_source(&cfg, scenario) {
                Ok(s) => Some(s),
                Err(e) => {
                    warn!(error = %e, scenario, "cannot open the frame source");
                    None
                }
            };
            let n = generator::run(&gcfg, &watch_rx, &mut open, &tx, &stop, &st);
            emit(
                "generation_done",
                json!({ "uav": gcfg.uav_id, "generated": n }),
            );
            n
        })
    });
    drop(tx);

    emit(
        "listening",
        json!({ "uav": cfg.entry.id, "data_addr": local.to_string(), "upstream": cfg.upstream,
                "mavlink": cfg.control.as_ref().map(|c| c.endpoint.to_string()) }),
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
    if let Some(c) = control {
        let _ = c.await;
    }
    let mut readers = relay.await.unwrap_or_default();
    if let Some(q) = relay_quic {
        if let Ok(mut more) = q.await {
            readers.spawn(async move { while more.join_next().await.is_some() {} });
        }
    }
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
    if let Some((server, stop)) = http {
        a2uav_common::http::stop(server, stop).await;
    }
    Ok(final_stats)
}

type MetricsServer = (
    tokio::task::JoinHandle<std::io::Result<()>>,
    tokio::sync::oneshot::Sender<()>,
);

/// `/metrics` on `addr`, rendered from the counters, the uplink queue and
/// the current assignment.
async fn metrics_listener(
    addr: &str,
    cfg: &AgentConfig,
    stats: &StatsHandle,
    queue: &mpsc::Sender<crate::uplink::QueuedTask>,
    watching: watch::Receiver<Option<Watching>>,
) -> Result<MetricsServer, RunError> {
    let (listener, at) = a2uav_common::http::bind(addr)
        .await
        .map_err(|source| RunError::Bind {
            addr: addr.to_string(),
            source,
        })?;
    // A weak sender: the page must not keep the uplink queue open.
    let (stats, queue, uav) = (stats.clone(), queue.downgrade(), cfg.entry.id);
    let capacity = (cfg.queue + uplink::HANDOFF) as u64;
    let render: a2uav_common::http::Render = Arc::new(move || {
        let snapshot = stats.snapshot();
        let depth = snapshot.link.queued
            + queue
                .upgrade()
                .map_or(0, |tx| (tx.max_capacity() - tx.capacity()) as u64);
        let watching = watching
            .borrow()
            .as_ref()
            .map(|w| (w.target_id, w.level.get()));
        crate::metrics::render(
            &snapshot,
            uav,
            crate::metrics::Live {
                queue_depth: depth,
                queue_capacity: capacity,
                watching,
            },
        )
    });
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(a2uav_common::http::serve(listener, render, None, async {
        stop_rx.await.ok();
    }));
    emit("metrics_listening", json!({ "uav": uav, "addr": at }));
    info!(uav, addr = %at, "Prometheus metrics at http://{at}/metrics");
    Ok((server, stop_tx))
}
