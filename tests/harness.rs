//! Helpers for tests that run the real `a2uav-edge` and `a2uav-agent`
//! binaries on loopback: start a daemon, read its JSON events from stdout,
//! wait for readiness by event (never a fixed sleep), stop it with SIGTERM,
//! and kill whatever is left in `Drop`.
//!
//! The binaries are the ones `cargo test --workspace` builds next to the
//! test executable (`target/<profile>/`).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    missing_debug_implementations
)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .unwrap()
}

/// `../shared/datasets`, or `$A2UAV_DATASETS`.
pub fn datasets() -> PathBuf {
    std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/datasets"))
}

/// A built binary of the workspace.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} not built: run `cargo test --workspace` (it builds every binary)",
        path.display()
    );
    path
}

/// A scratch directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("a2uav-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A running daemon.
pub struct Daemon {
    pub name: String,
    child: Option<Child>,
    events: mpsc::Receiver<Value>,
    seen: Vec<Value>,
    log: PathBuf,
}

impl Daemon {
    /// Starts `bin` with `args`; stderr (the tracing log) goes to `log_dir`.
    pub fn start(
        name: &str,
        bin: &Path,
        args: &[String],
        log_dir: &Path,
        env: &[(&str, String)],
    ) -> Self {
        let log = log_dir.join(format!("{name}.log"));
        let stderr = std::fs::File::create(&log).unwrap();
        let mut cmd = Command::new(bin);
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1");
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", bin.display()));
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Ok(v) = serde_json::from_str::<Value>(&line)
                    && tx.send(v).is_err()
                {
                    break;
                }
            }
        });
        Self {
            name: name.to_owned(),
            child: Some(child),
            events: rx,
            seen: Vec::new(),
            log,
        }
    }

    /// Waits for the first event called `event` (seen before or arriving).
    pub fn wait_event(&mut self, event: &str, timeout: Duration) -> Value {
        if let Some(v) = self.seen.iter().find(|v| v["event"] == event) {
            return v.clone();
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.events.recv_timeout(left) {
                Ok(v) => {
                    self.seen.push(v.clone());
                    if v["event"] == event {
                        return v;
                    }
                }
                Err(_) => panic!(
                    "{}: no `{event}` event within {timeout:?}; log:\n{}",
                    self.name,
                    self.log_text()
                ),
            }
        }
    }

    /// The daemon's log (stderr), preceded by a note if the process has
    /// already exited (a daemon that died at start-up explains a missing
    /// event better than its log alone).
    pub fn log_text(&self) -> String {
        let log = std::fs::read_to_string(&self.log).unwrap_or_default();
        match self.exited() {
            Some(note) => format!("[{} {note}]\n{log}", self.name),
            None => log,
        }
    }

    /// A note if the process has exited (without reaping it, so its status
    /// stays for `terminate`).
    fn exited(&self) -> Option<String> {
        let pid = self.child.as_ref()?.id();
        // /proc/PID/stat's third field: Z once exited and not yet reaped.
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        let state = stat.rsplit(')').next()?.split_whitespace().next()?;
        (state == "Z").then(|| "has exited".to_string())
    }

    /// Sends SIGTERM and waits for the exit (killing after `timeout`).
    pub fn terminate(&mut self, timeout: Duration) -> ExitStatus {
        let child = self.child.as_mut().expect("already stopped");
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(child.id().to_string())
            .status();
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                self.child = None;
                // Collect the remaining events (the reader thread sees EOF).
                while let Ok(v) = self.events.recv_timeout(Duration::from_secs(2)) {
                    self.seen.push(v);
                }
                return status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!(
                    "{} ignored SIGTERM for {timeout:?}; log:\n{}",
                    self.name,
                    self.log_text()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the `n`-th (1-based) event called `event`.
    pub fn wait_nth(&mut self, event: &str, n: usize, timeout: Duration) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(v) = self.seen.iter().filter(|v| v["event"] == event).nth(n - 1) {
                return v.clone();
            }
            let left = deadline.saturating_duration_since(Instant::now());
            match self.events.recv_timeout(left) {
                Ok(v) => self.seen.push(v),
                Err(_) => panic!(
                    "{}: no event `{event}` #{n} within {timeout:?}; log:\n{}",
                    self.name,
                    self.log_text()
                ),
            }
        }
    }

    /// Sends `signal` (e.g. "USR1", "KILL") to the daemon.
    pub fn signal(&self, signal: &str) {
        let child = self.child.as_ref().expect("already stopped");
        let ok = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(child.id().to_string())
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "kill -{signal} {}", self.name);
    }

    /// `kill -9`: no shutdown path runs; reaps the process.
    pub fn kill9(&mut self) {
        let mut child = self.child.take().expect("already stopped");
        let _ = child.kill();
        let _ = child.wait();
    }

    /// Every event seen so far named `event`.
    pub fn events_named(&self, event: &str) -> Vec<Value> {
        self.seen
            .iter()
            .filter(|v| v["event"] == event)
            .cloned()
            .collect()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The environment a daemon needs to find ONNX Runtime and the model.
pub fn model_env() -> Vec<(&'static str, String)> {
    let mut env = Vec::new();
    for k in ["ORT_DYLIB_PATH", "A2UAV_HOME"] {
        if let Ok(v) = std::env::var(k) {
            env.push((k, v));
        }
    }
    env
}

/// Starts an edge on an ephemeral loopback port; returns it and its address.
pub fn start_edge(dir: &TempDir, extra: &[&str]) -> (Daemon, String) {
    let mut args: Vec<String> = vec![
        "serve".into(),
        "--listen".into(),
        "127.0.0.1:0".into(),
        "--model".into(),
        repo()
            .join("config/models/efficientnet-lite0.toml")
            .display()
            .to_string(),
        "--report".into(),
        dir.path("report.json").display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let mut edge = Daemon::start("edge", &bin("a2uav-edge"), &args, &dir.0, &model_env());
    let ev = edge.wait_event("listening", Duration::from_secs(60));
    let addr = ev["data_addr"].as_str().unwrap().to_owned();
    (edge, addr)
}

/// A loopback port free right now (for configs that must name fixed ports),
/// free for TCP and UDP alike, and never handed out twice in one test
/// process.
///
/// It comes from below the kernel's ephemeral range (32768–60999 by
/// default), so no `bind(…:0)` or outgoing `connect()` of a daemon or test
/// can take it between this call and the daemon's own `bind`; a random
/// start keeps parallel test processes apart, and a port some other
/// process holds is skipped.
pub fn free_port() -> u16 {
    use std::collections::BTreeSet;
    use std::sync::Mutex;
    static GIVEN: Mutex<BTreeSet<u16>> = Mutex::new(BTreeSet::new());
    const LOW: u16 = 20_000;
    const SPAN: u16 = 12_000;
    let mut given = GIVEN
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos())
        ^ std::process::id().wrapping_mul(2_654_435_761);
    let start = u16::try_from(seed % u32::from(SPAN)).unwrap_or(0);
    for k in 0..SPAN {
        let port = LOW + (start + k) % SPAN;
        if given.contains(&port) {
            continue;
        }
        let tcp = std::net::TcpListener::bind(("127.0.0.1", port));
        let udp = std::net::UdpSocket::bind(("127.0.0.1", port));
        if tcp.is_ok() && udp.is_ok() {
            given.insert(port);
            return port;
        }
    }
    panic!("no free loopback port in {LOW}..{}", LOW + SPAN);
}

/// A fleet CA in `dir` with certificates for the edge and `uavs` (30
/// days), as `a2uav-edge certs init` and `issue` write them.
pub fn fleet_certs(dir: &Path, uavs: &[u32]) {
    use a2uav_common::wire::pki::{Identity, certs};
    certs::init(dir, 30).unwrap();
    certs::issue(dir, Identity::Edge, 30).unwrap();
    for &id in uavs {
        certs::issue(dir, Identity::Uav(id), 30).unwrap();
    }
}

/// The Python of the setup script's venv (pymavlink, mavsdk for interop tests).
pub fn python() -> PathBuf {
    let home = std::env::var("A2UAV_HOME").map_or_else(
        |_| PathBuf::from(std::env::var("HOME").unwrap_or_default()).join(".cache/a2uav"),
        PathBuf::from,
    );
    let py = home.join("venv/bin/python");
    assert!(
        py.exists(),
        "{} missing: run deploy/setup.sh (it installs pymavlink for the interop tests)",
        py.display()
    );
    py
}

/// One sample of a `/metrics` page, as Prometheus's own parser read it.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub name: String,
    pub labels: std::collections::BTreeMap<String, String>,
    pub value: f64,
}

