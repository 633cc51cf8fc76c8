//! The whole data plane on loopback: a real edge and four real agents (two
//! relays, two watchers; a 2-hop tree), replaying the shared ImageNet sample
//! for two scenarios at two compression levels; once over TCP and once over
//! QUIC with mutual TLS from a fleet CA.
//!
//! Asserts that every generated task is accounted for (delivered at the
//! edge or dropped with a reason at some UAV), that the accuracy the edge
//! reports matches the offline accuracy of the same images at the same
//! level, and that every process exits cleanly on SIGTERM.
//!
//! Needs `deploy/setup.sh` (ONNX Runtime + model) and the shared dataset.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use a2uav_agent::encoder::JpegEncoder;
use a2uav_common::CompressionLevel;
use a2uav_common::config::load_toml;
use a2uav_common::planning::labels::wnid_of_file_name;
use a2uav_common::planning::scenario::Scenarios;
use a2uav_edge::classifier::Classifier;
use a2uav_tests::{
    Daemon, TempDir, bin, datasets, free_port, repo, sample, scrape, scrape_families, start_edge,
};
use serde_json::Value;

const TASKS: u64 = 40;

struct Watcher {
    id: u32,
    relay: u32,
    target: u32,
    scenario: &'static str,
    level: u32,
}

const WATCHERS: [Watcher; 2] = [
    Watcher {
        id: 3,
        relay: 1,
        target: 1,
        scenario: "maritime",
        level: 10,
    },
    Watcher {
        id: 4,
        relay: 2,
        target: 2,
        scenario: "wildlife",
        level: 60,
    },
];

/// How every hop carries its tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Link {
    Tcp,
    Quic,
    /// TCP with TLS 1.3 and the fleet CA (`[tcp] tls = true`).
    Tls,
}

fn fleet_toml(link: Link) -> String {
    let mut s = String::from("deadline_ms = 1000\n[edge]\ndata_addr = \"127.0.0.1:1\"\n");
    let transport = match link {
        Link::Quic => {
            s += "[quic]\ncerts = \"certs\"\n";
            "transport = \"quic\"\n"
        }
        Link::Tls => {
            s += "[certs]\ndir = \"certs\"\n[tcp]\ntls = true\n";
            ""
        }
        Link::Tcp => "",
    };
    for relay in [1, 2] {
        s += &format!(
            "[[uav]]\nid = {relay}\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n{transport}"
        );
    }
    for w in &WATCHERS {
        s += &format!(
            "[[uav]]\nid = {}\ndata_addr = \"127.0.0.1:0\"\nnext_hop = {}\nrole = \"watch\"\ntarget = {}\nscenario = \"{}\"\nlevel = {}\n{transport}",
            w.id, w.relay, w.target, w.scenario, w.level
        );
    }
    s
}

/// The fleet CA and a certificate per node, made by the real CLI.
fn make_certs(dir: &TempDir) {
    let certs = dir.path("certs");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin("a2uav-edge"))
            .arg("certs")
            .args(args)
            .arg("--dir")
            .arg(&certs)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&["init"]);
    for id in ["1", "2", "3", "4"] {
        run(&["issue", id]);
    }
}

