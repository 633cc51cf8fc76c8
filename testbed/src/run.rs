//! Runs a fleet inside the emulated network: checks everything first,
//! builds the namespaces and links, starts the real `a2uav-edge` and
//! `a2uav-agent` binaries in them, applies the schedule while the
//! watchers stream, stops the fleet, and removes the network again (also
//! when the run fails or is interrupted: [`Network`] tears down on drop).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use a2uav_common::fleet::{CertsSection, Fleet, Transport};
use a2uav_common::planning::formation::Formation;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use anyhow::{Context, bail};
use serde::Serialize;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::Notify;
use tracing::{info, warn};

use crate::phases::{Phase, Task, phases};
use crate::schedule::{Schedule, Setting, Timeline};
use crate::topology::{Node, Topology};

/// The edge's task queue in the testbed (see where it is passed).
const EDGE_QUEUE: usize = 8192;

/// Whether the watchers' levels follow the links.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Control {
    /// The plan's levels for the whole run.
    Open,
    /// The edge's level controller adjusts them (`serve --mission
    /// --closed-loop`; needs `--mission`).
    Closed,
}

/// What a run needs (the CLI's flags, resolved).
#[derive(Clone, Debug)]
pub struct Args {
    pub fleet: PathBuf,
    /// Plan this mission and steer the fleet over MAVLink (`serve
    /// --mission`); `None`: the fleet file's static tree.
    pub mission: Option<PathBuf>,
    /// The Q table `serve --mission` plans with.
    pub qtable: Option<PathBuf>,
    pub schedule: PathBuf,
    pub control: Control,
    pub transport: Transport,
    pub tasks: u64,
    pub out: PathBuf,
    pub bin_dir: PathBuf,
    pub edge_config: PathBuf,
    pub agent_config: PathBuf,
    pub hopeless_drop: bool,
    /// TCP congestion control in the namespaces.
    pub tcp_cc: String,
}

/// What the run did: written to `OUT/testbed.json`.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub transport: Transport,
    pub tcp_cc: String,
    pub control: Control,
    pub hopeless_drop: bool,
    pub tasks_per_watcher: u64,
    /// Links at the start.
    pub initial: BTreeMap<u32, Applied>,
    /// Schedule changes as applied: seconds after streaming began.
    pub applied: Vec<(f64, u32, Applied)>,
    /// The run cut at the schedule's step times ([`crate::phases`]).
    pub phases: Vec<Phase>,
    /// The formation the edge planned and pushed (`--mission`).
    pub formation: Option<Value>,
    /// The edge's `level_changed` events (closed loop), each with
    /// `at_s`, seconds after streaming began.
    pub level_changes: Vec<Value>,
    /// Each agent's final stats event.
    pub agents: BTreeMap<u32, Value>,
    /// The edge's report (`OUT/report.json`).
    pub report: Value,
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct Applied {
    pub rate_bytes_per_s: f64,
    pub loss: f64,
}

impl From<Setting> for Applied {
    fn from(s: Setting) -> Self {
        Self {
            rate_bytes_per_s: s.rate_bytes_per_s,
            loss: s.loss,
        }
    }
}

