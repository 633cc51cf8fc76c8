//! Interop with independent MAVLink implementations (pymavlink, installed
//! by `deploy/setup.sh`): a pymavlink ground station uploads to our agent,
//! and our edge uploads to a pymavlink vehicle that loses messages,
//! re-requests items or refuses the mission. The Python peers live in
//! `tests/interop/`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Command, Output, Stdio};
use std::time::Duration;

use a2uav_common::planning::qtable::QTable;
use a2uav_tests::{Daemon, TempDir, bin, free_port, python, repo};
use serde_json::Value;

fn lines(out: &Output) -> Vec<Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn step<'a>(v: &'a [Value], name: &str) -> &'a Value {
    v.iter()
        .find(|s| s["step"] == name)
        .unwrap_or_else(|| panic!("no step {name} in {v:?}"))
}

fn script(name: &str) -> String {
    repo()
        .join("tests/interop")
        .join(name)
        .display()
        .to_string()
}

fn agent(dir: &TempDir, fleet: &str, port: u16, extra: &[&str]) -> Daemon {
    let mut args: Vec<String> = [
        "--fleet",
        fleet,
        "--id",
        "3",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--listen",
        "127.0.0.1:0",
        "--upstream",
        "127.0.0.1:1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    let mut a = Daemon::start("agent", &bin("a2uav-agent"), &args, &dir.0, &[]);
    a.wait_event("listening", Duration::from_secs(20));
    a
}

#[test]
fn pymavlink_ground_station_uploads_a_mission_the_agent_applies() {
    let dir = TempDir::new("interop-gcs");
    let port = free_port();
    let fleet = repo()
        .join("config/fleet-loopback.toml")
        .display()
        .to_string();
    let mut a = agent(&dir, &fleet, port, &[]);
    let out = Command::new(python())
        .args([script("gcs_upload.py"), port.to_string(), "3".into()])
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    let steps = lines(&out);
    assert!(out.status.success(), "{steps:?}");
    let hb = step(&steps, "heartbeat");
    assert_eq!(hb["component"], 191);
    assert_eq!(hb["type"], 18, "MAV_TYPE_ONBOARD_CONTROLLER");
    assert_eq!(hb["autopilot"], 8, "MAV_AUTOPILOT_INVALID");
    assert_eq!(step(&steps, "good")["ack"], 0, "MAV_MISSION_ACCEPTED");
    assert_eq!(step(&steps, "other")["answered"], false);
    assert_eq!(
        step(&steps, "badparam")["ack"],
        8,
        "MAV_MISSION_INVALID_PARAM3"
    );
    // Read back as a ground station does on connect: the accepted mission
    // (the refused one changed nothing).
    let d = step(&steps, "download");
    assert_eq!(d["count"], 3, "{d}");
    assert_eq!(d["commands"], serde_json::json!([16, 178, 31010]), "{d}");
    assert_eq!(d["level"], 35.0, "{d}");
    assert_eq!(d["x"], d["want_x"], "{d}");
    assert_eq!(step(&steps, "timesync")["answered"], true);
    let t = step(&steps, "telemetry");
    assert_eq!(t["position"], true);
    assert!(
        t["battery"]
            .as_i64()
            .is_some_and(|b| (90..=100).contains(&b)),
        "{t}"
    );

    // A2_LEVEL through the parameter protocol, as QGroundControl speaks it.
    let l = step(&steps, "param_list");
    assert_eq!(l["ids"], serde_json::json!(["A2_LEVEL"]), "{l}");
    assert_eq!(
        (l["count"].as_u64(), l["value"].as_f64()),
        (Some(1), Some(35.0)),
        "{l}"
    );
    let set = step(&steps, "param_set");
    assert_eq!(set["value"], 60.0, "{set}");
    assert_eq!(set["type"], 9, "MAV_PARAM_TYPE_REAL32");
    assert_eq!(
        step(&steps, "param_bad")["value"],
        60.0,
        "a refused set echoes the level in force"
    );
    assert_eq!(step(&steps, "link")["seen"], true, "the A2_LINK report");

    assert!(a.terminate(Duration::from_secs(10)).success());
    let changed = a.events_named("level_changed");
    assert_eq!(changed.len(), 1, "{changed:?}");
    assert_eq!(
        (changed[0]["from"].as_u64(), changed[0]["to"].as_u64()),
        (Some(35), Some(60))
    );
    // The good mission was applied once; the refused one changed nothing.
    let applied = a.events_named("assignment");
    assert_eq!(applied.len(), 1, "{applied:?}");
    let got = &applied[0];
    assert_eq!(got["role"], "watch");
    assert_eq!(got["target"], 7);
    assert_eq!(got["level"], 35);
    assert_eq!(got["next_hop"], 4);
    let p = got["position"].as_array().unwrap();
    assert!((p[0].as_f64().unwrap() - 20.0).abs() < 0.05, "{got}");
    assert!((p[1].as_f64().unwrap() - 30.0).abs() < 0.05, "{got}");
    assert!(
        a.log_text().contains("INVALID_PARAM3"),
        "the refusal is logged"
    );
}

#[test]
fn signed_agent_ignores_unsigned_uploads_and_takes_signed_ones() {
    let dir = TempDir::new("interop-signed");
    let port = free_port();
    std::fs::write(dir.path("fleet.key"), "correct horse battery staple\n").unwrap();
    let base = std::fs::read_to_string(repo().join("config/fleet-loopback.toml")).unwrap();
    let fleet = dir.path("fleet.toml");
    let with_mavlink = base.replacen(
        "[[uav]]",
        &format!(
            "[mavlink]\nedge = \"127.0.0.1:{port}\"\nsigning_key_file = \"fleet.key\"\n\n[[uav]]"
        ),
        1,
    );
    std::fs::write(&fleet, with_mavlink).unwrap();
    let mut a = agent(&dir, &fleet.display().to_string(), port, &[]);
    let out = Command::new(python())
        .args([
            script("gcs_upload.py"),
            port.to_string(),
            "3".into(),
            "correct horse battery staple".into(),
        ])
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    let steps = lines(&out);
    assert!(out.status.success(), "{steps:?}");
    assert!(step(&steps, "unsigned")["ack"].is_null(), "{steps:?}");
    assert_eq!(step(&steps, "signed")["ack"], 0, "{steps:?}");
    assert!(a.terminate(Duration::from_secs(10)).success());
    assert_eq!(a.events_named("assignment").len(), 1);
    assert!(a.log_text().contains("unsigned or wrongly signed"));
}

/// A one-UAV plan for system 9 (written by the real `plan` command).
fn plan(dir: &TempDir) -> String {
    let q = dir.path("q.json");
    std::fs::write(&q, QTable::synthetic(&[("maritime", 0.9)]).to_json()).unwrap();
    let mission = dir.path("mission.toml");
    std::fs::write(
        &mission,
        "area = [40.0, 40.0]\nedge = { x = 20.0, y = 0.0 }\nr_com = 16.0\nr_sens = 1.0\nfps = 8.0\n\
         duration_s = 600.0\nalpha = 0.5\nlink = { kind = \"constant\", bytes_per_s = 2.5e6 }\n\
         [[target]]\nid = 1\nx = 24.0\ny = 8.0\nscenario = \"maritime\"\n\
         [[uav]]\nid = 9\nx = 20.0\ny = 0.0\nenergy_j = 288000.0\nbeta_j_per_m = 60.0\nalpha_j_per_s = 200.0\n",
    )
    .unwrap();
    let out = dir.path("plan.json");
    let st = Command::new(bin("a2uav-edge"))
        .args(["plan", "--mission"])
        .arg(&mission)
        .arg("--qtable")
        .arg(&q)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    out.display().to_string()
}

fn push_to_vehicle(mode: &str) -> (Output, Value, Value) {
    let dir = TempDir::new(&format!("interop-vehicle-{mode}"));
    let plan = plan(&dir);
    let port = free_port();
    let vehicle = Command::new(python())
        .args([
            script("vehicle.py"),
            port.to_string(),
            "9".into(),
            mode.into(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let push = Command::new(bin("a2uav-edge"))
        .args(["push", "--plan", &plan, "--wait-fleet-s", "10", "--mavlink"])
        .arg(format!("udpin:127.0.0.1:{port}"))
        .output()
        .unwrap();
    let v = vehicle.wait_with_output().unwrap();
    let report: Value = serde_json::from_slice(&v.stdout)
        .unwrap_or_else(|e| panic!("vehicle said {:?}: {e}", String::from_utf8_lossy(&v.stdout)));
    let planned: Value = serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    (push, report, planned)
}

#[test]
fn edge_uploads_to_a_pymavlink_vehicle_through_loss_and_rerequests() {
    let (push, v, planned) = push_to_vehicle("rerequest");
    let stdout = String::from_utf8_lossy(&push.stdout);
    assert!(
        push.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&push.stderr)
    );
    assert!(stdout.contains("UAV 9: accepted"), "{stdout}");
    assert_eq!(v["result"], "accepted");
    assert!(
        v["counts"].as_u64().unwrap() >= 2,
        "the lost COUNT was resent: {v}"
    );
    let items = v["items"].as_array().unwrap();
    assert_eq!(items.len(), 2, "{v}");
    assert_eq!(items[0]["command"], 16, "MAV_CMD_NAV_WAYPOINT");
    assert_eq!(items[0]["frame"], 3, "MAV_FRAME_GLOBAL_RELATIVE_ALT");
    assert_eq!(items[1]["command"], 31010, "MAV_CMD_USER_1");
    assert_eq!(items[1]["target_system"], 9);
    let u = &planned["uavs"][0];
    assert_eq!(items[1]["p1"], 1.0, "watch");
    assert_eq!(items[1]["p2"], 1.0, "target 1");
    assert_eq!(
        items[1]["p3"].as_f64(),
        u["level"].as_f64(),
        "planned level"
    );
    assert_eq!(items[1]["p4"], 0.0, "next hop: the edge");
}

#[test]
fn edge_reports_a_vehicle_that_refuses_the_mission() {
    let (push, v, _) = push_to_vehicle("reject");
    let stdout = String::from_utf8_lossy(&push.stdout);
    assert!(!push.status.success(), "{stdout}");
    assert!(
        stdout.contains("UAV 9: vehicle answered MAV_MISSION_NO_SPACE"),
        "{stdout}"
    );
    assert_eq!(v["result"], "rejected");
}

#[test]
fn agent_forwards_the_waypoint_to_an_autopilot_and_follows_it() {
    let dir = TempDir::new("interop-autopilot");
    let (gcs_port, ap_port) = (free_port(), free_port());
    let fleet = repo()
        .join("config/fleet-loopback.toml")
        .display()
        .to_string();
    let ap = format!("udpin:127.0.0.1:{ap_port}");
    let mut a = agent(&dir, &fleet, gcs_port, &["--autopilot", &ap]);
    let autopilot = Command::new(python())
        .args([
            script("vehicle.py"),
            ap_port.to_string(),
            "1".into(),
            "autopilot".into(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let gcs = Command::new(python())
        .args([script("gcs_upload.py"), gcs_port.to_string(), "3".into()])
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    assert_eq!(step(&lines(&gcs), "good")["ack"], 0);
    let ap = autopilot.wait_with_output().unwrap();
    let v: Value = serde_json::from_slice(&ap.stdout).unwrap();
    assert_eq!(v["result"], "accepted", "{v}");
    let cmds: Vec<u64> = v["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["command"].as_u64().unwrap())
        .collect();
    // The waypoint and MAVSDK's speed item go through; our USER_1 does not.
    assert_eq!(cmds, vec![16, 178], "{v}");
    let reached = a.wait_event("on_station", Duration::from_secs(20));
    let p = reached["position"].as_array().unwrap();
    assert!((p[0].as_f64().unwrap() - 20.0).abs() < 0.05, "{reached}");
    assert!((p[1].as_f64().unwrap() - 30.0).abs() < 0.05, "{reached}");
    assert!(a.terminate(Duration::from_secs(10)).success());
}