/// Per-image (class index, correct?) of a scenario's images at `level`,
/// computed the way the agent and edge do it but without any network.
fn offline_correct(clf: &mut Classifier, scenario: &str, level: u32) -> Vec<(u16, bool)> {
    let scenarios: Scenarios = load_toml(&repo().join("config/scenarios.toml")).unwrap();
    let classes = scenarios.classes(scenario).unwrap().unwrap().to_vec();
    let mut enc = JpegEncoder::new().unwrap();
    let mut out = Vec::new();
    let mut paths: Vec<_> = std::fs::read_dir(datasets().join("imagenet-sample"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    for p in paths {
        let name = p.file_name().unwrap().to_str().unwrap().to_owned();
        let Some(wnid) = wnid_of_file_name(&name) else {
            continue;
        };
        if !classes.iter().any(|c| c == wnid) {
            continue;
        }
        let img = image::open(&p).unwrap().to_rgb8();
        let jpeg = enc
            .encode(&img, CompressionLevel::new(level).unwrap())
            .unwrap();
        let pred = clf.classify_jpegs(&[&jpeg]).unwrap().remove(0).unwrap();
        let truth = clf.labels().class_of(wnid).unwrap();
        out.push((truth, pred.class == truth));
    }
    assert!(!out.is_empty(), "no images for {scenario}");
    out
}

fn dropped_total(stats: &Value) -> u64 {
    stats["dropped"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum()
}

#[test]
fn two_hop_fleet_accounts_for_every_task() {
    two_hop_fleet(Link::Tcp);
}

/// The same fleet and the same assertions, every hop over QUIC with mutual TLS.
#[test]
fn two_hop_fleet_over_quic_accounts_for_every_task() {
    two_hop_fleet(Link::Quic);
}

/// The same fleet and the same assertions, every hop TCP with TLS 1.3.
#[test]
fn two_hop_fleet_over_tls_accounts_for_every_task() {
    two_hop_fleet(Link::Tls);
}

fn two_hop_fleet(link: Link) {
    let quic = link == Link::Quic;
    let dir = TempDir::new(&format!("loopback-{link:?}"));
    if link != Link::Tcp {
        make_certs(&dir);
    }
    let fleet = dir.path("fleet.toml");
    std::fs::write(&fleet, fleet_toml(link)).unwrap();
    let fleet_arg = fleet.display().to_string();

    // The TLS run also serves Prometheus metrics (edge and watcher 3).
    let metrics = link == Link::Tls;
    let edge_http = format!("127.0.0.1:{}", free_port());
    let mut edge_args = vec!["--fleet", &fleet_arg, "--max-batch", "8"];
    if metrics {
        edge_args.extend(["--http", &edge_http]);
    }
    let (mut edge, edge_addr) = start_edge(&dir, &edge_args);
    let listening = edge.wait_event("listening", Duration::from_secs(1));
    if metrics {
        let at = edge.wait_event("metrics_listening", Duration::from_secs(1));
        assert_eq!(at["addr"], edge_http.as_str());
        // Before any traffic: the fleet's counters exist and are zero.
        let before = scrape(&edge_http);
        assert_eq!(
            sample(&before, "a2uav_tasks_delivered_total", &[]),
            Some(0.0)
        );
        assert_eq!(
            sample(&before, "a2uav_task_arrival_latency_seconds_count", &[]),
            Some(0.0)
        );
    }
    assert_eq!(listening["quic"], link != Link::Tcp, "{listening}");
    assert_eq!(listening["tls"], link == Link::Tls, "{listening}");

    let agent = bin("a2uav-agent");
    let common = |id: u32, upstream: &str| -> Vec<String> {
        vec![
            "--fleet".into(),
            fleet_arg.clone(),
            "--id".into(),
            id.to_string(),
            "--upstream".into(),
            upstream.into(),
        ]
    };
    let mut relays = Vec::new();
    let mut relay_addr = std::collections::HashMap::new();
    for id in [1u32, 2] {
        let mut d = Daemon::start(
            &format!("uav{id}"),
            &agent,
            &common(id, &edge_addr),
            &dir.0,
            &[],
        );
        let ev = d.wait_event("listening", Duration::from_secs(30));
        relay_addr.insert(id, ev["data_addr"].as_str().unwrap().to_owned());
        relays.push(d);
    }
    let mut watchers = Vec::new();
    let watcher_http = format!("127.0.0.1:{}", free_port());
    for w in &WATCHERS {
        let mut args = common(w.id, &relay_addr[&w.relay]);
        if metrics && w.id == WATCHERS[0].id {
            args.extend(["--http".to_string(), watcher_http.clone()]);
        }
        args.extend(
            [
                "--dataset",
                &datasets().join("imagenet-sample").display().to_string(),
                "--labels",
                &datasets()
                    .join("imagenet-classes.tsv")
                    .display()
                    .to_string(),
                "--scenarios",
                &repo().join("config/scenarios.toml").display().to_string(),
                "--tasks",
                &TASKS.to_string(),
                "--fps",
                "20",
            ]
            .map(String::from),
        );
        let mut d = Daemon::start(&format!("uav{}", w.id), &agent, &args, &dir.0, &[]);
        d.wait_event("listening", Duration::from_secs(30));
        watchers.push(d);
    }
    for d in &mut watchers {
        let done = d.wait_event("generation_done", Duration::from_secs(120));
        assert_eq!(done["generated"], TASKS);
    }
    let mut watcher_sent_seen = 0.0;
    let mut watcher_families = Vec::new();
    if metrics {
        let w = &WATCHERS[0];
        let page = scrape(&watcher_http);
        let uav = w.id.to_string();
        let uav = [("uav", uav.as_str())];
        assert_eq!(
            sample(&page, "a2uav_agent_tasks_generated_total", &uav),
            Some(TASKS as f64)
        );
        let target = w.target.to_string();
        assert_eq!(
            sample(
                &page,
                "a2uav_agent_level",
                &[uav[0], ("target", target.as_str())]
            ),
            Some(f64::from(w.level))
        );
        watcher_sent_seen = sample(&page, "a2uav_agent_tasks_sent_total", &uav).unwrap();
        watcher_families = scrape_families(&watcher_http);
        // Traffic moves the edge's counters (polled: the first tasks may
        // still be on their way or in inference).
        let until = std::time::Instant::now() + Duration::from_secs(30);
        while sample(&scrape(&edge_http), "a2uav_tasks_delivered_total", &[]).unwrap() == 0.0 {
            assert!(
                std::time::Instant::now() < until,
                "no delivery on the edge's page"
            );
            std::thread::sleep(Duration::from_millis(100)); // poll interval
        }
    }

    // Stop leaves first so every hop can drain what its children sent.
    let mut stats = Vec::new();
    for d in watchers.iter_mut().chain(relays.iter_mut()) {
        let status = d.terminate(Duration::from_secs(20));
        assert!(
            status.success(),
            "{} exited with {status}; log:\n{}",
            d.name,
            d.log_text()
        );
        let ev = d.events_named("stats");
        assert_eq!(ev.len(), 1, "{}: one stats event", d.name);
        stats.push(ev[0]["stats"].clone());
    }
    // Once every task the agents did not drop has been classified, the
    // page holds the final tally (polled: the last inferences may still run).
    let mut last_page = Vec::new();
    if metrics {
        let sent_to_edge: u64 = stats
            .iter()
            .map(|s| s["generated"].as_u64().unwrap())
            .sum::<u64>()
            - stats.iter().map(dropped_total).sum::<u64>();
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            last_page = scrape(&edge_http);
            let delivered = sample(&last_page, "a2uav_tasks_delivered_total", &[]).unwrap();
            if delivered as u64 == sent_to_edge {
                break;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "the edge's page says {delivered} delivered, the agents sent {sent_to_edge}"
            );
            std::thread::sleep(Duration::from_millis(100)); // poll interval
        }
        let w = &stats[0];
        assert!(w["sent"].as_f64().unwrap() >= watcher_sent_seen, "{w}");
        // Every metric the shipped Grafana dashboard and Prometheus alerts
        // query is one the daemons expose.
        let mut exposed = scrape_families(&edge_http);
        exposed.extend(watcher_families.iter().cloned());
        for file in [
            "deploy/grafana/a2uav-mission.json",
            "deploy/prometheus/alerts.yml",
        ] {
            let text = std::fs::read_to_string(repo().join(file)).unwrap();
            let mut queried = 0;
            for (i, _) in text.match_indices("a2uav_") {
                let name: String = text[i..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if name == "a2uav_" || name.starts_with("a2uav_mission") {
                    continue; // the dashboard's uid, not a metric
                }
                queried += 1;
                let known = exposed.iter().any(|(family, kind)| {
                    let suffixes: &[&str] = match kind.as_str() {
                        "counter" => &["_total"],
                        "histogram" => &["_bucket", "_count", "_sum"],
                        _ => &[""],
                    };
                    suffixes.iter().any(|s| name == format!("{family}{s}"))
                });
                assert!(known, "{file} queries {name}, which no daemon exposes");
            }
            assert!(queried >= 5, "{file}: only {queried} metrics found");
        }
    }
    let status = edge.terminate(Duration::from_secs(60));
    assert!(
        status.success(),
        "edge exited with {status}; log:\n{}",
        edge.log_text()
    );
    let report = edge
        .events_named("report")
        .pop()
        .expect("edge report event");
    if metrics {
        // The counters agree exactly with the report written at shutdown.
        let page = &last_page;
        for (what, key) in [
            ("delivered", "delivered"),
            ("accomplished", "accomplished"),
            ("expired", "expired"),
            ("misclassified", "misclassified"),
            ("undecodable", "undecodable"),
        ] {
            let total = sample(page, &format!("a2uav_tasks_{what}_total"), &[]);
            assert_eq!(total, report["overall"][key].as_f64(), "{what}");
            for (t, c) in report["per_target"].as_object().unwrap() {
                let v = sample(
                    page,
                    &format!("a2uav_target_tasks_{what}_total"),
                    &[("target", t)],
                );
                assert_eq!(v, c[key].as_f64(), "{what} of target {t}");
            }
            for (u, c) in report["per_uav"].as_object().unwrap() {
                let v = sample(
                    page,
                    &format!("a2uav_uav_tasks_{what}_total"),
                    &[("uav", u)],
                );
                assert_eq!(v, c[key].as_f64(), "{what} of UAV {u}");
            }
        }
        assert_eq!(
            sample(page, "a2uav_task_arrival_latency_seconds_count", &[]),
            report["arrival_latency"]["count"].as_f64()
        );
        assert_eq!(
            sample(
                page,
                "a2uav_task_arrival_latency_seconds_bucket",
                &[("le", "+Inf")]
            ),
            report["overall"]["delivered"].as_f64()
        );
        assert_eq!(
            sample(page, "a2uav_bad_connections_total", &[]),
            report["bad_connections"].as_f64()
        );
    }
    let on_disk: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("report.json")).unwrap()).unwrap();
    assert_eq!(
        on_disk["overall"], report["overall"],
        "report file and event agree"
    );

    // Every task is delivered or dropped with a reason, and nothing else.
    let generated: u64 = stats.iter().map(|s| s["generated"].as_u64().unwrap()).sum();
    let dropped: u64 = stats.iter().map(dropped_total).sum();
    let delivered = report["overall"]["delivered"].as_u64().unwrap();
    assert_eq!(generated, 2 * TASKS);
    assert_eq!(
        delivered + dropped,
        generated,
        "delivered {delivered} + dropped {dropped} != generated {generated}; stats {stats:?}"
    );
    assert_eq!(report["bad_connections"], 0);
    if link != Link::Tcp {
        let said = if quic {
            "QUIC connected to next hop"
        } else {
            "tls=true"
        };
        for (d, s) in watchers.iter().chain(relays.iter()).zip(&stats) {
            let log = d.log_text();
            assert!(
                log.lines()
                    .any(|l| l.contains("connected to next hop") && l.contains(said)),
                "{}: {log}",
                d.name
            );
            assert!(s["sent"].as_u64().unwrap() > 0, "{}: {s}", d.name);
        }
    }
    // Every daemon with a plain TCP listener says so at start-up.
    for (name, log) in std::iter::once(("edge".to_string(), edge.log_text())).chain(
        watchers
            .iter()
            .chain(relays.iter())
            .map(|d| (d.name.clone(), d.log_text())),
    ) {
        assert_eq!(
            log.contains("plain TCP: unauthenticated"),
            link != Link::Tls,
            "{name}: {log}"
        );
    }
    if link == Link::Tls {
        // Both relays reached the edge over TLS, as who they are.
        let log = edge.log_text();
        for id in [1, 2] {
            assert!(
                log.lines().any(|l| l.contains("UAV connected (TLS)")
                    && l.contains(&format!("identity=UAV {id}"))),
                "{log}"
            );
        }
    }
    // Relays forwarded what they received.
    for s in &stats[2..] {
        assert_eq!(
            s["relayed_in"].as_u64().unwrap(),
            s["sent"].as_u64().unwrap() + dropped_total(s),
            "relay {s}"
        );
    }

    // Accuracy at the edge matches the offline accuracy of the same images
    // at the same level, within sampling error (tasks sample images uniformly).
    let mut clf =
        Classifier::load(&repo().join("config/models/efficientnet-lite0.toml"), 0).unwrap();
    for w in &WATCHERS {
        let per_image = offline_correct(&mut clf, w.scenario, w.level);
        let p = per_image.iter().filter(|(_, c)| *c).count() as f64 / per_image.len() as f64;
        let c = &report["per_uav"][w.id.to_string()];
        let n = c["labelled"].as_u64().unwrap() as f64;
        assert!(
            n >= TASKS as f64 * 0.9,
            "UAV {}: only {n} labelled tasks arrived",
            w.id
        );
        let observed = c["correct"].as_u64().unwrap() as f64 / n;
        let tol = 4.0 * (p * (1.0 - p) / n).sqrt() + 1e-9;
        eprintln!(
            "UAV {} ({}, level {}): edge accuracy {observed:.3}, offline {p:.3} over {} images, tol {tol:.3}",
            w.id,
            w.scenario,
            w.level,
            per_image.len()
        );
        assert!(
            (observed - p).abs() <= tol,
            "UAV {}: edge accuracy {observed:.3} vs offline {p:.3} (tolerance {tol:.3})",
            w.id
        );
        assert_eq!(
            report["per_target"][w.target.to_string()]["delivered"],
            c["delivered"]
        );
        // Encoding is deterministic and the sample has one image per class,
        // so per class the edge must agree with the offline answer exactly.
        for (class, correct) in &per_image {
            let pc = &report["per_class"][class.to_string()];
            if pc.is_null() {
                continue; // not sampled
            }
            let expect = if *correct {
                pc["labelled"].clone()
            } else {
                Value::from(0)
            };
            assert_eq!(
                pc["correct"], expect,
                "class {class} at level {}: {pc}",
                w.level
            );
        }
    }
}
