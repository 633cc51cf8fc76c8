//! `a2uav-edge serve`: the task listener and the inference worker pool.
//!
//! Network side (tokio): one task per connection reads frames, stamps
//! arrival, and queues them. Inference side (OS threads): each worker owns
//! an ONNX Runtime session, takes one job and then whatever else is already
//! waiting (up to `max_batch`), classifies them as one batch, and records
//! the outcomes. The bounded queue between them means a slow model pushes
//! back on the TCP connections instead of growing memory, and the sockets
//! never wait on inference.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use a2uav_common::clock::now_us;
use a2uav_common::events::emit;
use a2uav_common::wire::connection::FrameReader;
use a2uav_common::wire::uav_to_edge::{Limits, TaskHeader, decode};
use serde_json::json;
use tokio::io::AsyncRead;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tracing::{debug, info, warn};

use crate::classifier::{Classifier, ClassifierError, Prepared};
use crate::config::ServeConfig;
use crate::record::{self, SharedRecord};
use crate::report::{Accounting, Outcome, Report};
use a2uav_common::mav::timesync::ClockOffsets;
use a2uav_common::wire::admission::{Refusal, Routes};
use a2uav_common::wire::connection::ReadError;
use a2uav_common::wire::pki::Identity;
use a2uav_common::wire::quic::{OnRefused, QuicFrame, receive};
use a2uav_common::wire::tls::admit;
use a2uav_common::wire::uav_to_edge::FrameError;

/// A task waiting for inference.
#[derive(Debug)]
struct Job {
    header: TaskHeader,
    payload: Vec<u8>,
    arrival_us: u64,
}

/// The tally and, with `--record`, its durable copy. Each change goes to
/// the record first, so whatever a report has counted is already on disk.
#[derive(Debug)]
struct Ledger {
    acc: Mutex<Accounting>,
    record: Option<SharedRecord>,
}

type SharedAccounting = Arc<Ledger>;

impl Ledger {
    fn acc(&self) -> std::sync::MutexGuard<'_, Accounting> {
        self.acc.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Writes to the record (when there is one); a write that fails is
    /// announced (first, then every 1000th) once the record is unlocked.
    fn write(&self, f: impl FnOnce(&mut record::MissionRecord)) {
        let Some(r) = &self.record else { return };
        let (failed, path) = {
            let mut r = record::lock(r);
            f(&mut r);
            // Also what an event's write left pending (the sink cannot emit).
            (r.take_announcement(), r.path().display().to_string())
        };
        if let Some(n) = failed {
            emit(
                "record_write_failed",
                json!({ "path": path, "failed_writes": n }),
            );
        }
    }

    fn outcomes(&self, batch: &[Outcome]) {
        self.write(|r| r.tasks(batch));
        let mut acc = self.acc();
        for o in batch {
            acc.record(o);
        }
    }

    fn inference(&self, size: usize, run_us: u64) {
        self.acc().inference(size, run_us);
    }

    fn bad_connection(&self) {
        self.write(|r| r.refusal(None));
        self.acc().bad_connection();
    }

    fn refused(&self, why: a2uav_common::wire::admission::Refusal) {
        self.write(|r| r.refusal(Some(why)));
        self.acc().refused(why);
    }

