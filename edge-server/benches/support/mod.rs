//! What the planner benches share: the measured Q table they plan with.

use a2uav_common::planning::qtable::QTable;

/// The Q table named on the command line (default `out/q/lite0.json` from
/// `a2uav-edge analyze`). Without it the bench stops and says how to make
/// one; `--synthetic` times on a synthetic table instead, and says so.
pub fn q_table(bench: &str) -> QTable {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // `cargo bench` runs this from `edge-server/`: a relative path that is
    // not there is taken from the workspace root, where the README's
    // commands write `out/`.
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let path = match args.iter().find(|a| a.ends_with(".json")) {
        Some(p) if std::path::Path::new(p).is_relative() && !std::path::Path::new(p).exists() => {
            format!("{root}/{p}")
        }
        Some(p) => p.clone(),
        None => format!("{root}/out/q/lite0.json"),
    };
    if args.iter().any(|a| a == "--synthetic") {
        println!("synthetic Q table (--synthetic): timings only, not the measured profile");
        return QTable::synthetic(&[("maritime", 0.3), ("tools", 0.8)]);
    }
    let read = std::fs::read_to_string(&path)
        .map_err(|e| e.to_string())
        .and_then(|t| QTable::from_json(&t).map_err(|e| e.to_string()));
    match read {
        Ok(q) => q,
        Err(e) => {
            eprintln!(
                "{bench}: {path}: {e}\n\
                 This bench plans with a measured Q table. Make it first:\n  \
                 a2uav-edge analyze --dataset ../shared/datasets/imagenet-sample --out out/q/lite0.json\n\
                 or pass one (`-- PATH.json`), or time on a synthetic table (`-- --synthetic`)."
            );
            std::process::exit(2);
        }
    }
}
