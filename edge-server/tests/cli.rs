//! The real `a2uav-edge` binary: help and configuration errors.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

fn edge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_a2uav-edge"))
}

#[test]
fn help_lists_the_subcommands() {
    let out = edge().arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for sub in ["serve", "analyze", "plan", "push", "certs", "validate"] {
        assert!(help.contains(sub), "help lacks {sub}:\n{help}");
    }
}

#[test]
fn wrong_field_in_edge_toml_is_named() {
    let dir = std::env::temp_dir().join(format!("a2uav-edge-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("edge-bad.toml");
    std::fs::write(&cfg, "listen = \"127.0.0.1:0\"\nworkers = \"two\"\n").unwrap();
    let out = edge()
        .args(["validate", "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("edge-bad.toml") && err.contains("workers"),
        "{err}"
    );
}

#[test]
fn missing_deadline_is_explained() {
    let out = edge().args(["validate"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("no deadline"), "{err}");
}

/// A small Q table on disk (two scenarios, every level).
fn write_q(dir: &std::path::Path) -> std::path::PathBuf {
    let q = a2uav_common::planning::qtable::QTable::synthetic(&[("maritime", 0.2), ("tools", 0.7)]);
    let p = dir.join("q.json");
    std::fs::write(&p, q.to_json()).unwrap();
    p
}

#[test]
fn plan_writes_validated_formations_and_drawings() {
    let dir = std::env::temp_dir().join(format!("a2uav-plan-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let q = write_q(&dir);
    let out = edge()
        .args([
            "plan",
            "--random-mission",
            "seed=3,uavs=40,targets=4",
            "--qtable",
        ])
        .arg(&q)
        .arg("--all")
        .arg("--out")
        .arg(dir.join("plans"))
        .arg("--svg")
        .arg(dir.join("plans/f.svg"))
        .arg("--qgc")
        .arg(dir.join("qgc"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for planner in ["greedy", "greedy-archive", "stba-h", "stba-m", "stba-l"] {
        assert!(stdout.contains(planner), "{stdout}");
        let plan: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("plans/{planner}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(plan["uavs"].as_array().unwrap().len(), 40);
        assert!(plan["edge"]["x"].is_number() && plan["r_com"] == 16.0);
        let svg = std::fs::read_to_string(dir.join(format!("plans/{planner}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{planner}.svg");
    }
    // One QGroundControl plan per active UAV, waypoint first.
    let qgc: Vec<_> = std::fs::read_dir(dir.join("qgc"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(
        qgc.iter()
            .any(|p| p.to_str().unwrap().contains("greedy-uav-")),
        "{qgc:?}"
    );
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&qgc[0]).unwrap()).unwrap();
    assert_eq!(plan["fileType"], "Plan");
    assert_eq!(plan["mission"]["items"][0]["command"], 16);
    // A scenario the Q table lacks is an error naming it.
    let out = edge()
        .args([
            "plan",
            "--random-mission",
            "seed=1,uavs=5,targets=2,scenario=pets",
            "--qtable",
        ])
        .arg(&q)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("\"pets\""));
}

#[test]
fn shipped_small_mission_plans_with_every_planner() {
    let dir = std::env::temp_dir().join(format!("a2uav-plan-small-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let q = write_q(&dir);
    let mission = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/mission-small.toml");
    // The shipped mission uses scenarios the test table lacks: rename them.
    let text = std::fs::read_to_string(mission)
        .unwrap()
        .replace("\"search-and-rescue\"", "\"maritime\"");
    let m = dir.join("mission.toml");
    std::fs::write(&m, text).unwrap();
    let out = edge()
        .arg("plan")
        .arg("--mission")
        .arg(&m)
        .arg("--qtable")
        .arg(&q)
        .args([
            "--planner",
            "opt",
            "--planner",
            "greedy",
            "--time-limit",
            "20",
        ])
        .arg("--out")
        .arg(dir.join("plans"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let opt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("plans/opt.json")).unwrap())
            .unwrap();
    assert!(
        opt["mip_gap"].as_f64().unwrap() <= 0.01 + 1e-9,
        "{}",
        opt["mip_gap"]
    );
    // A target outside the area is refused, naming the field.
    let bad = std::fs::read_to_string(&m)
        .unwrap()
        .replace("x = 95.0", "x = 950.0");
    std::fs::write(&m, bad).unwrap();
    let out = edge()
        .arg("plan")
        .arg("--mission")
        .arg(&m)
        .arg("--qtable")
        .arg(&q)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("mission.toml: field `target[2]`") && err.contains("outside"),
        "{err}"
    );
}

#[test]
fn certs_init_then_issue_and_errors_that_say_what_to_do() {
    let dir = std::env::temp_dir().join(format!("a2uav-edge-certs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let d = dir.to_str().unwrap();
    let out = edge()
        .args(["certs", "issue", "3", "--dir", d])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("ca.pem") && err.contains("certs init"),
        "{err}"
    );
    let out = edge().args(["certs", "init", "--dir", d]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in ["ca.pem", "ca.key", "edge.pem", "edge.key"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let out = edge()
        .args(["certs", "issue", "3", "--dir", d])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(dir.join("uav-3.pem").exists() && dir.join("uav-3.key").exists());
    let out = edge()
        .args(["certs", "issue", "three", "--dir", d])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected a UAV id or `edge`"));
    let out = edge().args(["certs", "init", "--dir", d]).output().unwrap();
    assert!(
        !out.status.success(),
        "a second CA over the first is refused"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plan_check_accepts_a_planned_formation_and_names_each_violation_of_an_edited_one() {
    let dir = std::env::temp_dir().join(format!("a2uav-plan-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let q = write_q(&dir);
    let (mission, plan) = (dir.join("mission.json"), dir.join("plan.json"));
    let out = edge()
        .args([
            "plan",
            "--random-mission",
            "seed=5,uavs=30,targets=3",
            // Water-filling levels: nothing overloaded, so the strict check
            // passes. (The printed Alg. 2 of `greedy` declares a target
            // overloaded here, which `plan check` refuses unless told
            // --allow-declared-overload.)
            "--planner",
            "greedy-archive",
            "--qtable",
        ])
        .arg(&q)
        .arg("--save-mission")
        .arg(&mission)
        .arg("--out")
        .arg(&plan)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let check = |p: &std::path::Path| {
        edge()
            .args(["plan", "check", "--plan"])
            .arg(p)
            .arg("--mission")
            .arg(&mission)
            .arg("--qtable")
            .arg(&q)
            .output()
            .unwrap()
    };
    let ok = check(&plan);
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert_eq!(ok.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("valid for"), "{stdout}");

    // Hand edits: the first active UAV is moved 1 km away, and a UAV that
    // is not in the fleet is added.
    let mut f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    let uavs = f["uavs"].as_array_mut().unwrap();
    let moved = uavs
        .iter_mut()
        .find(|u| u["role"] != "idle")
        .expect("an active UAV");
    moved["x"] = serde_json::json!(1000.0);
    let id = moved["id"].as_u64().unwrap();
    let mut stranger = uavs[0].clone();
    stranger["id"] = serde_json::json!(999);
    uavs.push(stranger);
    let edited = dir.join("edited.json");
    std::fs::write(&edited, f.to_string()).unwrap();
    let bad = check(&edited);
    let stdout = String::from_utf8_lossy(&bad.stdout);
    assert_eq!(bad.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("UAV 999 is planned but not in the mission's fleet"),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("UAV {id}: link of")) && stdout.contains("exceeds r_com"),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .all(|l| l.starts_with(edited.to_str().unwrap())),
        "{stdout}"
    );

    // A file that is not a plan is an error (exit 2) naming the file.
    let out = check(&mission);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a plan"));
}
