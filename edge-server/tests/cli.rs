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
    let q = a2uav_common::qtable::QTable::synthetic(&[("maritime", 0.2), ("tools", 0.7)]);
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
    for planner in ["greedy", "stba-h", "stba-m", "stba-l"] {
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
