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
    for sub in ["serve", "analyze", "validate"] {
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
