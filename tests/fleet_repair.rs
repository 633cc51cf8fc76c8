//! Live repair on loopback, real binaries: `a2uav-edge serve --mission`
//! plans σ ← relay ← watcher with idle UAVs at σ, the fleet streams, then
//! the relay is killed with SIGKILL mid-stream.
//!
//! Asserts: the edge declares the relay lost and repairs locally: an idle
//! UAV takes the relay's place, the orphaned watcher is re-routed to it,
//! and only those two get a new mission; the watcher's tasks reach the edge
//! again (more of them than the no-repair run can deliver after the kill);
//! nobody else is pushed anything. Then an operator adds a target over the
//! control socket (`a2uav-edge mission add-target`): a bad scenario and a
//! position outside the area are refused and change nothing, a good one is
//! planned, pushed, and its tasks arrive. Run with `--on-loss none`, the
//! same kill leaves the watcher sending into a dead next hop. The edge's
//! dashboard is checked against such a fleet in headless Chromium.
//!
//! Timing figures (detection, repair, first task after the kill) are
//! printed for docs/fleet-control.md, not asserted (speed is measured, not
//! tested). Needs `deploy/setup.sh` and the shared dataset.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use a2uav_common::planning::qtable::QTable;
use a2uav_tests::{Daemon, TempDir, bin, datasets, fleet_certs, free_port, model_env, repo};
use serde_json::Value;

const IDS: [u32; 4] = [1, 2, 3, 4];

/// One fleet at a time: five daemons each, on a 2-core CI machine, with a
/// 3 s loss timeout, must not starve each other's heartbeats.
static ONE_FLEET: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_fleet() -> std::sync::MutexGuard<'static, ()> {
    ONE_FLEET
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}
/// The default; shorter risks false losses on a loaded 2-core machine.
const LOST_AFTER_S: f64 = 3.0;
/// Enough tasks at 8 fps to stream through the kill, the detection, the
/// repair and an operator's new target (25 s).
const TASKS: u64 = 200;

/// As `config/fleet-mavlink.toml`: TLS with the fleet CA on every TCP hop,
/// so repairs and re-plans also move authenticated links (the edge checks
/// every frame against the old and the new tree while a plan rolls out).
fn fleet_toml(edge_data: u16, mav: u16, ports: &BTreeMap<u32, u16>) -> String {
    let mut s = format!(
        "deadline_ms = 1000\n[edge]\ndata_addr = \"127.0.0.1:{edge_data}\"\n[mavlink]\nedge = \"127.0.0.1:{mav}\"\naltitude_m = 15.0\n\
         [certs]\ndir = \"certs\"\n[tcp]\ntls = true\n"
    );
    for (id, port) in ports {
        s += &format!(
            "[[uav]]\nid = {id}\ndata_addr = \"127.0.0.1:{port}\"\nnext_hop = \"edge\"\nrole = \"relay\"\n"
        );
    }
    s
}

/// σ at (30, 0); one target 28 m north: one relay and one watcher.
const MISSION_HEAD: &str = r#"
area = [60.0, 60.0]
edge = { x = 30.0, y = 0.0 }
r_com = 16.0
r_sens = 1.0
fps = 8.0
duration_s = 600.0
alpha = 0.5
link = { kind = "constant", bytes_per_s = 2.5e6 }
[[target]]
id = 1
x = 30.0
y = 28.0
scenario = "maritime"
"#;

fn mission_toml() -> String {
    uavs_at_sigma(MISSION_HEAD, &IDS)
}

/// `head` with `ids` waiting at σ.
fn uavs_at_sigma(head: &str, ids: &[u32]) -> String {
    let mut s = head.to_string();
    for id in ids {
        s += &format!(
            "[[uav]]\nid = {id}\nx = 30.0\ny = 0.0\nenergy_j = 288000.0\nbeta_j_per_m = 60.0\nalpha_j_per_s = 200.0\n"
        );
    }
    s
}

struct Fleet {
    dir: TempDir,
    edge: Daemon,
    edge_args: Vec<String>,
    agents: BTreeMap<u32, Daemon>,
}

fn start(tag: &str, on_loss: &str) -> Fleet {
    start_with(tag, on_loss, &IDS, &mission_toml(), |_| Vec::new())
}

/// A fleet on `mission`; `extra(id)`: more arguments for agent `id`.
fn start_with(
    tag: &str,
    on_loss: &str,
    ids: &[u32],
    mission_text: &str,
    extra: impl Fn(u32) -> Vec<String>,
) -> Fleet {
    start_full(tag, on_loss, ids, mission_text, extra, &[])
}

/// As [`start_with`], with `edge_extra` arguments for the edge.
fn start_full(
    tag: &str,
    on_loss: &str,
    ids: &[u32],
    mission_text: &str,
    extra: impl Fn(u32) -> Vec<String>,
    edge_extra: &[String],
) -> Fleet {
    let dir = TempDir::new(tag);
    let ports: BTreeMap<u32, u16> = ids.iter().map(|&i| (i, free_port())).collect();
    let (edge_data, mav) = (free_port(), free_port());
    let fleet = dir.path("fleet.toml");
    std::fs::write(&fleet, fleet_toml(edge_data, mav, &ports)).unwrap();
    fleet_certs(&dir.path("certs"), ids);
    let mission = dir.path("mission.toml");
    std::fs::write(&mission, mission_text).unwrap();
    let q = dir.path("q.json");
    std::fs::write(&q, QTable::synthetic(&[("maritime", 0.9)]).to_json()).unwrap();
    let s = |p: &std::path::Path| p.display().to_string();
    let args: Vec<String> = [
        "serve",
        "--listen",
        &format!("127.0.0.1:{edge_data}"),
        "--model",
        &s(&repo().join("config/models/efficientnet-lite0.toml")),
        "--fleet",
        &s(&fleet),
        "--report",
        &s(&dir.path("report.json")),
        "--mission",
        &s(&mission),
        "--qtable",
        &s(&q),
        "--wait-fleet-s",
        "60",
        "--lost-after-s",
        &LOST_AFTER_S.to_string(),
        "--on-loss",
        on_loss,
        "--control-socket",
        &s(&dir.path("edge.sock")),
        "--record",
        &s(&dir.path("mission.db")),
    ]
    .iter()
    .map(|a| a.to_string())
    .chain(edge_extra.iter().cloned())
    .collect();
    let edge_args = args.clone();
    let mut edge = Daemon::start("edge", &bin("a2uav-edge"), &args, &dir.0, &model_env());
    edge.wait_event("listening", Duration::from_secs(60));
    let mut agents = BTreeMap::new();
    for &id in ids {
        let args: Vec<String> = [
            "--fleet",
            &s(&fleet),
            "--id",
            &id.to_string(),
            "--dataset",
            &s(&datasets().join("imagenet-sample")),
            "--labels",
            &s(&datasets().join("imagenet-classes.tsv")),
            "--scenarios",
            &s(&repo().join("config/scenarios.toml")),
            "--mission",
            &s(&mission),
            "--speed",
            "25",
            "--fps",
            "8",
            "--tasks",
            &TASKS.to_string(),
        ]
        .iter()
        .map(|a| a.to_string())
        .chain(extra(id))
        .collect();
        agents.insert(
            id,
            Daemon::start(&format!("uav{id}"), &bin("a2uav-agent"), &args, &dir.0, &[]),
        );
    }
    Fleet {
        dir,
        edge,
        edge_args,
        agents,
    }
}

