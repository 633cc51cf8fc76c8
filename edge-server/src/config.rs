//! Edge configuration: `edge.toml`, overridden by flags.

use std::path::{Path, PathBuf};
use std::time::Duration;

use a2uav_common::config::{ConfigError, FieldError, Validate, load_toml};
use a2uav_common::fleet::Fleet;
use a2uav_common::planning::deadline::DeadlineMode;
use a2uav_common::wire::admission::Routes;
use a2uav_common::wire::pki::{FleetTls, Identity};
use a2uav_common::wire::tls::TcpTls;
use a2uav_common::wire::uav_to_edge::Limits;
use clap::Args;
use serde::Deserialize;

/// Settings for `a2uav-edge serve`, from `edge.toml` or flags (flags win).
#[derive(Args, Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServeSettings {
    /// Task listener address (default 0.0.0.0:7000; port 0 picks one).
    #[arg(long)]
    pub listen: Option<String>,
    /// Model TOML (default config/models/efficientnet-lite0.toml).
    #[arg(long, env = "A2UAV_MODEL")]
    pub model: Option<PathBuf>,
    /// Fleet TOML; its `deadline_ms` is Δ unless --deadline-ms is given.
    #[arg(long, env = "A2UAV_FLEET")]
    pub fleet: Option<PathBuf>,
    /// Task deadline Δ in milliseconds.
    #[arg(long)]
    pub deadline_ms: Option<u64>,
    /// Which instant meets the deadline: `arrival` (the paper) or `completion`.
    #[arg(long, value_parser = parse_mode)]
    pub deadline_mode: Option<DeadlineMode>,
    /// Inference worker threads, one ONNX Runtime session each (default 1).
    #[arg(long)]
    pub workers: Option<usize>,
    /// ONNX Runtime intra-op threads per worker (default 0 = all cores).
    #[arg(long)]
    pub intra_threads: Option<usize>,
    /// Largest inference batch (default 8).
    #[arg(long)]
    pub max_batch: Option<usize>,
    /// Tasks buffered between the network and the workers (default 256).
    #[arg(long)]
    pub queue: Option<usize>,
    /// Largest task payload accepted, in bytes (default 4 MiB).
    #[arg(long)]
    pub max_payload: Option<usize>,
    /// Write the JSON report here at shutdown and on SIGUSR1.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Record every task outcome and event in this SQLite file as it
    /// happens; an edge restarted on the same file continues its report
    /// (read it with `a2uav-edge report --db FILE`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// How long open connections may drain after SIGTERM, in ms (default 2000).
    #[arg(long)]
    pub drain_timeout_ms: Option<u64>,
    /// Serve Prometheus metrics at http://ADDR/metrics (e.g. 127.0.0.1:9100;
    /// off unless set). TOML: `http_addr`.
    #[arg(long = "http", value_name = "ADDR")]
    pub http_addr: Option<String>,
}

fn parse_mode(s: &str) -> Result<DeadlineMode, String> {
    match s {
        "arrival" => Ok(DeadlineMode::Arrival),
        "completion" => Ok(DeadlineMode::Completion),
        _ => Err(format!("expected `arrival` or `completion`, got {s:?}")),
    }
}

impl Validate for ServeSettings {
    fn validate(&self) -> Result<(), FieldError> {
        if self.deadline_ms == Some(0) {
            return Err(FieldError::new("deadline_ms", "expected Δ > 0 ms"));
        }
        if self.workers.is_some_and(|w| w == 0 || w > 64) {
            return Err(FieldError::new("workers", "expected 1..=64"));
        }
        if self.max_batch.is_some_and(|b| b == 0 || b > 256) {
            return Err(FieldError::new("max_batch", "expected 1..=256"));
        }
        if self.queue == Some(0) {
            return Err(FieldError::new("queue", "expected at least 1"));
        }
        if self.max_payload.is_some_and(|m| m < 1024) {
            return Err(FieldError::new(
                "max_payload",
                "expected at least 1024 bytes",
            ));
        }
        a2uav_common::http::validate_addr(self.http_addr.as_deref())?;
        Ok(())
    }
}

impl ServeSettings {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let mut s: Self = load_toml(path)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        for p in [&mut s.model, &mut s.fleet, &mut s.report, &mut s.record]
            .into_iter()
            .flatten()
        {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        }
        Ok(s)
    }

    pub fn or(self, f: Self) -> Self {
        Self {
            listen: self.listen.or(f.listen),
            model: self.model.or(f.model),
            fleet: self.fleet.or(f.fleet),
            deadline_ms: self.deadline_ms.or(f.deadline_ms),
            deadline_mode: self.deadline_mode.or(f.deadline_mode),
            workers: self.workers.or(f.workers),
            intra_threads: self.intra_threads.or(f.intra_threads),
            max_batch: self.max_batch.or(f.max_batch),
            queue: self.queue.or(f.queue),
            max_payload: self.max_payload.or(f.max_payload),
            report: self.report.or(f.report),
            record: self.record.or(f.record),
            drain_timeout_ms: self.drain_timeout_ms.or(f.drain_timeout_ms),
            http_addr: self.http_addr.or(f.http_addr),
        }
    }
}