    fn report(&self) -> Report {
        self.acc().report()
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Model(#[from] ClassifierError),
    #[error(transparent)]
    Record(#[from] record::RecordError),
}

/// Something that wants a report now (SIGUSR1 in the binary).
pub type ReportRequests = mpsc::Receiver<()>;

/// Serves until `shutdown` resolves, then drains and returns the report.
pub async fn run(
    cfg: ServeConfig,
    shared: crate::config::Shared,
    shutdown: impl Future<Output = ()>,
    mut report_requests: ReportRequests,
) -> Result<Report, ServeError> {
    let mut acc = Accounting::new(cfg.deadline_us, cfg.deadline_mode);
    if let Some(tree) = &cfg.fleet_tree {
        acc.keep_uavs(tree.iter().map(|(uav, _)| *uav));
    }
    if let Some(r) = &cfg.record {
        // A restarted edge continues the report of the runs before it.
        let (tasks, run, path) = {
            let r = record::lock(r);
            (
                r.replay_into(&mut acc)?,
                r.run(),
                r.path().display().to_string(),
            )
        };
        // Emitted with the record unlocked: the event goes into it too.
        if run > 1 {
            emit(
                "record_resumed",
                json!({ "path": path, "run": run, "tasks": tasks }),
            );
        }
    }
    let accounting: SharedAccounting = Arc::new(Ledger {
        acc: Mutex::new(acc),
        record: cfg.record.clone(),
    });
    let (job_tx, job_rx) = mpsc::channel::<Job>(cfg.queue);
    let job_rx = Arc::new(Mutex::new(job_rx));

    // Load every session before accepting a task: a bad model fails here.
    let mut workers = Vec::new();
    let intra_threads = intra_threads_for(cfg.intra_threads, cfg.workers, available_cores());
    info!(
        workers = cfg.workers,
        intra_threads,
        max_batch = cfg.max_batch,
        "inference workers"
    );
    let (ready_tx, mut ready_rx) = mpsc::channel::<Result<(), ClassifierError>>(cfg.workers);
    for i in 0..cfg.workers {
        let (rx, acc, ready, model) = (
            job_rx.clone(),
            accounting.clone(),
            ready_tx.clone(),
            cfg.model.clone(),
        );
        let (threads, max_batch) = (intra_threads, cfg.max_batch);
        let handle = std::thread::Builder::new()
            .name(format!("infer-{i}"))
            .spawn(move || worker(&model, threads, max_batch, &rx, &acc, &ready))
            .map_err(|e| ServeError::Bind {
                addr: "inference thread".into(),
                source: e,
            })?;
        workers.push(handle);
    }
    drop(ready_tx);
    for _ in 0..cfg.workers {
        if let Some(r) = ready_rx.recv().await {
            r?;
        }
    }

    let listener = TcpListener::bind(&cfg.listen)
        .await
        .map_err(|source| ServeError::Bind {
            addr: cfg.listen.clone(),
            source,
        })?;
    let local = listener.local_addr().map_err(|source| ServeError::Bind {
        addr: cfg.listen.clone(),
        source,
    })?;
    // With a fleet CA, QUIC on the same port (UDP) feeds the same workers.
    let quic = match &cfg.tls {
        Some(tls) => {
            let server = tls
                .server_config(&cfg.limits)
                .map_err(|e| ServeError::Bind {
                    addr: format!("{local} (QUIC)"),
                    source: std::io::Error::other(e.to_string()),
                })?;
            let ep = quinn::Endpoint::server(server, local).map_err(|source| ServeError::Bind {
                addr: format!("{local} (UDP, QUIC)"),
                source,
            })?;
            Some(ep)
        }
        None => None,
    };
    let (qframes_tx, qframes_rx) = mpsc::channel::<QuicFrame>(64);
    let quic_jobs = tokio::spawn(quic_frames(
        qframes_rx,
        cfg.limits,
        shared.clocks.clone(),
        job_tx.clone(),
        accounting.clone(),
    ));
    let refused: OnRefused = {
        let acc = accounting.clone();
        Arc::new(move |why| acc.refused(why))
    };
    let http = match &cfg.http {
        Some(addr) => Some(metrics_listener(addr, &accounting, &job_tx, &cfg, &shared).await?),
        None => None,
    };
    accounting.write(record::MissionRecord::serving);
    emit(
        "listening",
        json!({ "data_addr": local.to_string(), "quic": quic.is_some(), "tls": cfg.tcp_tls.is_some() }),
    );
    info!(listen = %local, model = %cfg.model.display(), workers = cfg.workers, tls = cfg.tcp_tls.is_some(), "edge ready");
    if cfg.tcp_tls.is_none() {
        warn!(listen = %local, "TCP task listener is plain TCP: unauthenticated, anyone who reaches it can send tasks (set `[tcp] tls = true` in the fleet file)");
    }
    a2uav_common::daemon::notify_ready();

    let (stop_tx, stop_rx) = watch::channel(false);
    let mut conns = JoinSet::new();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            r = listener.accept() => match r {
                Ok((stream, peer)) => {
                    let _ = stream.set_nodelay(true);
                    let (limits, clocks, jobs, acc, stop) = (cfg.limits, shared.clocks.clone(), job_tx.clone(), accounting.clone(), stop_rx.clone());
                    match &cfg.tcp_tls {
                        None => {
                            conns.spawn(connection(stream, peer, None, limits, clocks, jobs, acc, stop));
                        }
                        Some(tls) => {
                            let (tls, routes) = (tls.clone(), shared.routes.clone());
                            conns.spawn(async move {
                                match tls.accept(stream).await {
                                    Ok((s, id)) => {
                                        connection(s, peer, Some((id, routes)), limits, clocks, jobs, acc, stop).await;
                                    }
                                    Err(r) => {
                                        warn!(%peer, why = %r.why, error = %r.detail, "TLS connection refused");
                                        acc.refused(r.why);
                                    }
                                }
                            });
                        }
                    }
                }
                Err(e) => warn!(error = %e, "accept failed"),
            },
            Some(incoming) = accept_quic(quic.as_ref()) => {
                conns.spawn(receive(incoming, cfg.limits, shared.routes.clone(), qframes_tx.clone(), refused.clone()));
            }
            Some(()) = report_requests.recv() => {
                let r = accounting.report();
                eprint!("{}", r.table());
                write_report(cfg.report.as_ref(), &r);
                if let Ok(v) = serde_json::to_value(&r) {
                    a2uav_common::events::emit("report_snapshot", v);
                }
            }
            () = &mut shutdown => break,
        }
        while conns.try_join_next().is_some() {}
    }
    a2uav_common::daemon::notify_stopping();
    drop(listener);
    if let Some(ep) = &quic {
        // No new connections; streams in flight may still finish.
        ep.set_server_config(None);
    }
    // Let open connections finish the frames in flight, then close them.
    let drain = async { while conns.join_next().await.is_some() {} };
    if tokio::time::timeout(cfg.drain, drain).await.is_err() {
        let _ = stop_tx.send(true);
        if let Some(ep) = &quic {
            ep.close(0u32.into(), b"shutting down");
        }
        while conns.join_next().await.is_some() {}
    }
    drop(qframes_tx);
    if let Some(ep) = &quic {
        ep.close(0u32.into(), b"shutting down");
    }
    let _ = quic_jobs.await;
    drop(job_tx);
    // Workers finish every queued job, then see the closed queue and exit.
    tokio::task::spawn_blocking(move || {
        for w in workers {
            let _ = w.join();
        }
    })
    .await
    .ok();
    let report = accounting.report();
    write_report(cfg.report.as_ref(), &report);
    // Up to here a scrape still saw the tally grow; now it is final.
    if let Some((server, stop, sampler)) = http {
        // The dashboard's streams end with its sampler, so the listener's
        // graceful stop does not wait on an open page.
        if let Some(s) = sampler {
            s.abort();
            let _ = s.await;
        }
        a2uav_common::http::stop(server, stop).await;
    }
    Ok(report)
}

type MetricsServer = (
    tokio::task::JoinHandle<std::io::Result<()>>,
    tokio::sync::oneshot::Sender<()>,
    Option<tokio::task::JoinHandle<()>>,
);

/// `/metrics` on `addr`, rendered from the tally and the job queue.
async fn metrics_listener(
    addr: &str,
    accounting: &SharedAccounting,
    jobs: &mpsc::Sender<Job>,
    cfg: &ServeConfig,
    shared: &crate::config::Shared,
) -> Result<MetricsServer, ServeError> {
    let (listener, at) =
        a2uav_common::http::bind(addr)
            .await
            .map_err(|source| ServeError::Bind {
                addr: addr.to_string(),
                source,
            })?;
    // A weak sender: the page must not keep the queue open at shutdown.
    let (acc, queue, workers) = (accounting.clone(), jobs.downgrade(), cfg.workers as u64);
    let fleet = shared.fleet.clone();
    let capacity = jobs.max_capacity() as u64;
    let render: a2uav_common::http::Render = Arc::new(move || {
        let depth = queue
            .upgrade()
            .map_or(0, |tx| (tx.max_capacity() - tx.capacity()) as u64);
        // Taken before the tally's lock, which the workers wait on.
        let fleet = fleet
            .as_ref()
            .map(crate::control::snapshot)
            .unwrap_or_default();
        crate::metrics::render(
            &acc.acc(),
            crate::metrics::Live {
                queue_depth: depth,
                queue_capacity: capacity,
                workers,
                fleet,
            },
        )
    });
    let (routes, sampler) = match shared.dashboard.clone() {
        Some(live) => {
            let (r, s) = dashboard(live, accounting, cfg, shared);
            (Some(r), Some(s))
        }
        None => (None, None),
    };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(a2uav_common::http::serve(listener, render, routes, async {
        stop_rx.await.ok();
    }));
    emit("metrics_listening", json!({ "addr": at }));
    info!(addr = %at, "Prometheus metrics at http://{at}/metrics, dashboard at http://{at}/");
    if cfg.http_token.is_none() {
        info!("the dashboard is read-only (no http_token_file)");
    }
    Ok((server, stop_tx, sampler))
}

/// The dashboard's routes, and the task that samples the tally into its
/// view once a second and renders the state document that `/api/state`
/// and the event streams hand out (aborted when the edge stops, which
/// ends the streams).
fn dashboard(
    live: crate::dashboard::Live,
    accounting: &SharedAccounting,
    cfg: &ServeConfig,
    shared: &crate::config::Shared,
) -> (axum::Router, tokio::task::JoinHandle<()>) {
    use crate::dashboard::routes::{
        Context, MAX_STREAMS, MAX_STREAMS_PER_PEER, StreamSlots, router,
    };
    let (tx, rx) = watch::channel::<Arc<str>>(Arc::from("{}"));
    let ctx = Context {
        live: live.clone(),
        fleet: shared.fleet.clone(),
        operator: shared.operator.clone(),
        token: cfg.http_token.as_ref().map(|t| t.0.clone()),
        states: rx,
        streams: StreamSlots::new(MAX_STREAMS, MAX_STREAMS_PER_PEER),
        waits: (
            crate::dashboard::routes::QUEUE_WAIT,
            crate::operator::ANSWER_TIMEOUT,
        ),
    };
    let (acc, sampler) = (Arc::downgrade(accounting), ctx.clone());
    let started = std::time::Instant::now();
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(std::time::Duration::from_secs(1));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tick.tick().await;
            let Some(acc) = acc.upgrade() else { break };
            let tally = crate::dashboard::Tally::of(&acc.acc());
            drop(acc);
            live.sample(started.elapsed().as_secs_f64(), tally);
            // Once a second however many pages ask: requests cannot make
            // the edge render more.
            tx.send_replace(Arc::from(sampler.render()));
        }
    });
    (router(ctx), task)
}

