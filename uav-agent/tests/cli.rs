//! The real `a2uav-agent` binary: help, and configuration errors that name
//! the file, the field and what was expected.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_a2uav-agent"))
}

fn scratch(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("a2uav-agent-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn stderr_of(args: &[&str]) -> (i32, String) {
    let out = agent().args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_lists_the_flags() {
    let out = agent().arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--fleet",
        "--dataset",
        "--fps",
        "--tasks",
        "--upstream",
        "validate",
    ] {
        assert!(help.contains(flag), "help lacks {flag}:\n{help}");
    }
}

#[test]
fn wrong_field_in_agent_toml_is_named() {
    let cfg = scratch("agent-typo.toml", "fleet = \"fleet.toml\"\nfsp = 24\n");
    let (code, err) = stderr_of(&["--config", cfg.to_str().unwrap(), "--id", "1", "validate"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("agent-typo.toml") && err.contains("unknown field `fsp`"),
        "{err}"
    );
}

#[test]
fn fleet_cycle_is_named_with_file_and_field() {
    let fleet = scratch(
        "fleet-cycle.toml",
        "deadline_ms = 100\n[edge]\ndata_addr = \"127.0.0.1:7000\"\n\
         [[uav]]\nid = 1\ndata_addr = \"127.0.0.1:0\"\nnext_hop = 2\nrole = \"relay\"\n\
         [[uav]]\nid = 2\ndata_addr = \"127.0.0.1:0\"\nnext_hop = 1\nrole = \"relay\"\n",
    );
    let (code, err) = stderr_of(&["--fleet", fleet.to_str().unwrap(), "--id", "1", "validate"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("fleet-cycle.toml: field `uav[0].next_hop`"),
        "{err}"
    );
}

#[test]
fn out_of_range_flag_is_rejected() {
    let fleet = scratch(
        "fleet-ok.toml",
        "deadline_ms = 100\n[edge]\ndata_addr = \"127.0.0.1:7000\"\n\
         [[uav]]\nid = 1\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n",
    );
    let (code, err) = stderr_of(&[
        "--fleet",
        fleet.to_str().unwrap(),
        "--id",
        "1",
        "--fps",
        "0",
        "validate",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--fps") && err.contains("0 < fps <= 240"),
        "{err}"
    );
    let (code, out) = {
        let o = agent()
            .args(["--fleet", fleet.to_str().unwrap(), "--id", "1", "validate"])
            .output()
            .unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stdout).into_owned(),
        )
    };
    assert_eq!(code, 0);
    assert!(out.contains("configuration OK: UAV 1"), "{out}");
}

/// The shipped MAVLink fleet file (TLS on every TCP hop) validates once
/// its certificates exist, and without them says which file is missing.
#[test]
fn mavlink_fleet_and_mission_configs_validate() {
    use a2uav_common::wire::pki::{Identity, certs};
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let dir = std::env::temp_dir().join(format!("a2uav-cli-mavlink-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let fleet = dir.join("fleet-mavlink.toml");
    std::fs::copy(format!("{root}/config/fleet-mavlink.toml"), &fleet).unwrap();
    let mission = format!("{root}/config/mission-loopback.toml");
    let validate = || {
        agent()
            .args([
                "--fleet",
                fleet.to_str().unwrap(),
                "--id",
                "3",
                "--mission",
                &mission,
                "validate",
            ])
            .output()
            .unwrap()
    };
    let out = validate();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("[certs] dir") && err.contains("ca.pem"),
        "names the missing CA file: {err}"
    );
    certs::init(&dir.join("certs"), 30).unwrap();
    certs::issue(&dir.join("certs"), Identity::Uav(3), 30).unwrap();
    let out = validate();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_mavlink_settings_are_named() {
    let (code, err) = stderr_of(&[
        "--fleet",
        concat!(env!("CARGO_MANIFEST_DIR"), "/../config/fleet-loopback.toml"),
        "--id",
        "3",
        "--mavlink",
        "tcp:1.2.3.4:5",
        "validate",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--mavlink") && err.contains("unknown scheme"),
        "{err}"
    );
    let fleet = scratch(
        "fleet-bad-mavlink.toml",
        "deadline_ms = 100\n[edge]\ndata_addr = \"127.0.0.1:7000\"\n[mavlink]\nedge = \"somewhere\"\n\
         [[uav]]\nid = 1\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n",
    );
    let (code, err) = stderr_of(&["--fleet", fleet.to_str().unwrap(), "--id", "1", "validate"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("fleet-bad-mavlink.toml") && err.contains("mavlink.edge"),
        "{err}"
    );
}
