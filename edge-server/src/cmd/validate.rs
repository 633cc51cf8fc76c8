//! `validate`: checks an edge TOML and loads its model, so a bad field or a
//! missing execution provider shows before the daemon starts.

use std::path::PathBuf;

use super::*;

/// Loads the configuration and the model; prints what would run.
pub(crate) fn validate_command(
    config: Option<PathBuf>,
    settings: ServeSettings,
) -> anyhow::Result<()> {
    let cfg = serve_config(config.as_ref(), settings)?;
    let clf = a2uav_edge::classifier::Classifier::load(&cfg.model, 1)?;
    let used: Vec<&str> = clf.providers().iter().map(|p| p.name()).collect();
    println!(
        "configuration OK: model {} ({} classes, input {}) on {}, Δ = {} ms",
        clf.spec().name,
        clf.labels().len(),
        clf.spec().input_size,
        used.join(" > "),
        cfg.deadline_us / 1000
    );
    for (p, why) in &clf.providers().skipped {
        println!("  execution provider {} skipped: {why}", p.name());
    }
    Ok(())
}
