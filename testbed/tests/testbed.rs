//! The testbed binary end to end: refusals before anything is built, a
//! small real run inside network namespaces (as root), and teardown on
//! SIGINT. The run is kept small (a few seconds of streaming) because CI
//! runs it on two cores.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .unwrap()
}

fn testbed() -> Command {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_a2uav-testbed"));
    let mut c = Command::new(&exe);
    c.current_dir(repo())
        .arg("--bin-dir")
        .arg(exe.parent().unwrap());
    c
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("a2tb-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Root, `ip`, `tc`, `nft` and the daemons: what a real run needs. Prints
/// why a test is skipped otherwise.
fn can_run() -> bool {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let root = status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|l| l.split_whitespace().nth(1))
        == Some("0");
    let tools = ["ip", "tc", "nft"].iter().all(|t| {
        Command::new(t)
            .arg("-V")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok()
    });
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_a2uav-testbed"));
    let daemons = ["a2uav-edge", "a2uav-agent"]
        .iter()
        .all(|b| exe.parent().unwrap().join(b).is_file());
    let model = std::env::var_os("ORT_DYLIB_PATH").is_some();
    if !(root && tools && daemons && model) {
        // CI (`.ci/run` sets A2UAV_REQUIRE_TESTBED) runs as root with
        // everything installed: a skip there would hide a broken setup.
        assert!(
            std::env::var_os("A2UAV_REQUIRE_TESTBED").is_none(),
            "CI must run the testbed: root {root}, ip/tc/nft {tools}, daemons {daemons}, ORT_DYLIB_PATH {model}"
        );
        eprintln!(
            "skipped: the testbed needs root ({root}), ip/tc/nft ({tools}), the built daemons ({daemons}) and ORT_DYLIB_PATH ({model})"
        );
        return false;
    }
    true
}

/// The namespaces of the run whose process id is `pid`.
fn namespaces_of(pid: u32) -> Vec<String> {
    let out = Command::new("ip").args(["netns", "list"]).output().unwrap();
    let prefix = format!("a2tb{pid}-");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| n.starts_with(&prefix))
        .map(String::from)
        .collect()
}

/// Runs `c` to the end: its process id and what it wrote.
fn output(c: &mut Command) -> (u32, Output) {
    let child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    (pid, child.wait_with_output().unwrap())
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_schedule_naming_an_unknown_link_is_refused_before_anything_starts() {
    let dir = out_dir("unknown-link");
    let sched = write(
        &dir,
        "bad.toml",
        "[[step]]\nat_s = 0\nlink = \"all\"\nrate_bytes_per_s = 2500000\n[[step]]\nat_s = 5\nlink = 9\nloss = 0.1\n",
    );
    let run = dir.join("run");
    let (pid, o) = output(
        testbed()
            .args(["--fleet", "config/fleet-loopback.toml", "--schedule"])
            .arg(&sched)
            .arg("--out")
            .arg(&run),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!(
            "{}: field `step[1].link`: expected \"all\" or the id of a UAV with a next hop (1, 2, 3, 4), got 9",
            sched.display()
        )),
        "{}",
        stderr(&o)
    );
    // Nothing was built: no output folder, no namespaces.
    assert!(!run.exists());
    assert!(namespaces_of(pid).is_empty());
}