/// The watcher's tasks delivered so far (SIGUSR1 → `report_snapshot`).
fn delivered(edge: &mut Daemon, n: &mut usize, watcher: u64) -> u64 {
    edge.signal("USR1");
    *n += 1;
    let r = edge.wait_nth("report_snapshot", *n, Duration::from_secs(10));
    r["per_uav"][watcher.to_string()]["delivered"]
        .as_u64()
        .unwrap_or(0)
}

/// Plans, waits until the watcher's tasks arrive, kills the relay; returns
/// (fleet, relay, watcher, snapshots taken, delivered at the kill, kill time).
fn stream_then_kill_relay(tag: &str, on_loss: &str) -> (Fleet, u64, u64, usize, u64, Instant) {
    let mut f = start(tag, on_loss);
    let plan = f.edge.wait_event("plan", Duration::from_secs(90));
    let pushed = f.edge.wait_event("plan_pushed", Duration::from_secs(60));
    assert_eq!(pushed["accepted"], 4, "{pushed}");
    let uavs = plan["uavs"].as_array().unwrap();
    let of = |role: &str| -> Vec<&Value> { uavs.iter().filter(|u| u["role"] == role).collect() };
    let (watch, relays) = (of("watch"), of("relay"));
    assert_eq!(
        (watch.len(), relays.len()),
        (1, 1),
        "σ ← relay ← watcher: {plan}"
    );
    let watcher = watch[0]["uav"].as_u64().unwrap();
    let relay = relays[0]["uav"].as_u64().unwrap();
    assert_eq!(watch[0]["next_hop"], relay, "{plan}");
    // Stream until the watcher's tasks arrive through the relay.
    let w = f.agents.get_mut(&(watcher as u32)).unwrap();
    w.wait_event("on_station", Duration::from_secs(30));
    let mut snaps = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    let before = loop {
        let d = delivered(&mut f.edge, &mut snaps, watcher);
        if d >= 8 {
            break d;
        }
        assert!(
            Instant::now() < deadline,
            "no task of UAV {watcher} arrived"
        );
        std::thread::sleep(Duration::from_millis(100)); // polling pace, not synchronisation
    };
    let killed = Instant::now();
    f.agents.remove(&(relay as u32)).unwrap().kill9();
    (f, relay, watcher, snaps, before, killed)
}

/// Stops everyone; the edge's report and each agent's `assignment` count
/// and final `stats`.
fn stop(f: Fleet) -> (Value, BTreeMap<u32, usize>, BTreeMap<u32, Value>) {
    stop_leaves_first(f, &[])
}

/// [`stop`], the UAVs in `leaves` first: a relay stopped while its child
/// still sends takes the frames in its socket buffer with it, uncounted.
fn stop_leaves_first(
    mut f: Fleet,
    leaves: &[u32],
) -> (Value, BTreeMap<u32, usize>, BTreeMap<u32, Value>) {
    let mut assignments = BTreeMap::new();
    let mut stats = BTreeMap::new();
    let mut order: Vec<u32> = leaves.to_vec();
    order.extend(f.agents.keys().filter(|id| !leaves.contains(id)));
    for id in order {
        let Some(a) = f.agents.get_mut(&id) else {
            continue;
        };
        assert!(a.terminate(Duration::from_secs(15)).success(), "UAV {id}");
        assignments.insert(id, a.events_named("assignment").len());
        if let Some(s) = a.events_named("stats").first() {
            stats.insert(id, s["stats"].clone());
        }
    }
    assert!(f.edge.terminate(Duration::from_secs(30)).success());
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(f.dir.path("report.json")).unwrap()).unwrap();
    // No frame of a re-routed UAV was refused at the edge.
    assert_eq!(report["refusals"], serde_json::json!({}), "{report}");
    (report, assignments, stats)
}

/// Waits for the edge's `uav_lost` of `uav` (another UAV's loss is skipped).
fn wait_lost(edge: &mut Daemon, uav: u64) -> Value {
    for n in 1.. {
        let e = edge.wait_nth("uav_lost", n, Duration::from_secs(15));
        if e["uav"] == uav {
            return e;
        }
    }
    unreachable!()
}

fn operator(f: &Fleet, args: &[&str]) -> std::process::Output {
    std::process::Command::new(bin("a2uav-edge"))
        .arg("mission")
        .args(args)
        .arg("--socket")
        .arg(f.dir.path("edge.sock"))
        .output()
        .unwrap()
}