fn write_report(path: Option<&PathBuf>, report: &Report) {
    let Some(path) = path else { return };
    let text = serde_json::to_string_pretty(report).unwrap_or_default();
    let tmp = path.with_extension("json.tmp");
    if let Err(e) = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, path)) {
        warn!(path = %path.display(), error = %e, "cannot write report");
    }
}

/// A decoded task as a job, its creation time moved onto the edge clock
/// (it was stamped on the UAV's).
fn job(
    mut task: a2uav_common::wire::uav_to_edge::Task,
    arrival_us: u64,
    clocks: &ClockOffsets,
) -> Job {
    task.header.created_us = clocks.to_edge_us(task.header.origin_uav, task.header.created_us);
    Job {
        header: task.header,
        payload: task.payload,
        arrival_us,
    }
}

async fn accept_quic(ep: Option<&quinn::Endpoint>) -> Option<quinn::Incoming> {
    match ep {
        Some(e) => e.accept().await,
        None => std::future::pending().await,
    }
}

/// Frames that came over QUIC (checked by `quic::receive`) become jobs.
async fn quic_frames(
    mut frames: mpsc::Receiver<QuicFrame>,
    limits: Limits,
    clocks: ClockOffsets,
    jobs: mpsc::Sender<Job>,
    accounting: SharedAccounting,
) {
    while let Some(f) = frames.recv().await {
        let arrival_us = now_us();
        match decode(&f.frame, &limits) {
            Ok(task) => {
                if jobs.send(job(task, arrival_us, &clocks)).await.is_err() {
                    return;
                }
            }
            Err(e) => {
                warn!(peer = %f.peer, error = %e, "undecodable QUIC frame");
                accounting.bad_connection();
            }
        }
    }
}

