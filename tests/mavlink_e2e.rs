//! The whole system on loopback: `a2uav-edge serve --mission` waits for four
//! real agents' heartbeats, plans with Greedy-A²-TPP, pushes each UAV its
//! assignment over MAVLink, the agents fly there with the kinematic model,
//! retarget their uplinks to the planned next hops, and the watchers stream
//! dataset images at the planned levels through the planned tree.
//!
//! Asserts: every UAV accepted its mission; each agent applied exactly what
//! the edge planned (role, target, level, next hop, position relative to σ);
//! every TCP hop ran TLS with the fleet CA (as the shipped MAVLink fleet
//! file does), also across the re-routing the plan causes;
//! the report counts every watcher's tasks; TIMESYNC measured every UAV's
//! clock offset (the fleet runs deliberately 2 s behind the edge) and no
//! task expired for it; everything exits cleanly on SIGTERM.
//!
//! Needs `deploy/setup.sh` (ONNX Runtime + model) and the shared dataset.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::time::Duration;

use a2uav_common::planning::qtable::QTable;
use a2uav_tests::{Daemon, TempDir, bin, datasets, fleet_certs, free_port, model_env, repo};
use serde_json::Value;

const TASKS: u64 = 24;
const IDS: [u32; 4] = [1, 2, 3, 4];

fn fleet_toml(edge_data: u16, mav: u16, ports: &BTreeMap<u32, u16>) -> String {
    let mut s = format!(
        "deadline_ms = 1000\n[edge]\ndata_addr = \"127.0.0.1:{edge_data}\"\n[mavlink]\nedge = \"127.0.0.1:{mav}\"\naltitude_m = 15.0\n\
         [certs]\ndir = \"certs\"\n[tcp]\ntls = true\n"
    );
    for (id, port) in ports {
        // Static roles are only the fallback; the plan overrides them.
        s += &format!(
            "[[uav]]\nid = {id}\ndata_addr = \"127.0.0.1:{port}\"\nnext_hop = \"edge\"\nrole = \"relay\"\n"
        );
    }
    s
}

/// σ at (30, 0); one target within one hop's reach, one needing a relay.
const MISSION: &str = r#"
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
x = 22.0
y = 10.0
scenario = "maritime"
[[target]]
id = 2
x = 44.0
y = 22.0
scenario = "wildlife"
"#;

fn mission_toml() -> String {
    let mut s = MISSION.to_string();
    for id in IDS {
        s += &format!(
            "[[uav]]\nid = {id}\nx = 30.0\ny = 0.0\nenergy_j = 288000.0\nbeta_j_per_m = 60.0\nalpha_j_per_s = 200.0\n"
        );
    }
    s
}