/// A checked serve configuration.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub listen: String,
    pub model: PathBuf,
    pub deadline_us: u64,
    pub deadline_mode: DeadlineMode,
    pub workers: usize,
    pub intra_threads: usize,
    pub max_batch: usize,
    pub queue: usize,
    pub limits: Limits,
    pub report: Option<PathBuf>,
    /// The open mission record (`--record`), opened by [`ServeConfig::open_record`].
    pub record: Option<crate::record::SharedRecord>,
    pub drain: Duration,
    /// The edge's certificate and the fleet CA: also serve QUIC (same port, UDP).
    pub tls: Option<FleetTls>,
    /// TLS on the TCP listener (`[tcp] tls = true` in the fleet file);
    /// `None`: plain TCP, unauthenticated.
    pub tcp_tls: Option<TcpTls>,
    /// The fleet file's tree (UAV → next hop), the routes QUIC peers are
    /// checked against until a plan says otherwise; `None` without a fleet.
    pub fleet_tree: Option<Vec<(u32, a2uav_common::planning::vocabulary::NextHop)>>,
    /// The `/metrics` listener's address (`--http`); `None`: off.
    pub http: Option<String>,
}

/// The state the edge's parts share while it runs, handed to
/// [`crate::serve::run`] by whoever owns it (the orchestrator, which also
/// feeds it from the control plane, or the binary for a plain `serve`).
#[derive(Clone, Debug, Default)]
pub struct Shared {
    /// UAV clock offsets from TIMESYNC (empty without a control plane).
    pub clocks: a2uav_common::mav::timesync::ClockOffsets,
    /// Which hop may carry which origin's frames (QUIC peers are
    /// authenticated); updated by every plan pushed.
    pub routes: Routes,
}

impl Shared {
    /// Fresh handles for `cfg`: no clock offsets yet, the fleet file's routes.
    pub fn for_config(cfg: &ServeConfig) -> Self {
        Self {
            clocks: Default::default(),
            routes: cfg
                .fleet_tree
                .clone()
                .map_or_else(Routes::default, Routes::tree),
        }
    }
}

impl ServeConfig {
    pub fn resolve(s: ServeSettings, default_model: PathBuf) -> Result<Self, anyhow::Error> {
        s.validate()
            .map_err(|e| anyhow::anyhow!("`--{}`: {}", e.field.replace('_', "-"), e.message))?;
        let fleet: Option<Fleet> = match &s.fleet {
            Some(p) => Some(load_toml::<Fleet>(p)?),
            None => None,
        };
        let fleet_deadline = fleet.as_ref().map(|f| f.deadline_ms);
        let (mut tls, mut tcp_tls, mut fleet_tree) = (None, None, None);
        if let (Some(f), Some(path)) = (&fleet, &s.fleet) {
            let certs_err = |e| anyhow::anyhow!("{}: [certs] dir: {e}", path.display());
            if let Some(dir) = f.certs_dir(path) {
                let t = FleetTls::load(&dir, Identity::Edge).map_err(certs_err)?;
                if f.tcp_tls() {
                    tcp_tls = Some(TcpTls::new(&t).map_err(certs_err)?);
                }
                tls = Some(t);
            }
            fleet_tree = Some(f.uavs.iter().map(|u| (u.id, u.next_hop)).collect());
        }
        let deadline_ms = s.deadline_ms.or(fleet_deadline).ok_or_else(|| {
            anyhow::anyhow!(
                "no deadline: pass --deadline-ms, set `deadline_ms` in edge.toml, or give --fleet"
            )
        })?;
        Ok(Self {
            listen: s.listen.unwrap_or_else(|| "0.0.0.0:7000".into()),
            model: s.model.unwrap_or(default_model),
            deadline_us: deadline_ms * 1000,
            deadline_mode: s.deadline_mode.unwrap_or_default(),
            workers: s.workers.unwrap_or(1),
            intra_threads: s.intra_threads.unwrap_or(0),
            max_batch: s.max_batch.unwrap_or(8),
            queue: s.queue.unwrap_or(256),
            limits: Limits {
                max_payload: s.max_payload.unwrap_or(4 << 20),
                ..Limits::default()
            },
            report: s.report,
            record: None,
            drain: Duration::from_millis(s.drain_timeout_ms.unwrap_or(2000)),
            tls,
            tcp_tls,
            fleet_tree,
            http: s.http_addr,
        })
    }

    /// Opens the `--record` database (when set) and records every event
    /// from now on. Call it in the daemon before planning, so the mission's
    /// first `plan` is in the record too.
    pub fn open_record(&mut self, path: Option<&Path>) -> Result<(), crate::record::RecordError> {
        let Some(path) = path else { return Ok(()) };
        let r = crate::record::MissionRecord::open(path, self.deadline_us, self.deadline_mode)?;
        let shared = std::sync::Arc::new(std::sync::Mutex::new(r));
        crate::record::MissionRecord::record_events(&shared);
        self.record = Some(shared);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_metrics_address_is_named_with_its_file() {
        let err = a2uav_common::config::parse_toml::<ServeSettings>(
            Path::new("edge.toml"),
            "http_addr = \"0.0.0.0\"",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            err,
            "edge.toml: field `http_addr`: expected IP:PORT like \"127.0.0.1:9100\", got \"0.0.0.0\""
        );
        let ok = a2uav_common::config::parse_toml::<ServeSettings>(
            Path::new("edge.toml"),
            "http_addr = \"127.0.0.1:9185\"",
        )
        .unwrap();
        assert_eq!(ok.http_addr.as_deref(), Some("127.0.0.1:9185"));
    }
}