/// Who sent it: the certificate's identity over TLS, `-` on plain TCP.
fn who(authenticated: &Option<(Identity, Routes)>) -> String {
    authenticated
        .as_ref()
        .map_or_else(|| "-".into(), |(id, _)| id.to_string())
}

/// A connection closed for a bad frame: over TLS a refusal by reason (as
/// QUIC counts them), on plain TCP a bad connection.
fn bad_frame(
    accounting: &SharedAccounting,
    authenticated: &Option<(Identity, Routes)>,
    why: Option<Refusal>,
) {
    match (authenticated, why) {
        (Some(_), Some(why)) => accounting.refused(why),
        _ => accounting.bad_connection(),
    }
}

/// One UAV's TCP connection (plain, or TLS with the peer's identity and the
/// routes its frames are checked against).
#[allow(clippy::too_many_arguments)]
async fn connection<S: AsyncRead + Unpin>(
    stream: S,
    peer: SocketAddr,
    authenticated: Option<(Identity, Routes)>,
    limits: Limits,
    clocks: ClockOffsets,
    jobs: mpsc::Sender<Job>,
    accounting: SharedAccounting,
    mut stop: watch::Receiver<bool>,
) {
    match &authenticated {
        Some((id, _)) => info!(%peer, identity = %id, "UAV connected (TLS)"),
        None => info!(%peer, "UAV connected"),
    }
    let mut reader = FrameReader::new(stream, limits);
    loop {
        let next = tokio::select! {
            r = reader.next_frame() => r,
            _ = stop.changed() => return,
        };
        match next {
            Ok(Some(frame)) => {
                let arrival_us = now_us();
                if let Some((id, routes)) = &authenticated {
                    if let Err(r) = admit(routes, *id, &frame) {
                        warn!(%peer, identity = %id, why = %r.why, error = %r.detail, "frame refused; closing connection");
                        accounting.refused(r.why);
                        return;
                    }
                }
                match decode(&frame, &limits) {
                    Ok(task) => {
                        debug!(%peer, origin = task.header.origin_uav, id = task.header.task_id, "task");
                        if jobs.send(job(task, arrival_us, &clocks)).await.is_err() {
                            return;
                        }
                    }
                    Err(e) => {
                        warn!(%peer, identity = %who(&authenticated), error = %e, "malformed task frame; closing connection");
                        bad_frame(&accounting, &authenticated, Some(Refusal::Malformed));
                        return;
                    }
                }
            }
            Ok(None) => {
                info!(%peer, "UAV disconnected");
                return;
            }
            Err(e) => {
                warn!(%peer, identity = %who(&authenticated), error = %e, "closing connection");
                let why = match &e {
                    ReadError::Frame(
                        FrameError::PayloadTooLarge { .. } | FrameError::ScenarioTooLong { .. },
                    ) => Some(Refusal::TooLong),
                    ReadError::Frame(_) | ReadError::TruncatedFrame { .. } => {
                        Some(Refusal::Malformed)
                    }
                    ReadError::Io(_) => None,
                };
                bad_frame(&accounting, &authenticated, why);
                return;
            }
        }
    }
}