/// Refuses to start without root, the tools, or network namespaces.
fn preflight(bin_dir: &Path) -> anyhow::Result<()> {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let euid = status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .unwrap_or("");
    if euid != "0" {
        bail!(
            "a2uav-testbed needs root: it creates network namespaces, veth links, tc qdiscs and nftables rules (run it with sudo)"
        );
    }
    for (tool, package) in [("ip", "iproute2"), ("tc", "iproute2"), ("nft", "nftables")] {
        let found = std::env::var_os("PATH")
            .map(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
            .unwrap_or(false);
        if !found {
            bail!("`{tool}` not found on PATH: install it (apt-get install {package})");
        }
    }
    for b in ["a2uav-edge", "a2uav-agent"] {
        if !bin_dir.join(b).is_file() {
            bail!(
                "{} not found: build the daemons first (cargo build --release -p a2uav-edge -p a2uav-agent) or pass --bin-dir",
                bin_dir.join(b).display()
            );
        }
    }
    let probe = format!("a2tb-probe-{}", std::process::id());
    let out = std::process::Command::new("ip")
        .args(["netns", "add", &probe])
        .output()
        .context("cannot run `ip`")?;
    if !out.status.success() {
        bail!(
            "cannot create a network namespace (`ip netns add`): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let _ = std::process::Command::new("ip")
        .args(["netns", "del", &probe])
        .status();
    Ok(())
}

/// The network; removed when dropped.
struct Network {
    topo: Topology,
}

impl Network {
    fn build(topo: Topology) -> anyhow::Result<Self> {
        // Never tear down what another run built: refuse before owning it.
        let out = std::process::Command::new("ip")
            .args(["netns", "list"])
            .output()
            .context("cannot run `ip netns list`")?;
        let listed = String::from_utf8_lossy(&out.stdout).into_owned();
        for n in topo.nodes() {
            let name = topo.netns(n);
            if listed
                .lines()
                .any(|l| l.split_whitespace().next() == Some(name.as_str()))
            {
                bail!(
                    "network namespace {name} exists already (another testbed run?); remove it with `ip netns del {name}`"
                );
            }
        }
        let n = Self { topo };
        for c in n.topo.setup() {
            run_cmd(&c, None)?;
        }
        Ok(n)
    }

    fn set(&self, settings: &BTreeMap<u32, Setting>) -> anyhow::Result<()> {
        for (&c, &s) in settings {
            run_cmd(&self.topo.shape(c, s), None)?;
        }
        let loss: BTreeMap<u32, f64> = settings.iter().map(|(&c, s)| (c, s.loss)).collect();
        for p in self.topo.parents() {
            let rules = self.topo.loss_ruleset(p, &loss);
            let ns = self.topo.netns(p);
            run_cmd(
                &["ip", "netns", "exec", &ns, "nft", "-f", "-"].map(String::from),
                Some(&rules),
            )?;
        }
        Ok(())
    }
}

impl Drop for Network {
    fn drop(&mut self) {
        for c in self.topo.teardown() {
            if let Err(e) = run_cmd(&c, None) {
                warn!(error = %e, "cleanup");
            }
        }
        info!("network namespaces removed");
    }
}

fn run_cmd(c: &[String], stdin: Option<&str>) -> anyhow::Result<()> {
    use std::io::Write;
    let mut p = std::process::Command::new(&c[0]);
    p.args(&c[1..])
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = p.spawn().with_context(|| format!("cannot run {}", c[0]))?;
    if let (Some(text), Some(mut w)) = (stdin, child.stdin.take()) {
        w.write_all(text.as_bytes())?;
    }
    let out = child.wait_with_output()?;
    if !out.status.success() {
        bail!(
            "`{}` failed: {}",
            c.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

/// A daemon in a namespace, its stdout events collected.
struct Daemon {
    name: String,
    child: Child,
    events: Arc<Mutex<Vec<Value>>>,
    seen: Arc<Notify>,
    /// The reader reached the end of the daemon's stdout.
    eof: Arc<std::sync::atomic::AtomicBool>,
}

impl Daemon {
    fn spawn(
        name: &str,
        ns: &str,
        bin: &Path,
        args: &[String],
        out: &Path,
    ) -> anyhow::Result<Self> {
        let log = std::fs::File::create(out.join(format!("{name}.log")))?;
        let mut child = Command::new("ip")
            .args(["netns", "exec", ns])
            .arg(bin)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(log)
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("cannot start {name}"))?;
        let events = Arc::new(Mutex::new(Vec::new()));
        let seen = Arc::new(Notify::new());
        let stdout = child.stdout.take().context("no stdout")?;
        let mut file = std::fs::File::create(out.join(format!("{name}.out")))?;
        let (ev, n) = (events.clone(), seen.clone());
        let eof = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let done = eof.clone();
        tokio::spawn(async move {
            use std::io::Write;
            let mut lines = BufReader::new(stdout).lines();
            while let Ok(Some(l)) = lines.next_line().await {
                let _ = writeln!(file, "{l}");
                if let Ok(mut v) = serde_json::from_str::<Value>(&l) {
                    if let Value::Object(m) = &mut v {
                        m.insert("_rx_us".into(), a2uav_common::clock::now_us().into());
                    }
                    ev.lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .push(v);
                    n.notify_waiters();
                }
            }
            done.store(true, std::sync::atomic::Ordering::SeqCst);
            n.notify_waiters();
        });
        Ok(Self {
            name: name.to_owned(),
            child,
            events,
            seen,
            eof,
        })
    }

    fn all(&self, event: &str) -> Vec<Value> {
        self.events
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .iter()
            .filter(|v| v["event"] == event)
            .cloned()
            .collect()
    }

    fn find(&self, event: &str) -> Option<Value> {
        self.all(event).into_iter().next()
    }

    /// Waits for `event`; fails when the daemon exits or `within` passes.
    async fn wait(&mut self, event: &str, within: Duration) -> anyhow::Result<Value> {
        let until = tokio::time::Instant::now() + within;
        loop {
            let notified = self.seen.notified();
            // Read before searching: once it is set, every line is in.
            let ended = self.eof.load(std::sync::atomic::Ordering::SeqCst);
            if let Some(v) = self.find(event) {
                return Ok(v);
            }
            if ended {
                // Everything it wrote has been read.
                let st = self.child.try_wait()?.map(|s| s.to_string());
                bail!(
                    "{} closed its output ({}) before `{event}`; see its .log",
                    self.name,
                    st.unwrap_or_else(|| "still running".into())
                );
            }
            tokio::select! {
                () = notified => {}
                () = tokio::time::sleep_until(until) => bail!("{}: no `{event}` within {within:?}", self.name),
                // Exit without a final line: checked on the next turn.
                () = tokio::time::sleep(Duration::from_millis(200)) => {}
            }
        }
    }

    async fn terminate(&mut self) {
        if let Some(pid) = self.child.id() {
            let _ = Command::new("kill")
                .args(["-TERM", &pid.to_string()])
                .status()
                .await;
        }
    }

    async fn exit(&mut self, within: Duration) {
        if tokio::time::timeout(within, self.child.wait())
            .await
            .is_err()
        {
            warn!(daemon = %self.name, "did not stop after SIGTERM; killing it");
            let _ = self.child.kill().await;
        }
    }
}

/// The fleet file the daemons get: node addresses in place of the
/// original ones, every UAV on `transport`, the certificate folder
/// absolute.
fn testbed_fleet(
    fleet: &Fleet,
    fleet_path: &Path,
    transport: Transport,
    certs: Option<PathBuf>,
) -> Fleet {
    let mut f = fleet.clone();
    f.edge.data_addr = format!("{}:7000", Topology::node_addr(Node::Edge));
    for u in &mut f.uavs {
        u.data_addr = format!("{}:7100", Topology::node_addr(Node::Uav(u.id)));
        u.transport = transport;
    }
    // Made absolute: the copy is written into the run folder, where a
    // relative folder would be read beside the copy instead.
    let dir = certs
        .or_else(|| fleet.certs_dir(fleet_path))
        .map(|d| std::path::absolute(&d).unwrap_or(d));
    f.quic = None;
    f.certs = dir.map(|dir| CertsSection { dir });
    if let Some(m) = f.mavlink.as_mut() {
        m.edge = format!("{}:14550", Topology::control_addr());
        if let Some(k) = m.signing_key_file.as_mut() {
            if k.is_relative() {
                *k = fleet_path.parent().unwrap_or(Path::new(".")).join(&*k);
            }
        }
    }
    f
}

/// The data tree of a formation: each active UAV → its next hop.
fn tree_of(f: &Formation) -> BTreeMap<u32, Node> {
    f.uavs
        .iter()
        .filter(|u| u.role != Role::Idle)
        .filter_map(|u| {
            Some((
                u.id,
                match u.next_hop? {
                    NextHop::Edge => Node::Edge,
                    NextHop::Uav(j) => Node::Uav(j),
                },
            ))
        })
        .collect()
}

/// Every task outcome in the edge's mission record; with `completion`,
/// a task's time is its end of inference instead of its arrival.
fn read_tasks(record: &Path, completion: bool) -> anyhow::Result<Vec<Task>> {
    let db =
        rusqlite::Connection::open_with_flags(record, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .with_context(|| format!("cannot open the edge's record {}", record.display()))?;
    let mut q = db.prepare(
        "SELECT created_us, arrival_us, completion_us, predicted, ground_truth FROM tasks",
    )?;
    let rows = q.query_map([], |r| {
        let (c, a, e): (i64, i64, i64) = (r.get(0)?, r.get(1)?, r.get(2)?);
        let (p, g): (Option<i64>, Option<i64>) = (r.get(3)?, r.get(4)?);
        Ok(Task {
            created_us: c.max(0) as u64,
            arrival_us: if completion { e } else { a }.max(0) as u64,
            correct: p.zip(g).map(|(p, g)| p == g),
        })
    })?;
    Ok(rows.collect::<Result<_, _>>()?)
}

/// Runs one testbed mission (see the crate doc).
pub async fn run(a: Args) -> anyhow::Result<Summary> {
    // Every check before anything is built.
    if a.control == Control::Closed && a.mission.is_none() {
        bail!(
            "--control closed needs --mission: the level controller runs in the edge's `serve --mission` (a fleet planned and steered over MAVLink), e.g. --fleet config/fleet-mavlink.toml --mission config/mission-loopback.toml --qtable Q"
        );
    }
    let schedule = Schedule::load(&a.schedule)?;
    let fleet: Fleet = a2uav_common::config::load_toml(&a.fleet)?;
    match (&a.mission, fleet.mavlink.is_some()) {
        (None, true) => bail!(
            "{}: has [mavlink]; without --mission the testbed runs fleets whose tree is the fleet file's (next_hop of each UAV), such as config/fleet-loopback.toml",
            a.fleet.display()
        ),
        (Some(_), false) => bail!(
            "{}: --mission needs a fleet with [mavlink] (its plan comes over MAVLink), such as config/fleet-mavlink.toml",
            a.fleet.display()
        ),
        _ => {}
    }
    // Every value and link id checked before anything runs; with a
    // mission the links are checked again against the planned tree.
    let fleet_ids: Vec<u32> = fleet.uavs.iter().map(|u| u.id).collect();
    schedule.resolve(&a.schedule, &fleet_ids)?;
    let planned = match &a.mission {
        Some(m) => {
            let q = a.qtable.as_ref().context(
                "--mission needs --qtable FILE (a2uav-edge analyze … --out FILE makes one)",
            )?;
            if !q.is_file() {
                bail!(
                    "--qtable {}: no such file (a2uav-edge analyze … --out FILE makes one)",
                    q.display()
                );
            }
            Some((m.clone(), q.clone()))
        }
        None => None,
    };
    let edge_bin = a.bin_dir.join("a2uav-edge");
    // Static: the fleet file's tree. Planned: the tree `a2uav-edge plan`
    // makes of the mission (the edge's `serve --mission` plans the same,
    // which is checked once it has).
    let (links, idle, formation) = match &planned {
        None => {
            let links: BTreeMap<u32, Node> = fleet
                .uavs
                .iter()
                .map(|u| {
                    (
                        u.id,
                        match u.next_hop {
                            NextHop::Edge => Node::Edge,
                            NextHop::Uav(j) => Node::Uav(j),
                        },
                    )
                })
                .collect();
            (links, Vec::new(), None)
        }
        Some((m, q)) => {
            preflight(&a.bin_dir)?;
            std::fs::create_dir_all(&a.out)
                .with_context(|| format!("cannot create {}", a.out.display()))?;
            let plan = a.out.join("plan.json");
            let st = std::process::Command::new(&edge_bin)
                .args(["plan", "--mission"])
                .arg(m)
                .arg("--qtable")
                .arg(q)
                .arg("--out")
                .arg(&plan)
                .stdout(Stdio::null())
                .status()
                .context("cannot run a2uav-edge plan")?;
            if !st.success() {
                bail!("a2uav-edge plan --mission {} failed", m.display());
            }
            let f: Formation = serde_json::from_str(&std::fs::read_to_string(&plan)?)
                .with_context(|| format!("{}: not a formation", plan.display()))?;
            let links = tree_of(&f);
            let idle: Vec<u32> = fleet
                .uavs
                .iter()
                .map(|u| u.id)
                .filter(|id| {
                    !links.contains_key(id) && !links.values().any(|p| *p == Node::Uav(*id))
                })
                .collect();
            (links, idle, Some(f))
        }
    };
    let ids: Vec<u32> = links.keys().copied().collect();
    let timeline: Timeline = schedule.resolve(&a.schedule, &ids)?;
    if planned.is_none() {
        preflight(&a.bin_dir)?;
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let out = std::fs::canonicalize(&a.out)?;

    // Certificates for QUIC (and TLS on TCP when the fleet asks for it
    // without a folder of its own).
    let needs_certs = a.transport == Transport::Quic || fleet.tcp_tls();
    let has_certs = fleet
        .certs_dir(&a.fleet)
        .is_some_and(|d| d.join("ca.pem").is_file());
    let certs = if needs_certs && !has_certs {
        let dir = out.join("certs");
        if !dir.join("ca.pem").exists() {
            let mut cmds = vec![vec!["certs".to_string(), "init".into()]];
            cmds.extend(
                fleet
                    .uavs
                    .iter()
                    .map(|u| vec!["certs".into(), "issue".into(), u.id.to_string()]),
            );
            for c in cmds {
                let st = std::process::Command::new(&edge_bin)
                    .args(&c)
                    .arg("--dir")
                    .arg(&dir)
                    .stdout(Stdio::null())
                    .status()?;
                if !st.success() {
                    bail!("a2uav-edge {} failed", c.join(" "));
                }
            }
        }
        Some(dir)
    } else {
        None
    };
    let tb_fleet = testbed_fleet(&fleet, &a.fleet, a.transport, certs);
    let fleet_file = out.join("fleet.toml");
    std::fs::write(&fleet_file, toml::to_string(&tb_fleet)?)?;

    let tag = std::process::id().to_string();
    let topo = Topology::new(&tag, links.clone()).with_tcp_cc(&a.tcp_cc);
    let topo = if planned.is_some() {
        topo.with_control(idle)
    } else {
        topo
    };
    let net = Network::build(topo.clone())?;
    net.set(&timeline.initial)?;
    info!(
        nodes = topo.nodes().len(),
        links = topo.links.len(),
        "network up"
    );

    let report = out.join("report.json");
    let record = out.join("mission.sqlite");
    for ext in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(out.join(format!("mission.sqlite{ext}")));
    }
    let mut edge_args: Vec<String> = vec![
        "serve".into(),
        "--config".into(),
        a.edge_config.display().to_string(),
        "--fleet".into(),
        fleet_file.display().to_string(),
        "--listen".into(),
        tb_fleet.edge.data_addr.clone(),
        "--report".into(),
        report.display().to_string(),
        "--record".into(),
        record.display().to_string(),
        // Deep enough that the edge's inference backlog never pushes back
        // on the network: the testbed measures the links and the loop, and
        // in arrival mode (the paper's Δ) a task's fate is fixed when it
        // arrives. How fast the edge classifies is docs/benchmarks.md's
        // business; it drains the backlog before it reports.
        "--queue".into(),
        EDGE_QUEUE.to_string(),
    ];
    if let Some((m, q)) = &planned {
        edge_args.extend([
            "--mission".into(),
            m.display().to_string(),
            "--qtable".into(),
            q.display().to_string(),
            "--control-socket".into(),
            "none".into(),
            // The network is the planned tree: no repair may move it.
            "--on-loss".into(),
            "none".into(),
            "--wait-fleet-s".into(),
            "60".into(),
        ]);
        if a.control == Control::Closed {
            edge_args.push("--closed-loop".into());
        }
    }
    let mut edge = Daemon::spawn("edge", &topo.netns(Node::Edge), &edge_bin, &edge_args, &out)?;
    edge.wait("listening", Duration::from_secs(120)).await?;
    let mut agents = BTreeMap::new();
    for u in &tb_fleet.uavs {
        let mut args = vec![
            "--config".to_string(),
            a.agent_config.display().to_string(),
            "--id".into(),
            u.id.to_string(),
            "--fleet".into(),
            fleet_file.display().to_string(),
            "--hopeless-drop".into(),
            a.hopeless_drop.to_string(),
        ];
        match &planned {
            // Any UAV may be planned as a watcher.
            Some((m, _)) => args.extend([
                "--mission".into(),
                m.display().to_string(),
                "--tasks".into(),
                a.tasks.to_string(),
            ]),
            None if u.role == Role::Watch => {
                args.extend(["--tasks".into(), a.tasks.to_string()]);
            }
            None => {}
        }
        let mut d = Daemon::spawn(
            &format!("uav{}", u.id),
            &topo.netns(Node::Uav(u.id)),
            &a.bin_dir.join("a2uav-agent"),
            &args,
            &out,
        )?;
        d.wait("listening", Duration::from_secs(30)).await?;
        agents.insert(u.id, (u.role, d));
    }
    let watchers: Vec<u32> = match &formation {
        Some(f) => f
            .uavs
            .iter()
            .filter(|u| u.role == Role::Watch)
            .map(|u| u.id)
            .collect(),
        None => agents
            .iter()
            .filter(|(_, (r, _))| *r == Role::Watch)
            .map(|(&id, _)| id)
            .collect(),
    };
    let mut pushed = None;
    if formation.is_some() {
        let plan = edge.wait("plan", Duration::from_secs(120)).await?;
        let f: Formation = serde_json::from_value(plan["formation"].clone())
            .context("the edge's plan event carries no formation")?;
        if tree_of(&f) != links {
            bail!(
                "the edge planned another tree ({:?}) than the testbed built from `a2uav-edge plan` ({links:?}): did a UAV miss the edge's wait for the fleet? see edge.log",
                tree_of(&f)
            );
        }
        edge.wait("plan_pushed", Duration::from_secs(60)).await?;
        for id in &watchers {
            let d = &mut agents
                .get_mut(id)
                .context("a planned watcher has no agent")?
                .1;
            d.wait("on_station", Duration::from_secs(120)).await?;
        }
        pushed = Some(plan["formation"].clone());
    }
    let t0 = Instant::now();
    let t0_us = a2uav_common::clock::now_us();
    info!("fleet streaming; applying the schedule");

    // The schedule, applied while the watchers stream.
    let mut applied = Vec::new();
    let mut now_set = timeline.initial.clone();
    let mut changes = timeline.changes.iter().peekable();
    let fps = 24.0;
    let budget = Duration::from_secs_f64(
        a.tasks as f64 / fps + timeline.changes.last().map_or(0.0, |c| c.0) + 120.0,
    );
    for id in &watchers {
        loop {
            let next_at = changes.peek().map(|c| t0 + Duration::from_secs_f64(c.0));
            let d = &mut agents.get_mut(id).expect("watcher").1;
            let wait = match next_at {
                Some(at) => at.saturating_duration_since(Instant::now()),
                None => budget.saturating_sub(t0.elapsed()),
            };
            match tokio::time::timeout(wait, d.wait("generation_done", budget)).await {
                Ok(r) => {
                    r?;
                    break;
                }
                Err(_) if next_at.is_some() => {
                    // Apply every change due now.
                    let t = t0.elapsed().as_secs_f64();
                    let mut batch = BTreeMap::new();
                    while let Some(c) = changes.next_if(|c| c.0 <= t + 1e-3) {
                        batch.insert(c.1, c.2);
                        applied.push((t, c.1, Applied::from(c.2)));
                    }
                    now_set.extend(batch);
                    net.set(&now_set)?;
                    info!(t, "schedule step applied");
                }
                Err(_) => bail!("watcher UAV {id} did not finish within {budget:?}"),
            }
        }
    }
    let end_s = t0.elapsed().as_secs_f64();
    // All at once, as the demo does, then the edge.
    for (_, d) in agents.values_mut() {
        d.terminate().await;
    }
    let mut finals = BTreeMap::new();
    for (&id, (_, d)) in &mut agents {
        d.exit(Duration::from_secs(15)).await;
        if let Ok(v) = d.wait("stats", Duration::from_secs(2)).await {
            finals.insert(id, v["stats"].clone());
        }
    }
    edge.terminate().await;
    // It classifies what it queued before it writes its report.
    edge.exit(Duration::from_secs(600)).await;
    drop(net);
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(&report)
            .with_context(|| format!("the edge wrote no {}", report.display()))?,
    )?;
    let mode = report["deadline_mode"]
        .as_str()
        .unwrap_or("arrival")
        .to_owned();
    let tasks = read_tasks(&record, mode == "completion")?;
    let mut bounds: Vec<f64> = timeline.changes.iter().map(|c| c.0).collect();
    bounds.dedup();
    let since =
        |v: &Value| v["_rx_us"].as_u64().unwrap_or(t0_us).saturating_sub(t0_us) as f64 / 1e6;
    let level_changes: Vec<Value> = edge
        .all("level_changed")
        .into_iter()
        .map(|mut v| {
            let at = since(&v);
            if let Value::Object(m) = &mut v {
                m.remove("_rx_us");
                m.insert("at_s".into(), at.into());
            }
            v
        })
        .collect();
    let change_times: Vec<f64> = level_changes
        .iter()
        .filter_map(|v| v["at_s"].as_f64())
        .collect();
    let s = Summary {
        tcp_cc: a.tcp_cc.clone(),
        transport: a.transport,
        control: a.control,
        hopeless_drop: a.hopeless_drop,
        tasks_per_watcher: a.tasks,
        initial: timeline
            .initial
            .iter()
            .map(|(&k, &v)| (k, Applied::from(v)))
            .collect(),
        applied,
        formation: pushed,
        level_changes,
        phases: phases(
            &tasks,
            &change_times,
            t0_us,
            &bounds,
            end_s,
            tb_fleet.deadline_ms * 1000,
        ),
        agents: finals,
        report,
    };
    std::fs::write(out.join("testbed.json"), serde_json::to_string_pretty(&s)?)?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_testbed_fleet_uses_node_addresses_and_one_transport() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/fleet-loopback.toml");
        let f: Fleet = a2uav_common::config::load_toml(&path).unwrap();
        let t = testbed_fleet(&f, &path, Transport::Quic, Some("/tmp/c".into()));
        assert_eq!(t.edge.data_addr, "10.79.0.1:7000");
        let addrs: Vec<(&str, Transport)> = t
            .uavs
            .iter()
            .map(|u| (u.data_addr.as_str(), u.transport))
            .collect();
        assert_eq!(
            addrs,
            [
                ("10.78.0.1:7100", Transport::Quic),
                ("10.78.0.2:7100", Transport::Quic),
                ("10.78.0.3:7100", Transport::Quic),
                ("10.78.0.4:7100", Transport::Quic)
            ]
        );
        assert_eq!(t.certs.as_ref().unwrap().dir, PathBuf::from("/tmp/c"));
        // What the daemons read back validates.
        let text = toml::to_string(&t).unwrap();
        let back: Fleet = a2uav_common::config::parse_toml(Path::new("fleet.toml"), &text).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn the_fleets_own_relative_certificate_folder_is_made_absolute() {
        // `config/fleet-mavlink.toml` says `[certs] dir = "certs"`; given
        // by a relative path, the copy must still point at config/certs.
        let path = Path::new("../config/fleet-mavlink.toml");
        let f: Fleet = a2uav_common::config::load_toml(path).unwrap();
        let t = testbed_fleet(&f, path, Transport::Tcp, None);
        let dir = &t.certs.as_ref().unwrap().dir;
        assert!(dir.is_absolute(), "{}", dir.display());
        assert_eq!(*dir, std::path::absolute("../config/certs").unwrap());
    }
}