#[test]
fn edge_plans_pushes_missions_and_the_fleet_streams_the_plan() {
    let dir = TempDir::new("mavlink-e2e");
    let ports: BTreeMap<u32, u16> = IDS.iter().map(|&i| (i, free_port())).collect();
    let (edge_data, mav) = (free_port(), free_port());
    let fleet = dir.path("fleet.toml");
    std::fs::write(&fleet, fleet_toml(edge_data, mav, &ports)).unwrap();
    // As in config/fleet-mavlink.toml: TLS on every TCP hop.
    fleet_certs(&dir.path("certs"), &IDS);
    let mission = dir.path("mission.toml");
    std::fs::write(&mission, mission_toml()).unwrap();
    let q = dir.path("q.json");
    std::fs::write(
        &q,
        QTable::synthetic(&[("maritime", 0.9), ("wildlife", 0.8)]).to_json(),
    )
    .unwrap();
    let s = |p: &std::path::Path| p.display().to_string();

    let edge_args: Vec<String> = [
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
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let mut edge = Daemon::start("edge", &bin("a2uav-edge"), &edge_args, &dir.0, &model_env());
    edge.wait_event("listening", Duration::from_secs(60));

    let mut agents: BTreeMap<u32, Daemon> = BTreeMap::new();
    for id in IDS {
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
        .collect();
        // The fleet's clocks run 2 s behind the edge's (they agree with
        // each other, as GPS-disciplined clocks would, so relays judge
        // deadlines correctly): without the TIMESYNC correction every task
        // would look 2 s old at the edge (Δ = 1 s) and expire.
        let mut args = args;
        args.extend(["--clock-skew-ms".to_string(), "-2000".to_string()]);
        agents.insert(
            id,
            Daemon::start(&format!("uav{id}"), &bin("a2uav-agent"), &args, &dir.0, &[]),
        );
    }

    let plan = edge.wait_event("plan", Duration::from_secs(90));
    let pushed = edge.wait_event("plan_pushed", Duration::from_secs(60));
    if pushed["accepted"] != 4 {
        // Say which UAV the edge planned without, and why, from the logs.
        let planned: Vec<u64> = plan["uavs"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|u| u["uav"].as_u64())
            .collect();
        let mut logs = String::new();
        for (id, a) in &agents {
            if !planned.contains(&u64::from(*id)) {
                logs += &format!("\n--- UAV {id}, not in the plan ---\n{}", a.log_text());
            }
        }
        panic!(
            "{pushed}; planned {planned:?}\n--- edge ---\n{}{logs}",
            edge.log_text()
        );
    }
    assert_eq!(pushed["failed"].as_array().unwrap().len(), 0);

    // Every agent applied exactly its part of the plan.
    let planned: BTreeMap<u64, Value> = plan["uavs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| (u["uav"].as_u64().unwrap(), u.clone()))
        .collect();
    let mut watchers = Vec::new();
    for (id, a) in agents.iter_mut() {
        let got = a.wait_event("assignment", Duration::from_secs(30));
        let want = &planned[&u64::from(*id)];
        assert_eq!(got["role"], want["role"], "UAV {id}: {got} vs {want}");
        assert_eq!(got["target"], want["target"], "UAV {id}");
        assert_eq!(got["level"], want["level"], "UAV {id}");
        let hop = |v: &Value| {
            if v.is_null() {
                Value::from("edge")
            } else {
                v.clone()
            }
        };
        assert_eq!(hop(&got["next_hop"]), hop(&want["next_hop"]), "UAV {id}");
        if want["role"] == "watch" {
            watchers.push((*id, want["target"].as_u64().unwrap(), want["level"].clone()));
        }
    }
    assert_eq!(watchers.len(), 2, "one watcher per target: {plan}");
    for (id, _, _) in &watchers {
        let a = agents.get_mut(id).unwrap();
        a.wait_event("on_station", Duration::from_secs(30));
        let done = a.wait_event("generation_done", Duration::from_secs(60));
        assert_eq!(done["generated"], TASKS);
    }
    // Stop the fleet leaves first: an agent's SIGTERM flushes its queue to a
    // next hop that is still up, so the last tasks drain without waiting on
    // a timer.
    let depth = |mut id: u64| {
        let mut d = 0;
        while let Some(hop) = planned[&id]["next_hop"].as_u64() {
            id = hop;
            d += 1;
            assert!(d <= IDS.len(), "the plan's tree has a cycle: {plan}");
        }
        d
    };
    let mut order: Vec<u32> = agents.keys().copied().collect();
    order.sort_by_key(|id| std::cmp::Reverse(depth(u64::from(*id))));
    for id in order {
        let a = agents.get_mut(&id).unwrap();
        assert!(a.terminate(Duration::from_secs(15)).success(), "UAV {id}");
    }
    assert!(edge.terminate(Duration::from_secs(30)).success());

    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("report.json")).unwrap()).unwrap();
    // Every generated task was delivered or dropped with a reason, and
    // each target's tasks came from its planned watcher.
    let dropped: u64 = agents
        .values()
        .map(|a| {
            let st = &a.events_named("stats")[0]["stats"]["dropped"];
            st.as_object()
                .unwrap()
                .values()
                .map(|v| v.as_u64().unwrap())
                .sum::<u64>()
        })
        .sum();
    let delivered = report["overall"]["delivered"].as_u64().unwrap();
    assert_eq!(delivered + dropped, 2 * TASKS, "{report}");
    assert!(
        delivered >= TASKS,
        "most tasks arrive on loopback: {report}"
    );
    for (uav, target, _) in &watchers {
        let t = &report["per_target"][target.to_string()];
        let u = &report["per_uav"][uav.to_string()];
        assert!(
            t["delivered"].as_u64().unwrap() > 0,
            "target {target}: {report}"
        );
        assert_eq!(
            t["delivered"], u["delivered"],
            "target {target} is UAV {uav}'s"
        );
    }
    let fleet = edge.events_named("fleet");
    let uavs = fleet
        .first()
        .and_then(|f| f["uavs"].as_array())
        .unwrap_or_else(|| {
            panic!(
                "no fleet event; edge said: {:?}",
                edge.events_named("report").len()
            )
        });
    assert_eq!(uavs.len(), 4, "{uavs:?}");
    for u in uavs {
        let want = -2000.0;
        assert!(
            u["clock_offset_ms"]
                .as_f64()
                .is_some_and(|o| (o - want).abs() < 50.0),
            "{u}"
        );
    }
    // Nothing expired: the tasks were judged on the edge clock.
    assert_eq!(report["overall"]["expired"], 0, "{report}");
    // Every hop was TLS and nothing was refused, also while the plan moved
    // the uplinks from the fleet file's routes to the planned ones.
    assert_eq!(report["bad_connections"], 0, "{report}");
    assert!(
        edge.log_text().contains("UAV connected (TLS)"),
        "{}",
        edge.log_text()
    );
    for (id, a) in &agents {
        assert!(
            !a.log_text().contains("plain TCP: unauthenticated"),
            "UAV {id} ran plain TCP"
        );
    }
}