/// Cores this process may run on.
fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
}

/// ONNX Runtime intra-op threads per worker: the configured number, or for
/// 0 the cores shared out among the workers (at least one each). Set
/// explicitly rather than left to ONNX Runtime, whose default of every core
/// per session multiplies the threads with the workers. Preprocessing runs
/// on the rayon pool (one thread per core) beside them: the two stages take
/// turns on the cores rather than each having its own, which is what lets
/// the next batch's decoding fill the gaps of this batch's inference.
fn intra_threads_for(configured: usize, workers: usize, cores: usize) -> usize {
    if configured > 0 {
        configured
    } else {
        (cores / workers.max(1)).max(1)
    }
}

/// Takes one job (waiting for it) and then whatever else is already queued,
/// up to `max_batch`: the batch grows with the arrival rate and never waits
/// to fill, so batching adds no latency of its own. `None` once the queue is
/// closed and empty.
fn take_batch(jobs: &Arc<Mutex<mpsc::Receiver<Job>>>, max_batch: usize) -> Option<Vec<Job>> {
    let mut rx = jobs.lock().unwrap_or_else(PoisonError::into_inner);
    let mut batch = vec![rx.blocking_recv()?];
    while batch.len() < max_batch {
        match rx.try_recv() {
            Ok(j) => batch.push(j),
            Err(_) => break,
        }
    }
    Some(batch)
}