#[test]
fn a_negative_rate_and_a_loss_outside_0_1_are_refused() {
    let dir = out_dir("bad-values");
    for (text, want) in [
        (
            "[[step]]\nat_s = 0\nlink = 1\nrate_bytes_per_s = -600000\n",
            "field `step[0].rate_bytes_per_s`: expected a rate >= 1000 bytes/s, got -600000",
        ),
        (
            "[[step]]\nat_s = 0\nlink = \"all\"\nloss = 1.2\n",
            "field `step[0].loss`: expected a loss in [0, 1], got 1.2",
        ),
    ] {
        let sched = write(&dir, "bad.toml", text);
        let o = testbed()
            .args(["--fleet", "config/fleet-loopback.toml", "--schedule"])
            .arg(&sched)
            .arg("--out")
            .arg(dir.join("run"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(stderr(&o).contains(want), "{}", stderr(&o));
        assert!(!dir.join("run").exists());
    }
}

/// Runs the testbed with `args` on the steady schedule; its stderr.
fn refused(args: &[&str]) -> String {
    let run = out_dir("refused").join("run");
    let o = testbed()
        .args(["--schedule", "config/schedules/steady.toml", "--out"])
        .arg(&run)
        .args(args)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(!run.exists(), "nothing may be built before the refusal");
    stderr(&o)
}

#[test]
fn closed_loop_without_a_mission_is_refused() {
    let e = refused(&[
        "--fleet",
        "config/fleet-loopback.toml",
        "--control",
        "closed",
    ]);
    assert!(
        e.contains("--control closed needs --mission: the level controller runs in the edge's `serve --mission`"),
        "{e}"
    );
}

#[test]
fn a_mission_needs_a_mavlink_fleet_and_an_existing_q_table() {
    let e = refused(&[
        "--fleet",
        "config/fleet-loopback.toml",
        "--mission",
        "config/mission-loopback.toml",
        "--qtable",
        "config/mission-loopback.toml",
    ]);
    assert!(
        e.contains("config/fleet-loopback.toml: --mission needs a fleet with [mavlink]"),
        "{e}"
    );
    let e = refused(&[
        "--fleet",
        "config/fleet-mavlink.toml",
        "--mission",
        "config/mission-loopback.toml",
        "--qtable",
        "no/such/q.json",
    ]);
    assert!(e.contains("--qtable no/such/q.json: no such file"), "{e}");
    // And a MAVLink fleet without --mission has no tree to build.
    let e = refused(&["--fleet", "config/fleet-mavlink.toml"]);
    assert!(e.contains("has [mavlink]; without --mission"), "{e}");
}

#[test]
fn without_root_it_refuses_with_a_clear_message() {
    // setpriv (util-linux) drops to nobody; skip where it is missing or
    // where this test is not root to begin with.
    if Command::new("setpriv").arg("--version").output().is_err() {
        assert!(
            std::env::var_os("A2UAV_REQUIRE_TESTBED").is_none(),
            "CI must run this: setpriv (util-linux) is missing"
        );
        eprintln!("skipped: no setpriv");
        return;
    }
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_a2uav-testbed"));
    let dir = std::env::temp_dir().join(format!("a2tb-test-nonroot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Everything the refusal reads must be readable by nobody.
    let fleet = dir.join("fleet.toml");
    std::fs::copy(repo().join("config/fleet-loopback.toml"), &fleet).unwrap();
    let sched = dir.join("steady.toml");
    std::fs::copy(repo().join("config/schedules/steady.toml"), &sched).unwrap();
    let bin = dir.join("a2uav-testbed");
    std::fs::copy(&exe, &bin).unwrap();
    for p in [&dir, &fleet, &sched, &bin] {
        let _ = Command::new("chmod").arg("a+rx").arg(p).status();
    }
    let o = Command::new("setpriv")
        .args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "--inh-caps=-all",
        ])
        .arg(&bin)
        .arg("--fleet")
        .arg(&fleet)
        .arg("--schedule")
        .arg(&sched)
        .arg("--out")
        .arg(dir.join("run"))
        .current_dir(&dir)
        .output()
        .unwrap();
    if o.status.code() == Some(127) || stderr(&o).contains("setpriv:") {
        assert!(
            std::env::var_os("A2UAV_REQUIRE_TESTBED").is_none(),
            "CI must run this: setpriv could not drop privileges: {}",
            stderr(&o)
        );
        eprintln!("skipped: setpriv could not drop privileges: {}", stderr(&o));
        return;
    }
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("a2uav-testbed needs root"),
        "{}",
        stderr(&o)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_small_fleet_runs_through_a_schedule_and_leaves_no_namespaces() {
    if !can_run() {
        return;
    }
    let dir = out_dir("run");
    // Link 2 (relay 2 → edge) slows to 1 MB/s and loses 5 % one second in.
    let sched = write(
        &dir,
        "sched.toml",
        "[[step]]\nat_s = 0\nlink = \"all\"\nrate_bytes_per_s = 2500000\nloss = 0\n[[step]]\nat_s = 1\nlink = 2\nrate_bytes_per_s = 1000000\nloss = 0.05\n",
    );
    let run = dir.join("run");
    let (pid, o) = output(
        testbed()
            .args(["--fleet", "config/fleet-loopback.toml", "--schedule"])
            .arg(&sched)
            .args(["--tasks", "72", "--out"])
            .arg(&run),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(namespaces_of(pid).is_empty(), "{:?}", namespaces_of(pid));

    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("testbed.json")).unwrap()).unwrap();
    // The step was applied once streaming ran for a second.
    let applied = s["applied"].as_array().unwrap();
    assert_eq!(applied.len(), 1, "{s:#}");
    assert!(applied[0][0].as_f64().unwrap() >= 1.0);
    assert_eq!(applied[0][1], 2);
    assert_eq!(applied[0][2]["rate_bytes_per_s"], 1_000_000.0);
    assert_eq!(applied[0][2]["loss"], 0.05);
    // Every agent reported its stats; each watcher generated its tasks.
    let agents = s["agents"].as_object().unwrap();
    assert_eq!(agents.len(), 4, "{s:#}");
    for w in ["3", "4"] {
        assert_eq!(agents[w]["generated"], 72, "{s:#}");
    }
    // The relays metered what their trunks carried.
    for r in ["1", "2"] {
        assert!(
            agents[r]["link"]["goodput_bytes_per_s"].as_f64().unwrap() > 0.0,
            "{s:#}"
        );
    }
    // The edge classified tasks of both targets, through the namespaces.
    let report = &s["report"];
    for t in ["1", "2"] {
        assert!(
            report["per_target"][t]["delivered"].as_u64().unwrap() > 0,
            "{report:#}"
        );
    }
    let edge_fleet = std::fs::read_to_string(run.join("fleet.toml")).unwrap();
    assert!(edge_fleet.contains("10.79.0.1:7000"), "{edge_fleet}");
}

/// Starts a long run, sends SIGINT once its log shows `line`, and checks
/// that it exits 130 with every namespace removed.
fn interrupt_after(name: &str, line: &str) {
    let dir = out_dir(name);
    let run = dir.join("run");
    let mut child = testbed()
        .args([
            "--fleet",
            "config/fleet-loopback.toml",
            "--schedule",
            "config/schedules/steady.toml",
            "--tasks",
            "100000",
            "--out",
        ])
        .arg(&run)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    // Wait for the line in the log, not for a time.
    let err = child.stderr.take().unwrap();
    let mut lines = BufReader::new(err).lines();
    let mut log = String::new();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let l = lines
            .next()
            .expect("testbed exited before the line")
            .unwrap();
        log.push_str(&l);
        log.push('\n');
        if l.contains(line) {
            break;
        }
        assert!(Instant::now() < deadline, "{log}");
    }
    // The network is up (so its removal below means something).
    assert!(!namespaces_of(pid).is_empty(), "{log}");
    Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .unwrap();
    for l in lines {
        log.push_str(&l.unwrap());
        log.push('\n');
    }
    let st = child.wait().unwrap();
    assert_eq!(st.code(), Some(130), "{log}");
    assert!(log.contains("network namespaces removed"), "{log}");
    assert!(namespaces_of(pid).is_empty(), "{:?}", namespaces_of(pid));
}

#[test]
fn sigint_after_the_network_is_up_removes_it() {
    if !can_run() {
        return;
    }
    interrupt_after("sigint", "fleet streaming");
}

#[test]
fn sigint_while_the_network_is_being_set_up_removes_it() {
    if !can_run() {
        return;
    }
    // Logged right after the namespaces, links and rules are in place,
    // before the first daemon starts.
    interrupt_after("sigint-early", "network up");
}

/// A real Q table for the loopback mission's two scenarios (A²-TA on the
/// shared images, five levels: what the closed loop chooses among).
fn loopback_q(dir: &Path) -> PathBuf {
    let q = dir.join("q.json");
    let datasets = std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/datasets"));
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_a2uav-testbed"));
    let o = Command::new(exe.parent().unwrap().join("a2uav-edge"))
        .current_dir(repo())
        .args(["analyze", "--dataset"])
        .arg(datasets.join("imagenet-sample"))
        .args([
            "--scenarios",
            "config/scenarios.toml",
            "--scenario",
            "maritime",
            "--scenario",
            "wildlife",
            "--levels",
            "10,40,70,90,100",
            "--out",
        ])
        .arg(&q)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    q
}

#[test]
fn closed_loop_lowers_a_level_when_the_links_are_cut_and_the_watcher_applies_it() {
    if !can_run() {
        return;
    }
    let dir = out_dir("closed");
    let q = loopback_q(&dir);
    // Every link from 2.5 MB/s to 150 kB/s two seconds in: far below what
    // the plan's levels load (tens of kB per frame at 24 fps).
    let sched = write(
        &dir,
        "cut.toml",
        "[[step]]\nat_s = 0\nlink = \"all\"\nrate_bytes_per_s = 2500000\n[[step]]\nat_s = 2\nlink = \"all\"\nrate_bytes_per_s = 150000\n",
    );
    let run = dir.join("run");
    let (pid, o) = output(
        testbed()
            .args([
                "--fleet",
                "config/fleet-mavlink.toml",
                "--mission",
                "config/mission-loopback.toml",
                "--qtable",
            ])
            .arg(&q)
            .args(["--control", "closed", "--schedule"])
            .arg(&sched)
            .args(["--tasks", "192", "--out"])
            .arg(&run),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(namespaces_of(pid).is_empty(), "{:?}", namespaces_of(pid));
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("testbed.json")).unwrap()).unwrap();
    // The plan came over MAVLink: two watchers, tasks of both targets.
    let f = &s["formation"]["uavs"];
    let watchers: Vec<u64> = f
        .as_array()
        .unwrap()
        .iter()
        .filter(|u| u["role"] == "watch")
        .map(|u| u["id"].as_u64().unwrap())
        .collect();
    assert_eq!(watchers.len(), 2, "{s:#}");
    // The edge lowered some watcher's level after the cut (a higher level
    // number is a lower quality) ...
    let changes = s["level_changes"].as_array().unwrap();
    let lowered: Vec<&Value> = changes
        .iter()
        .filter(|c| {
            let (level, planned) = (c["level"].as_u64().unwrap(), c["planned"].as_u64().unwrap());
            c["at_s"].as_f64().unwrap() >= 2.0 && level > planned
        })
        .collect();
    assert!(!lowered.is_empty(), "{s:#}");
    // ... and that watcher took it over MAVLink (A2_LEVEL).
    let uav = lowered[0]["uav"].as_u64().unwrap();
    assert!(watchers.contains(&uav), "{s:#}");
    let agent_out = std::fs::read_to_string(run.join(format!("uav{uav}.out"))).unwrap();
    assert!(
        agent_out.lines().any(|l| l.contains("\"level_changed\"")
            && l.contains(&format!("\"to\":{}", lowered[0]["level"]))),
        "{agent_out}"
    );
    let edge_out = std::fs::read_to_string(run.join("edge.out")).unwrap();
    assert!(edge_out.contains("\"level_applied\""), "{edge_out}");
    // The cut's phase counts the changes.
    let phases = s["phases"].as_array().unwrap();
    assert!(phases[1]["level_changes"].as_u64().unwrap() >= 1, "{s:#}");
}
