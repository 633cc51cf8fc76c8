//! `a2uav-edge push`: upload a saved plan over MAVLink.

use std::path::PathBuf;

use anyhow::Context;

use super::*;

#[derive(clap::Args, Debug)]
pub(crate) struct PushArgs {
    /// Plan JSON written by `a2uav-edge plan`.
    #[arg(long)]
    pub(crate) plan: PathBuf,
    /// Fleet TOML with a `[mavlink]` section (endpoint, home, altitude, signing key).
    #[arg(long, env = "A2UAV_FLEET")]
    pub(crate) fleet: Option<PathBuf>,
    /// MAVLink endpoint (default: `udpin:` on the fleet file's `[mavlink] edge`).
    #[arg(long)]
    pub(crate) mavlink: Option<String>,
    /// Seconds to wait for the UAVs' heartbeats before uploading.
    #[arg(long, default_value_t = 10.0)]
    pub(crate) wait_fleet_s: f64,
}

pub(crate) fn push_command(a: PushArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.wait_fleet_s > 0.0, "--wait-fleet-s: expected seconds > 0");
    let text = std::fs::read_to_string(&a.plan)
        .with_context(|| format!("{}: cannot read", a.plan.display()))?;
    let f: a2uav_common::planning::formation::Formation =
        serde_json::from_str(&text).with_context(|| format!("{}", a.plan.display()))?;
    let link = match &a.fleet {
        Some(p) => control_link(p, a.mavlink.as_deref())?,
        None => {
            let ep = a
                .mavlink
                .as_deref()
                .ok_or_else(|| anyhow::anyhow!("give --fleet FILE or --mavlink udpin:IP:PORT"))?;
            ControlLink {
                endpoint: ep.parse().map_err(|e| anyhow::anyhow!("--mavlink: {e}"))?,
                home: Default::default(),
                altitude_m: 20.0,
                key: None,
            }
        }
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let results = rt.block_on(a2uav_edge::orchestrate::push_plan(
        &f,
        &link.endpoint,
        link.home,
        link.altitude_m,
        link.key.as_ref(),
        std::time::Duration::from_secs_f64(a.wait_fleet_s),
    ))?;
    let mut failed = 0;
    for (id, r) in &results {
        match r {
            Ok(()) => println!("UAV {id}: accepted"),
            Err(e) => {
                failed += 1;
                println!("UAV {id}: {e}");
            }
        }
    }
    anyhow::ensure!(
        failed == 0,
        "{failed} of {} UAVs did not take their mission",
        results.len()
    );
    Ok(())
}