/// One inference worker: two stages on two threads that hand over one
/// prepared batch at a time. The first takes a batch off the queue and decodes and
/// preprocesses it (on the rayon pool); the second runs the session and
/// records the outcomes. So the next batch's preprocessing overlaps this
/// batch's inference, and at most one prepared batch waits.
/// (A panic in the second stage loses the batches then in the pipeline
/// uncounted, as a panic in the single-stage worker lost its batch.)
fn worker(
    model: &std::path::Path,
    intra_threads: usize,
    max_batch: usize,
    jobs: &Arc<Mutex<mpsc::Receiver<Job>>>,
    accounting: &SharedAccounting,
    ready: &mpsc::Sender<Result<(), ClassifierError>>,
) {
    let mut clf = match Classifier::load(model, intra_threads) {
        Ok(c) => c,
        Err(e) => {
            let _ = ready.blocking_send(Err(e));
            return;
        }
    };
    let spec = clf.spec().clone();
    // A rendezvous: the first stage hands over a batch only when the second
    // takes it, so while one batch is inferred exactly one more is being
    // (or has been) prepared, and no other batch is held back from the
    // other workers.
    let (prepared_tx, prepared_rx) = std::sync::mpsc::sync_channel::<(Vec<Job>, Prepared)>(0);
    let (buffer_tx, buffer_rx) = std::sync::mpsc::channel::<Vec<f32>>();
    std::thread::scope(|scope| {
        let prepare = std::thread::Builder::new()
            .name("preprocess".into())
            .spawn_scoped(scope, move || {
                while let Some(batch) = take_batch(jobs, max_batch) {
                    let mut prepared =
                        Prepared::with_buffer(buffer_rx.try_recv().unwrap_or_default());
                    let payloads: Vec<&[u8]> = batch.iter().map(|j| j.payload.as_slice()).collect();
                    prepared.fill(&spec, &payloads);
                    if prepared_tx.send((batch, prepared)).is_err() {
                        return;
                    }
                }
            });
        // Ready only once both stages run: a worker that cannot start its
        // first stage fails the edge's start, like a model that cannot load.
        if let Err(e) = prepare {
            let _ = ready.blocking_send(Err(ClassifierError::Run(format!(
                "cannot start the preprocessing thread: {e}"
            ))));
            return;
        }
        let _ = ready.blocking_send(Ok(()));
        for (batch, prepared) in prepared_rx {
            infer(&mut clf, batch, prepared, accounting);
            let _ = buffer_tx.send(clf.take_scratch());
        }
    });
}