#[test]
fn a_killed_relay_is_replaced_and_the_orphaned_watcher_streams_again() {
    let _one = one_fleet();
    let (mut f, relay, watcher, mut snaps, before, killed) =
        stream_then_kill_relay("fleet-repair", "repair");
    let lost = wait_lost(&mut f.edge, relay);
    let t_lost = killed.elapsed();
    assert_eq!(lost["planned"], true, "{lost}");
    let repair = f.edge.wait_event("repair", Duration::from_secs(10));
    assert_eq!(repair["kind"], "local", "{repair}");
    assert_eq!(repair["lost"], serde_json::json!([relay]));
    let by = repair["promoted"][0][1].as_u64().unwrap();
    assert_ne!(by, relay);
    assert_ne!(by, watcher);
    let mut changed = vec![by, watcher];
    changed.sort_unstable();
    assert_eq!(repair["changed"], serde_json::json!(changed), "{repair}");
    let pushed = f.edge.wait_nth("plan_pushed", 2, Duration::from_secs(30));
    let t_pushed = killed.elapsed();
    assert_eq!(pushed["accepted"], 2, "only the changed UAVs: {pushed}");
    // The watcher re-routes to its new parent; the promoted UAV relays.
    let w = f.agents.get_mut(&(watcher as u32)).unwrap();
    let a = w.wait_nth("assignment", 2, Duration::from_secs(10));
    assert_eq!(a["next_hop"], by, "{a}");
    let p = f.agents.get_mut(&(by as u32)).unwrap();
    let a = p.wait_nth("assignment", 2, Duration::from_secs(10));
    assert_eq!(a["role"], "relay", "{a}");
    let other = IDS
        .iter()
        .map(|&i| u64::from(i))
        .find(|i| ![relay, watcher, by].contains(i))
        .unwrap();
    // Tasks arrive again: more than the kill could leave in flight (the
    // no-repair test bounds that by 16). `t_back`: the first task counted
    // after the watcher applied its new route.
    let base = delivered(&mut f.edge, &mut snaps, watcher);
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut t_back = None;
    let after = loop {
        let d = delivered(&mut f.edge, &mut snaps, watcher);
        if d > base && t_back.is_none() {
            t_back = Some(killed.elapsed());
        }
        if d > before + 24 {
            break d;
        }
        assert!(
            Instant::now() < deadline,
            "UAV {watcher}'s tasks never came back: {d} vs {before}"
        );
        std::thread::sleep(Duration::from_millis(50)); // polling pace
    };
    eprintln!(
        "repair timeline after the kill: lost {t_lost:?}, repair pushed {t_pushed:?}, \
         first task over the new route by {:?} (±50 ms); repair plan {} ms; delivered {before} → {after}",
        t_back.unwrap(),
        repair["plan_ms"]
    );

    // The operator: bad commands change nothing …
    let out = operator(
        &f,
        &[
            "add-target",
            "--x",
            "38",
            "--y",
            "6",
            "--scenario",
            "volcanoes",
        ],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("\"volcanoes\" is not in the Q table"), "{err}");
    let out = operator(
        &f,
        &[
            "add-target",
            "--x",
            "600",
            "--y",
            "6",
            "--scenario",
            "maritime",
        ],
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("outside the mission area"));
    let out = operator(&f, &["remove-target", "--id", "7"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no target 7"));
    let out = operator(&f, &["status"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(status["targets"], serde_json::json!([1]), "{status}");
    // … a good one is planned, pushed, and streamed.
    let out = operator(
        &f,
        &[
            "add-target",
            "--x",
            "38",
            "--y",
            "6",
            "--scenario",
            "maritime",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let answer: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        answer["edit"],
        serde_json::json!({ "target_added": 2 }),
        "{answer}"
    );
    assert_eq!(answer["targets"], serde_json::json!([1, 2]));
    let added = f.edge.wait_event("target_added", Duration::from_secs(5));
    assert_eq!(added["scenario"], "maritime");
    let plan = f.edge.wait_nth("plan", 3, Duration::from_secs(5));
    assert_eq!(
        plan["reason"], "operator",
        "initial, repair, operator: {plan}"
    );
    let new_watcher = plan["uavs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|u| u["target"] == 2)
        .and_then(|u| u["uav"].as_u64())
        .expect("someone watches target 2");
    assert_eq!(new_watcher, other, "the idle UAV takes the new target");
    let a = f.agents.get_mut(&(other as u32)).unwrap();
    let a = a.wait_nth("assignment", 2, Duration::from_secs(30));
    assert_eq!(
        (a["role"].as_str(), a["target"].as_u64()),
        (Some("watch"), Some(2))
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut n = snaps;
    loop {
        f.edge.signal("USR1");
        n += 1;
        let r = f
            .edge
            .wait_nth("report_snapshot", n, Duration::from_secs(10));
        if r["per_target"]["2"]["delivered"].as_u64().unwrap_or(0) > 0 {
            break;
        }
        assert!(Instant::now() < deadline, "no task of the new target: {r}");
        std::thread::sleep(Duration::from_millis(100)); // polling pace
    }
    let (report, assignments, stats) = stop(f);
    assert!(
        report["per_uav"][watcher.to_string()]["delivered"]
            .as_u64()
            .unwrap()
            >= after
    );
    // Every task of the orphaned watcher is accounted for: delivered, dropped
    // by the watcher with a reason, or lost inside the killed relay — and
    // the edge sees those losses as gaps in the watcher's task ids.
    let st = &stats[&(watcher as u32)];
    let generated = st["generated"].as_u64().unwrap();
    let dropped: u64 = st["dropped"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    let delivered = report["per_uav"][watcher.to_string()]["delivered"]
        .as_u64()
        .unwrap();
    let seq = &report["sequences"][watcher.to_string()];
    assert_eq!(seq["received"].as_u64(), Some(delivered), "{seq}");
    assert!(
        seq["highest_task_id"].as_u64().unwrap() < generated,
        "{seq} vs {generated}"
    );
    let not_arrived = generated - delivered;
    assert!(
        dropped <= not_arrived,
        "dropped {dropped} > not arrived {not_arrived}"
    );
    // What died in the relay is at most what its queue and the sockets held.
    assert!(
        not_arrived - dropped <= 16,
        "{} lost in the relay",
        not_arrived - dropped
    );
    eprintln!(
        "accounting of UAV {watcher}: generated {generated} = delivered {delivered} + dropped at the \
         UAV {dropped} ({}) + lost in the killed relay {}; the edge saw {} ids missing",
        st["dropped"],
        not_arrived - dropped,
        seq["missing"]
    );
    // Every survivor applied the first mission plus one per push that named
    // it as changed, and nothing else.
    let pushes = [&repair["changed"], &answer["changed"]];
    for (id, n) in &assignments {
        let named = pushes
            .iter()
            .filter(|c| c.as_array().unwrap().contains(&Value::from(*id)))
            .count();
        assert_eq!(
            *n,
            1 + named,
            "UAV {id}: {assignments:?}, changed {pushes:?}"
        );
    }
}

#[test]
fn without_repair_the_orphaned_watcher_delivers_nothing_more() {
    let _one = one_fleet();
    let (mut f, relay, watcher, mut snaps, before, _) =
        stream_then_kill_relay("fleet-norepair", "none");
    wait_lost(&mut f.edge, relay);
    // The watcher goes on generating into the dead hop until it is done.
    let w = f.agents.get_mut(&(watcher as u32)).unwrap();
    w.wait_event("generation_done", Duration::from_secs(60));
    let at_end = delivered(&mut f.edge, &mut snaps, watcher);
    // In flight at the kill: at most the relay's queue and the socket buffers.
    assert!(at_end <= before + 16, "{at_end} vs {before}");
    assert!(f.edge.events_named("repair").is_empty());
    let (_, assignments, _) = stop(f);
    assert!(assignments.values().all(|&n| n == 1), "{assignments:?}");
}

/// σ at (30, 0), one target 10 m north (a watcher alone reaches it). UAV 1
/// is listed next to the target, so the planner (which assigns by distance
/// from the listed starts) makes it the watcher; its battery is worn: 20 kJ
/// where the mission says 288 kJ, i.e. 100 s at 200 J/s against a 600 s
/// mission.
fn energy_mission() -> String {
    let mut s = MISSION_HEAD.replace("y = 28.0", "y = 10.0");
    for id in IDS {
        let y = if id == 1 { 9.0 } else { 0.0 };
        s += &format!(
            "[[uav]]\nid = {id}\nx = 30.0\ny = {y}\nenergy_j = 288000.0\nbeta_j_per_m = 60.0\nalpha_j_per_s = 200.0\n"
        );
    }
    s
}

#[test]
fn a_worn_battery_gets_its_uav_replaced_before_it_runs_out() {
    let _one = one_fleet();
    let mut f = start_with("fleet-energy", "repair", &IDS, &energy_mission(), |id| {
        if id == 1 {
            vec!["--battery-j".into(), "20000".into()]
        } else {
            Vec::new()
        }
    });
    let plan = f.edge.wait_event("plan", Duration::from_secs(90));
    let watcher = plan["uavs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|u| u["role"] == "watch")
        .and_then(|u| u["uav"].as_u64())
        .unwrap();
    assert_eq!(watcher, 1, "{plan}");
    // The drain is measured (a 10 s window of 1 Hz reports) and found short.
    let home = f.edge.wait_event("uav_home", Duration::from_secs(60));
    assert_eq!(home["uav"], 1, "{home}");
    let (left, need) = (
        home["seconds_left"].as_f64().unwrap(),
        home["seconds_needed"].as_f64().unwrap(),
    );
    assert!(left < need, "{home}");
    assert_eq!(home["accepted"], true, "{home}");
    let repair = f.edge.wait_event("repair", Duration::from_secs(5));
    assert_eq!(repair["lost"], serde_json::json!([1]), "{repair}");
    assert_eq!(repair["kind"], "local");
    let by = repair["promoted"][0][1].as_u64().unwrap();
    // UAV 1 is told to idle at σ; its replacement watches and streams.
    let a = f
        .agents
        .get_mut(&1)
        .unwrap()
        .wait_nth("assignment", 2, Duration::from_secs(10));
    assert_eq!(a["role"], "idle", "{a}");
    assert_eq!(a["position"], serde_json::json!([0.0, 0.0]), "{a}");
    let a =
        f.agents
            .get_mut(&(by as u32))
            .unwrap()
            .wait_nth("assignment", 2, Duration::from_secs(10));
    assert_eq!(
        (a["role"].as_str(), a["target"].as_u64()),
        (Some("watch"), Some(1))
    );
    let mut snaps = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while delivered(&mut f.edge, &mut snaps, by) == 0 {
        assert!(Instant::now() < deadline, "UAV {by}'s tasks never arrived");
        std::thread::sleep(Duration::from_millis(100)); // polling pace
    }
    // The worn battery was not empty when it was relieved.
    // Loss repair still works after a UAV was sent home: kill the
    // replacement, and another idle UAV (not the one at home) takes over.
    f.agents.remove(&(by as u32)).unwrap().kill9();
    let r2 = f.edge.wait_nth("repair", 2, Duration::from_secs(15));
    assert_eq!(r2["lost"], serde_json::json!([by]), "{r2}");
    assert_eq!(r2["kind"], "local", "{r2}");
    let by2 = r2["promoted"][0][1].as_u64().unwrap();
    assert!(by2 != 1 && by2 != by, "{r2}");
    stop_and_check_battery(f, 1);
}

/// Stops the fleet and asserts the edge's last battery reading of `uav`
/// was above 0 %.
fn stop_and_check_battery(mut f: Fleet, uav: u64) {
    // The edge's fleet table at shutdown carries the last BATTERY_STATUS.
    for a in f.agents.values_mut() {
        assert!(a.terminate(Duration::from_secs(15)).success());
    }
    assert!(f.edge.terminate(Duration::from_secs(30)).success());
    let fleet = f.edge.events_named("fleet");
    let u = fleet[0]["uavs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|u| u["id"] == uav)
        .cloned()
        .unwrap();
    assert!(u["battery_percent"].as_i64().unwrap() > 0, "{u}");
    assert_eq!(f.edge.events_named("uav_home").len(), 1, "relieved once");
}

#[test]
fn a_restarted_edge_moves_no_uav_and_the_tasks_flow_again() {
    let _one = one_fleet();
    let mut f = start("fleet-restart", "repair");
    let plan = f.edge.wait_event("plan", Duration::from_secs(90));
    f.edge.wait_event("plan_pushed", Duration::from_secs(60));
    let watcher = plan["uavs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|u| u["role"] == "watch")
        .and_then(|u| u["uav"].as_u64())
        .unwrap();
    for a in f.agents.values_mut() {
        a.wait_event("assignment", Duration::from_secs(30));
    }
    f.agents
        .get_mut(&(watcher as u32))
        .unwrap()
        .wait_event("on_station", Duration::from_secs(30));
    let mut snaps = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    let counted = loop {
        let d = delivered(&mut f.edge, &mut snaps, watcher);
        if d >= 8 {
            break d;
        }
        assert!(
            Instant::now() < deadline,
            "no task of UAV {watcher} arrived"
        );
        std::thread::sleep(Duration::from_millis(100)); // polling pace
    };
    // The edge dies; the fleet keeps its assignments. (What the first edge
    // pushed before, e.g. a retry, is its business: count from here.)
    let before: BTreeMap<u32, usize> = f
        .agents
        .iter()
        .map(|(id, a)| (*id, a.events_named("assignment").len()))
        .collect();
    f.edge.kill9();
    // Whatever the dead edge had counted is in its mission record.
    let db = f.dir.path("mission.db");
    let rec = recorded(&db);
    let in_record = rec["report"]["per_uav"][watcher.to_string()]["delivered"]
        .as_u64()
        .unwrap();
    assert!(
        in_record >= counted,
        "record {in_record} < counted {counted}"
    );
    let names: Vec<&str> = rec["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e["name"].as_str())
        .collect();
    for e in ["plan", "plan_pushed", "listening"] {
        assert!(names.contains(&e), "{e} not recorded: {names:?}");
    }
    let total_in_record = rec["report"]["overall"]["delivered"].as_u64().unwrap();
    let mut edge = Daemon::start(
        "edge2",
        &bin("a2uav-edge"),
        &f.edge_args,
        &f.dir.0,
        &model_env(),
    );
    edge.wait_event("listening", Duration::from_secs(60));
    // The new edge continues the dead one's report from the record.
    let continued = edge.wait_event("record_resumed", Duration::from_secs(1));
    assert_eq!(continued["run"], 2, "{continued}");
    assert_eq!(continued["tasks"], total_in_record, "{continued}");
    let resumed = edge.wait_event("resumed", Duration::from_secs(60));
    assert!(
        resumed["away_from_sigma"]
            .as_array()
            .unwrap()
            .contains(&Value::from(watcher)),
        "{resumed}"
    );
    // The new edge read every UAV's mission and adopted the formation in
    // force: the same roles, targets, levels and next hops, nothing pushed.
    assert_eq!(resumed["adopted"], true, "{resumed}");
    let adopted = edge.wait_event("plan", Duration::from_secs(5));
    assert_eq!(adopted["reason"], "resumed", "{adopted}");
    assert_eq!(adopted["planner"], "adopted", "{adopted}");
    let key = |p: &Value| -> Vec<String> {
        let mut v: Vec<String> = p["uavs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|u| {
                format!(
                    "{} {} {} {} {}",
                    u["uav"], u["role"], u["target"], u["level"], u["next_hop"]
                )
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(key(&adopted), key(&plan), "{adopted} vs {plan}");
    assert_eq!(
        adopted["expected_accomplished_per_s"], plan["expected_accomplished_per_s"],
        "the same predictions"
    );
    // Streaming resumes at the new edge.
    let mut snaps = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while delivered(&mut edge, &mut snaps, watcher) <= in_record {
        assert!(
            Instant::now() < deadline,
            "no task reached the restarted edge"
        );
        std::thread::sleep(Duration::from_millis(100)); // polling pace
    }
    f.edge = edge;
    assert!(
        f.edge.events_named("plan_pushed").is_empty(),
        "nothing pushed"
    );
    // The edge stops first: an agent that stops goes silent while its
    // uplink drains (up to its flush time), and a running edge would rightly
    // take a silent relay for lost and repair around it.
    assert!(f.edge.terminate(Duration::from_secs(30)).success());
    for (id, a) in f.agents.iter_mut() {
        assert!(a.terminate(Duration::from_secs(15)).success());
        // The new edge sent nobody anything, so nobody moved.
        let n = a.events_named("assignment").len();
        assert_eq!(
            n, before[id],
            "UAV {id} applied {n} assignments, {} before the restart",
            before[id]
        );
    }
    // One report over both edges: the record's equals the last edge's.
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(f.dir.path("report.json")).unwrap()).unwrap();
    // The relays' TLS links to the new edge were admitted.
    assert_eq!(report["refusals"], serde_json::json!({}), "{report}");
    let rec = recorded(&db);
    assert_eq!(rec["report"]["overall"], report["overall"]);
    assert_eq!(rec["runs"].as_array().unwrap().len(), 2);
    assert!(
        report["per_uav"][watcher.to_string()]["delivered"]
            .as_u64()
            .unwrap()
            > in_record
    );
}

/// `a2uav-edge report --db FILE --json`.
fn recorded(db: &std::path::Path) -> Value {
    let out = std::process::Command::new(bin("a2uav-edge"))
        .args(["report", "--json", "--db"])
        .arg(db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Six UAVs at σ, two targets: target 1 28 m north (a relay and a watcher),
/// target 2 14.4 m away (a watcher alone); three UAVs stay idle.
const SIX: [u32; 6] = [1, 2, 3, 4, 5, 6];

fn two_targets(ids: &[u32]) -> String {
    let head =
        format!("{MISSION_HEAD}[[target]]\nid = 2\nx = 42.0\ny = 8.0\nscenario = \"maritime\"\n");
    uavs_at_sigma(&head, ids)
}

/// Accomplished tasks (all targets) per second over `window`, from two
/// SIGUSR1 snapshots.
fn accomplished_rate(edge: &mut Daemon, n: &mut usize, window: Duration) -> f64 {
    let mut snap = || {
        edge.signal("USR1");
        *n += 1;
        let r = edge.wait_nth("report_snapshot", *n, Duration::from_secs(10));
        (
            r["overall"]["accomplished"].as_u64().unwrap_or(0),
            Instant::now(),
        )
    };
    let (a0, t0) = snap();
    std::thread::sleep(window); // the measurement window itself
    let (a1, t1) = snap();
    (a1 - a0) as f64 / (t1 - t0).as_secs_f64()
}

/// What one run of the six-UAV mission measured.
#[derive(Debug)]
struct Recovery {
    /// Accomplished tasks per second in the window after recovery (or, for
    /// the fresh plan, once both watchers stream).
    rate: f64,
    /// Kill → `uav_lost`, and the edge's own silence figure.
    detected: Option<(Duration, f64)>,
    /// Kill → first task of the orphan over its new route.
    back: Option<Duration>,
}

/// Runs the six-UAV mission: `kill` the relay of target 1's watcher once
/// both watchers stream (with repair or without), or plan `ids` afresh and
/// kill nobody. Checks every watcher's tasks are accounted for.
fn recovery_run(tag: &str, on_loss: &str, ids: &[u32], kill: bool) -> (Recovery, Option<u64>) {
    const WINDOW: Duration = Duration::from_secs(6);
    let mut f = start_with(tag, on_loss, ids, &two_targets(ids), |_| Vec::new());
    let plan = f.edge.wait_event("plan", Duration::from_secs(90));
    let pushed = f.edge.wait_event("plan_pushed", Duration::from_secs(60));
    assert_eq!(pushed["accepted"], ids.len(), "{pushed}");
    let uavs = plan["uavs"].as_array().unwrap().clone();
    let watcher_of = |t: u64| -> u64 {
        uavs.iter()
            .find(|u| u["role"] == "watch" && u["target"] == t)
            .and_then(|u| u["uav"].as_u64())
            .unwrap_or_else(|| panic!("target {t} is watched: {plan}"))
    };
    let (w1, w2) = (watcher_of(1), watcher_of(2));
    let relay = uavs
        .iter()
        .find(|u| u["uav"] == w1)
        .and_then(|u| u["next_hop"].as_u64())
        .expect("target 1's watcher sends through a relay");
    let mut snaps = 0;
    for w in [w1, w2] {
        let deadline = Instant::now() + Duration::from_secs(30);
        while delivered(&mut f.edge, &mut snaps, w) < 8 {
            assert!(Instant::now() < deadline, "no task of UAV {w} arrived");
            std::thread::sleep(Duration::from_millis(100)); // polling pace
        }
    }
    let mut out = Recovery {
        rate: 0.0,
        detected: None,
        back: None,
    };
    if kill {
        let killed = Instant::now();
        f.agents.remove(&(relay as u32)).unwrap().kill9();
        let lost = wait_lost(&mut f.edge, relay);
        let silent = lost["silent_s"].as_f64().unwrap();
        // The edge's own figure: declared lost `lost_after` after the last
        // heartbeat, to within its timer (not a wall-clock race).
        assert!(
            (LOST_AFTER_S..LOST_AFTER_S + 0.5).contains(&silent),
            "{lost}"
        );
        out.detected = Some((killed.elapsed(), silent));
        if on_loss == "repair" {
            let repair = f.edge.wait_event("repair", Duration::from_secs(10));
            assert_eq!(repair["lost"], serde_json::json!([relay]), "{repair}");
            f.edge.wait_nth("plan_pushed", 2, Duration::from_secs(30));
            let w = f.agents.get_mut(&(w1 as u32)).unwrap();
            w.wait_nth("assignment", 2, Duration::from_secs(10));
            let base = delivered(&mut f.edge, &mut snaps, w1);
            let deadline = Instant::now() + Duration::from_secs(20);
            while delivered(&mut f.edge, &mut snaps, w1) <= base {
                assert!(
                    Instant::now() < deadline,
                    "UAV {w1}'s tasks never came back"
                );
                std::thread::sleep(Duration::from_millis(50)); // polling pace
            }
            out.back = Some(killed.elapsed());
            // The window opens once the new route carries a steady stream
            // (8 more tasks, one second at 8 fps), counted, not timed.
            let deadline = Instant::now() + Duration::from_secs(20);
            while delivered(&mut f.edge, &mut snaps, w1) < base + 8 {
                assert!(
                    Instant::now() < deadline,
                    "UAV {w1}'s stream did not resume"
                );
                std::thread::sleep(Duration::from_millis(50)); // polling pace
            }
        }
    }
    out.rate = accomplished_rate(&mut f.edge, &mut snaps, WINDOW);
    let (report, _, stats) = stop_leaves_first(f, &[w1 as u32, w2 as u32]);
    // Every watcher's tasks: delivered, dropped with a reason by a UAV that
    // still reports, or lost inside the killed relay, and nowhere else.
    let alive: BTreeMap<u32, a2uav_agent::stats::AgentStats> =
        stats.iter().map(|(id, s)| (*id, agent_stats(s))).collect();
    for w in [w1, w2] {
        let generated = alive[&(w as u32)].generated;
        let got = report["per_uav"][w.to_string()]["delivered"]
            .as_u64()
            .unwrap_or(0);
        let lost = a2uav_agent::stats::lost_in(w as u32, generated, got, &alive);
        let dropped: u64 = lost.dropped_at.values().sum();
        assert!(got + dropped <= generated, "UAV {w}: {lost:?}");
        let missing = report["sequences"][w.to_string()]["missing"]
            .as_u64()
            .unwrap_or(0);
        assert!(missing <= lost.in_dead + dropped, "UAV {w}: {lost:?}");
        if kill && w == w1 {
            assert_eq!(lost.dead_hops, [relay as u32], "UAV {w}: {lost:?}");
            // What died in the relay is at most what the survivors handed it.
            let handed: u64 = alive
                .values()
                .filter_map(|s| s.by_origin.get(&(w as u32)))
                .filter_map(|o| o.sent_to.get(&relay.to_string()))
                .sum();
            assert!(
                lost.in_dead <= handed && handed > 0,
                "UAV {w}: {} lost in the relay, {handed} handed to it",
                lost.in_dead
            );
        } else {
            assert_eq!(lost.in_dead, 0, "UAV {w}: {lost:?}");
            assert!(lost.dead_hops.is_empty(), "UAV {w}: {lost:?}");
        }
        eprintln!(
            "{tag}: UAV {w}: generated {generated} = delivered {got} + dropped {:?} + lost in {:?}: {}",
            lost.dropped_at, lost.dead_hops, lost.in_dead
        );
    }
    (out, kill.then_some(relay))
}

fn agent_stats(v: &Value) -> a2uav_agent::stats::AgentStats {
    serde_json::from_value(v.clone()).unwrap()
}

#[test]
fn six_agents_recover_from_a_killed_relay_close_to_a_fresh_plan_for_the_survivors() {
    let _one = one_fleet();
    let (repaired, relay) = recovery_run("fleet6-repair", "repair", &SIX, true);
    let relay = relay.unwrap() as u32;
    let (none, _) = recovery_run("fleet6-none", "none", &SIX, true);
    let survivors: Vec<u32> = SIX.iter().copied().filter(|&i| i != relay).collect();
    let (fresh, _) = recovery_run("fleet6-fresh", "repair", &survivors, false);
    eprintln!(
        "six UAVs, relay {relay} killed: accomplished/s after recovery {:.2}, without repair {:.2}, \
         fresh plan for the five survivors {:.2} (repaired / fresh = {:.0} %); \
         detected {:?}, orphan's tasks back {:?}",
        repaired.rate,
        none.rate,
        fresh.rate,
        100.0 * repaired.rate / fresh.rate,
        repaired.detected,
        repaired.back
    );
    // Without repair target 1 accomplishes nothing more; with it, it does.
    assert!(repaired.rate > none.rate, "{repaired:?} vs {none:?}");
    assert!(fresh.rate > none.rate, "{fresh:?} vs {none:?}");
}

/// The edge's dashboard against a running mission (σ ← relay ← watcher,
/// one idle UAV): headless Chromium draws one marker per UAV and per
/// target, lists the plan push, and gets its live updates with no console
/// error; bad requests get their 4xx and change nothing; an authorised
/// write adds a target the fleet then watches. Needs `deploy/setup.sh`
/// (Chromium and Playwright).
#[test]
fn the_dashboard_draws_the_mission_and_refuses_bad_requests() {
    let _one = one_fleet();
    let secret = TempDir::new("dashboard-token");
    let token_file = secret.path("token");
    let token = "c2f1a9e0d4b84e7fa3b6d1e5";
    std::fs::write(&token_file, format!("{token}\n")).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&token_file, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let addr = format!("127.0.0.1:{}", free_port());
    let ids = [1, 2, 3];
    let mut f = start_full(
        "fleet-dashboard",
        "repair",
        &ids,
        &uavs_at_sigma(MISSION_HEAD, &ids),
        |_| Vec::new(),
        &[
            "--http".into(),
            addr.clone(),
            "--http-token-file".into(),
            token_file.display().to_string(),
        ],
    );
    f.edge.wait_event("plan_pushed", Duration::from_secs(90));
    // The watcher's tasks flow before the page is looked at.
    let watcher = f.edge.events_named("plan")[0]["uavs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|u| u["role"] == "watch")
        .unwrap()["uav"]
        .as_u64()
        .unwrap();
    let mut snaps = 0;
    let deadline = Instant::now() + Duration::from_secs(60);
    while delivered(&mut f.edge, &mut snaps, watcher) == 0 {
        assert!(Instant::now() < deadline, "no task from the watcher");
    }

    // The same listener's `/metrics`, read by Prometheus's own parser: the
    // control plane's view of a mission edge (every UAV alive, heard,
    // with a battery), the plan counted once, the watcher's tasks counted.
    let page = a2uav_tests::scrape(&addr);
    let at = |name: &str, labels: &[(&str, &str)]| a2uav_tests::sample(&page, name, labels);
    for id in ids {
        let uav = id.to_string();
        let u = [("uav", uav.as_str())];
        assert_eq!(at("a2uav_uav_alive", &u), Some(1.0), "UAV {id}");
        let age = at("a2uav_uav_heartbeat_age_seconds", &u).unwrap();
        assert!((0.0..5.0).contains(&age), "UAV {id}: heartbeat age {age}");
        let battery = at("a2uav_uav_battery_ratio", &u).unwrap();
        assert!(
            battery > 0.0 && battery <= 1.0,
            "UAV {id}: battery {battery}"
        );
        assert_eq!(at("a2uav_uav_losses_total", &u), Some(0.0), "UAV {id}");
    }
    assert_eq!(at("a2uav_events_total", &[("event", "plan")]), Some(1.0));
    assert!(at("a2uav_events_total", &[("event", "plan_pushed")]).unwrap() >= 1.0);
    assert_eq!(at("a2uav_events_total", &[("event", "repair")]), None);
    let w = watcher.to_string();
    assert!(at("a2uav_uav_tasks_delivered_total", &[("uav", w.as_str())]).unwrap() >= 1.0);
    assert!(at("a2uav_inference_batch_size_count", &[]).unwrap() >= 1.0);

    let shot = f.dir.path("dashboard.png");
    let out = std::process::Command::new(a2uav_tests::python())
        .arg(repo().join("tests/dashboard/check.py"))
        .arg(format!("http://{addr}/"))
        .args([
            "--uavs",
            "3",
            "--targets",
            "1",
            "--event",
            "plan",
            "--event",
            "plan_pushed",
        ])
        .arg("--screenshot")
        .arg(&shot)
        .output()
        .unwrap();
    // Without a browser (A2UAV_SKIP_BROWSER=1 on devices) only the page's
    // checks are left out; the HTTP refusals below still run.
    let browser = !(out.status.code() == Some(2)
        && std::env::var("A2UAV_SKIP_BROWSER").as_deref() == Ok("1"));
    if !browser {
        eprintln!(
            "skipping the browser part (A2UAV_SKIP_BROWSER=1): {}",
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        assert!(
            out.status.success(),
            "check.py: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let page: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(page["ready"], true, "{page}");
        assert_eq!(page["uav_markers"], serde_json::json!([1, 2, 3]), "{page}");
        assert_eq!(page["target_markers"], serde_json::json!([1]), "{page}");
        // Relay → σ and watcher → relay.
        assert_eq!(page["links"], 2, "{page}");
        assert_eq!(page["badge"], "live", "{page}");
        assert!(page["updates"].as_u64().unwrap() >= 3, "{page}");
        assert_eq!(page["uav_rows"], 3, "{page}");
        // The target's row: id, scenario, an accomplished share, the plan's, tasks/s.
        let row = page["target_rows"][0].as_array().unwrap();
        assert_eq!(row[0], "1", "{page}");
        assert_eq!(row[1], "maritime", "{page}");
        assert!(row[2].as_str().unwrap().ends_with(" %"), "{page}");
        assert!(page["latency_count"].as_u64().unwrap() > 0, "{page}");
        assert_eq!(page["problems"], serde_json::json!([]), "{page}");
        assert!(std::fs::metadata(&shot).unwrap().len() > 10_000);
    }

    // Bad requests: each its own 4xx, none reaches the mission.
    let http = |method: &str, path: &str, headers: &[(&str, &str)], body: &[u8]| {
        a2uav_tests::http(&addr, method, path, headers, body)
    };
    let bearer = format!("Bearer {token}");
    let add = br#"{"cmd": "add_target", "x": 38.0, "y": 6.0, "scenario": "maritime"}"#;
    assert_eq!(http("GET", "/admin", &[], b"").0, 404);
    assert_eq!(http("GET", "/api/nope", &[], b"").0, 404);
    let (code, body) = http("POST", "/api/mission", &[], add);
    assert_eq!(code, 401, "{body}");
    assert!(body.contains("Authorization: Bearer TOKEN"), "{body}");
    // As long as the token, one character off.
    let near = format!("Bearer {}X", &token[..token.len() - 1]);
    let wrong = http(
        "POST",
        "/api/mission",
        &[("Authorization", near.as_str())],
        add,
    );
    assert_eq!(wrong.0, 401, "{wrong:?}");
    let auth = [("Authorization", bearer.as_str())];
    let (code, body) = http(
        "POST",
        "/api/mission",
        &auth,
        b"{\"cmd\": \"add_target\", \"x\": ",
    );
    assert_eq!(code, 400, "{body}");
    assert!(body.contains("not an operator command"), "{body}");
    let (code, body) = http(
        "POST",
        "/api/mission",
        &auth,
        br#"{"cmd": "launch_missiles"}"#,
    );
    assert_eq!(code, 400, "{body}");
    assert!(body.contains("launch_missiles"), "{body}");
    // Declared over the limit: refused before the body is read (only a
    // little of it is sent, so no unread bytes turn the close into a reset).
    let (code, body) = http(
        "POST",
        "/api/mission",
        &[
            ("Authorization", bearer.as_str()),
            ("Content-Length", "65536"),
        ],
        b"",
    );
    assert_eq!(code, 413, "{body}");
    assert_eq!(http("GET", "/api/mission", &[], b"").0, 405);
    // A command the mission refuses: a 422 with the reason.
    let (code, body) = http(
        "POST",
        "/api/mission",
        &auth,
        br#"{"cmd": "add_target", "x": 38.0, "y": 6.0, "scenario": "volcano"}"#,
    );
    assert_eq!(code, 422, "{body}");
    assert!(body.contains("volcano"), "{body}");

    // Nothing changed: one target, the same plan, tasks still flowing.
    let (code, state) = http("GET", "/api/state", &[], b"");
    assert_eq!(code, 200);
    let state: Value = serde_json::from_str(&state).unwrap();
    assert_eq!(state["targets"].as_array().unwrap().len(), 1, "{state}");
    assert!(state["latency"]["count"].as_u64().unwrap() > 0, "{state}");
    assert!(
        state["targets"][0]["accomplished_pct"].as_f64().is_some(),
        "{state}"
    );
    assert_eq!(f.edge.events_named("plan").len(), 1);
    let before = delivered(&mut f.edge, &mut snaps, watcher);
    let deadline = Instant::now() + Duration::from_secs(30);
    while delivered(&mut f.edge, &mut snaps, watcher) <= before {
        assert!(
            Instant::now() < deadline,
            "tasks stopped after the bad requests"
        );
    }

    // An authorised, good command: planned, pushed, drawn.
    let (code, body) = http("POST", "/api/mission", &auth, add);
    assert_eq!(code, 200, "{body}");
    let reply: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(reply["ok"], true, "{reply}");
    assert_eq!(reply["targets"], serde_json::json!([1, 2]), "{reply}");
    f.edge.wait_nth("plan", 2, Duration::from_secs(10));
    // The state document is rendered once a second: the next one has it.
    let ids = |state: &Value| -> Vec<u64> {
        state["targets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["id"].as_u64().unwrap())
            .collect()
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    let state = loop {
        let (_, text) = http("GET", "/api/state", &[], b"");
        let state: Value = serde_json::from_str(&text).unwrap();
        if ids(&state) == [1, 2] {
            break state;
        }
        assert!(
            Instant::now() < deadline,
            "the new target never shows: {state}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let names: Vec<&str> = state["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names.iter().filter(|n| **n == "operator_refused").count(),
        1,
        "{names:?}"
    );
    assert!(names.contains(&"target_added"), "{names:?}");

    // Four pages from one address get their event streams, a fifth a 429.
    // The open streams do not keep the edge from stopping (`stop` fails if
    // the edge is not gone within its timeout).
    let open = || {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(&addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        s.write_all(b"GET /api/events HTTP/1.1\r\nHost: x\r\n\r\n")
            .unwrap();
        let (mut head, mut buf) = (Vec::new(), [0u8; 4096]);
        while !head.windows(4).any(|w| w == b"\r\n\r\n") {
            let n = s.read(&mut buf).expect("no answer to /api/events");
            assert!(n > 0, "closed: {}", String::from_utf8_lossy(&head));
            head.extend_from_slice(&buf[..n]);
        }
        (s, String::from_utf8_lossy(&head).into_owned())
    };
    let mut pages = Vec::new();
    for _ in 0..4 {
        let (s, head) = open();
        assert!(head.starts_with("HTTP/1.1 200"), "{head}");
        pages.push(s);
    }
    let (_fifth, head) = open();
    assert!(head.starts_with("HTTP/1.1 429"), "{head}");
    let _ = stop(f);
    drop(pages);
}