/// Scrapes `http://addr/metrics` and parses it with the `prometheus_client`
/// OpenMetrics parser (`tests/metrics/scrape.py`); panics with the parser's
/// message if the page is not valid OpenMetrics text.
pub fn scrape(addr: &str) -> Vec<Sample> {
    scrape_page(addr).1
}

/// The metric families (name, type) of `http://addr/metrics`, samples or not.
pub fn scrape_families(addr: &str) -> Vec<(String, String)> {
    scrape_page(addr).0
}

fn scrape_page(addr: &str) -> (Vec<(String, String)>, Vec<Sample>) {
    let out = std::process::Command::new(python())
        .arg(repo().join("tests/metrics/scrape.py"))
        .arg(format!("http://{addr}/metrics"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "scrape of {addr} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let families = lines
        .iter()
        .filter(|v| v.get("name").is_none())
        .map(|v| {
            let s = |k: &str| v[k].as_str().unwrap().to_owned();
            (s("family"), s("type"))
        })
        .collect();
    let samples = lines
        .into_iter()
        .filter(|v| v.get("name").is_some())
        .map(|v| Sample {
            name: v["name"].as_str().unwrap().to_owned(),
            labels: v["labels"]
                .as_object()
                .unwrap()
                .iter()
                .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_owned()))
                .collect(),
            value: v["value"].as_f64().unwrap(),
        })
        .collect();
    (families, samples)
}

/// One HTTP/1.1 request to `addr` (`Connection: close`): the status code
/// and the body; `Content-Length` is the body's unless `headers` set it. A write the server cut short (it answered before reading
/// the whole body) is not an error: the answer is what counts.
pub fn http(
    addr: &str,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(90))).unwrap();
    let mut head = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    // A caller may declare its own length (to test a server's limit).
    if !headers
        .iter()
        .any(|(k, _)| k.eq_ignore_ascii_case("content-length"))
    {
        head += &format!("Content-Length: {}\r\n", body.len());
    }
    for (k, v) in headers {
        head += &format!("{k}: {v}\r\n");
    }
    head += "\r\n";
    let _ = s
        .write_all(head.as_bytes())
        .and_then(|()| s.write_all(body));
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no HTTP status from {addr}{path}: {text:?}"));
    let body = text
        .split_once("\r\n\r\n")
        .map_or(String::new(), |(_, b)| b.to_owned());
    (status, body)
}

/// The value of the sample `name` whose labels include every pair of
/// `labels`; `None` when there is none.
pub fn sample(samples: &[Sample], name: &str, labels: &[(&str, &str)]) -> Option<f64> {
    samples
        .iter()
        .find(|s| {
            s.name == name
                && labels
                    .iter()
                    .all(|(k, v)| s.labels.get(*k).map(String::as_str) == Some(*v))
        })
        .map(|s| s.value)
}