/// The second stage: classifies a prepared batch and records its outcomes.
fn infer(clf: &mut Classifier, batch: Vec<Job>, prepared: Prepared, accounting: &SharedAccounting) {
    let started = std::time::Instant::now();
    let preds = clf.classify_prepared(prepared);
    let run_us = u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX);
    let completion_us = now_us();
    // After the completion stamp: a scrape holding the tally's lock must
    // not add to the tasks' latency.
    accounting.inference(batch.len(), run_us);
    // A failed batch counts every task in it as undecodable.
    let predicted: Vec<Option<u16>> = match preds {
            Ok(preds) => batch
                .iter()
                .zip(preds)
                .map(|(job, pred)| match pred {
                    Ok(p) => Some(p.class),
                    Err(e) => {
                        warn!(origin = job.header.origin_uav, id = job.header.task_id, error = %e, "undecodable task");
                        None
                    }
                })
                .collect(),
            Err(e) => {
                warn!(error = %e, batch = batch.len(), "inference failed; tasks counted as undecodable");
                vec![None; batch.len()]
            }
        };
    let outcomes: Vec<Outcome> = batch
        .iter()
        .zip(predicted)
        .map(|(job, predicted)| Outcome {
            origin_uav: job.header.origin_uav,
            task_id: job.header.task_id,
            target_id: job.header.target_id,
            created_us: job.header.created_us,
            arrival_us: job.arrival_us,
            completion_us,
            predicted,
            ground_truth: job.header.ground_truth,
        })
        .collect();
    accounting.outcomes(&outcomes);
}

#[cfg(test)]
mod tests {
    use super::*;
    use a2uav_common::CompressionLevel;

    fn job(id: u64) -> Job {
        Job {
            header: TaskHeader {
                task_id: id,
                origin_uav: 1,
                target_id: 1,
                level: CompressionLevel::new(10).unwrap(),
                created_us: 0,
                scenario: "all".into(),
                ground_truth: None,
            },
            payload: Vec::new(),
            arrival_us: 0,
        }
    }

    #[test]
    fn a_batch_takes_what_waits_up_to_its_bound_and_never_waits_to_fill() {
        let (tx, rx) = mpsc::channel(16);
        let rx = Arc::new(Mutex::new(rx));
        for i in 0..5 {
            tx.try_send(job(i)).unwrap();
        }
        let ids = |b: Vec<Job>| b.iter().map(|j| j.header.task_id).collect::<Vec<_>>();
        assert_eq!(ids(take_batch(&rx, 3).unwrap()), [0, 1, 2]);
        // Two wait, the bound is 3: the batch is the two, with no waiting
        // for a third (the sender is still open).
        assert_eq!(ids(take_batch(&rx, 3).unwrap()), [3, 4]);
        tx.try_send(job(5)).unwrap();
        drop(tx);
        assert_eq!(ids(take_batch(&rx, 3).unwrap()), [5]);
        assert!(take_batch(&rx, 3).is_none(), "closed and empty");
    }

    #[test]
    fn intra_threads_share_the_cores_among_workers_unless_configured() {
        assert_eq!(intra_threads_for(0, 1, 8), 8);
        assert_eq!(intra_threads_for(0, 2, 8), 4);
        assert_eq!(intra_threads_for(0, 3, 2), 1, "never zero");
        assert_eq!(intra_threads_for(3, 2, 8), 3, "configured wins");
    }
}
