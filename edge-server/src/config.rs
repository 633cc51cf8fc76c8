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
    /// ONNX Runtime intra-op threads per worker (default 0 = the cores
    /// shared out among the workers, at least one each).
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
    /// File holding the token that allows the dashboard's write actions
    /// (`POST /api/mission` with `Authorization: Bearer TOKEN`): at least
    /// 16 characters, mode 0600. Without it the dashboard is read-only.
    /// TOML: `http_token_file`.
    #[arg(long, value_name = "FILE")]
    pub http_token_file: Option<PathBuf>,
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
        if self.http_token_file.is_some() && self.http_addr.is_none() {
            return Err(FieldError::new(
                "http_token_file",
                "needs http_addr: without an HTTP listener there is no dashboard to write through",
            ));
        }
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
            http_token_file: self.http_token_file.or(f.http_token_file),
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
    /// The dashboard's write token (`http_token_file`); `None`: read-only.
    pub http_token: Option<Token>,
}

/// A secret that `Debug` does not print.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(pub String);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(…)")
    }
}

/// Shortest write token accepted.
pub const MIN_TOKEN_LEN: usize = 16;

/// Reads the dashboard's write token from `path`: one line, at least
/// [`MIN_TOKEN_LEN`] characters, in a file only its owner can read.
pub fn read_token(path: &Path) -> Result<Token, String> {
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(format!(
            "{}: mode {mode:o} lets others read the token; run `chmod 600 {}`",
            path.display(),
            path.display()
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let token = text.trim();
    if token.len() < MIN_TOKEN_LEN || token.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(format!(
            "{}: expected one token of at least {MIN_TOKEN_LEN} characters without spaces (e.g. `openssl rand -hex 24`), got {} characters",
            path.display(),
            token.chars().count()
        ));
    }
    Ok(Token(token.to_string()))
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
    /// The dashboard's view, hearing every event from the moment these
    /// handles are made (`None` without `--http`).
    pub dashboard: Option<crate::dashboard::Live>,
    /// The control plane's fleet state (a mission only).
    pub fleet: Option<crate::control::FleetState>,
    /// Where operator commands go (a mission only): the dashboard's writes
    /// join the control socket's.
    pub operator: Option<tokio::sync::mpsc::Sender<crate::operator::Request>>,
}

impl Shared {
    /// Fresh handles for `cfg`: no clock offsets yet, the fleet file's
    /// routes, and the dashboard's view when `--http` is set.
    pub fn for_config(cfg: &ServeConfig) -> Self {
        Self {
            clocks: Default::default(),
            routes: cfg
                .fleet_tree
                .clone()
                .map_or_else(Routes::default, Routes::tree),
            dashboard: cfg
                .http
                .as_ref()
                .map(|_| crate::dashboard::Live::start(cfg.deadline_us as f64 / 1000.0)),
            fleet: None,
            operator: None,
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
            http_token: match &s.http_token_file {
                Some(p) => {
                    Some(read_token(p).map_err(|e| anyhow::anyhow!("`http_token_file`: {e}"))?)
                }
                None => None,
            },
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

    fn token_file(dir: &Path, text: &str, mode: u32) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let p = dir.join(format!("token-{mode:o}-{}", text.len()));
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p
    }

    #[test]
    fn a_write_token_must_be_private_long_and_one_word() {
        let dir = std::env::temp_dir().join(format!("a2uav-token-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = token_file(&dir, "0123456789abcdef0123\n", 0o600);
        assert_eq!(
            read_token(&good).unwrap(),
            Token("0123456789abcdef0123".into())
        );
        assert_eq!(format!("{:?}", read_token(&good).unwrap()), "Token(…)");
        let open = token_file(&dir, "0123456789abcdef0123", 0o644);
        let e = read_token(&open).unwrap_err();
        let want = format!(
            "mode 644 lets others read the token; run `chmod 600 {}`",
            open.display()
        );
        assert!(e.ends_with(&want), "{e}");
        let short = token_file(&dir, "abc", 0o600);
        let e = read_token(&short).unwrap_err();
        assert!(
            e.contains("expected one token of at least 16 characters"),
            "{e}"
        );
        assert!(e.ends_with("got 3 characters"), "{e}");
        let two = token_file(&dir, "0123456789 abcdef0123", 0o600);
        assert!(read_token(&two).unwrap_err().contains("without spaces"));
        let missing = dir.join("nope");
        assert!(
            read_token(&missing)
                .unwrap_err()
                .starts_with(&missing.display().to_string())
        );
        // Named by its setting when the edge resolves its configuration.
        let settings = ServeSettings {
            deadline_ms: Some(500),
            http_addr: Some("127.0.0.1:0".into()),
            http_token_file: Some(short),
            ..Default::default()
        };
        let e = ServeConfig::resolve(settings, PathBuf::from("m.toml")).unwrap_err();
        assert!(e.to_string().starts_with("`http_token_file`: "), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        let err = a2uav_common::config::parse_toml::<ServeSettings>(
            Path::new("edge.toml"),
            "http_token_file = \"/etc/a2uav/dashboard.token\"",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            err,
            "edge.toml: field `http_token_file`: needs http_addr: without an HTTP listener there is no dashboard to write through"
        );
    }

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
