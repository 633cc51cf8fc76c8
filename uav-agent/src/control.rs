//! The agent's MAVLink control plane: system id N, component 191 (onboard
//! computer); a thin loop around the sans-IO [`UavController`].
//!
//! The loop owns the sockets (the mission link and, with `autopilot`, the
//! autopilot link) and one timer; the controller decides (mission receive
//! and apply, flight, telemetry, TIMESYNC answers). Every applied
//! assignment reaches the data plane through the `applied` watch channel
//! and is one JSON line on stdout (`{"event":"assignment", ...}`). Before
//! every timer step the uplink's measurement is handed to the controller,
//! which reports it to the edge at 4 Hz (`A2_LINK`, closed-loop
//! compression).

use std::io;
use std::time::{Duration, Instant};

use a2uav_common::events::emit;
use a2uav_common::mav::mavlink_link::{Endpoint, Link, SigningKey};
use a2uav_common::planning::vocabulary::Home;
use tokio::sync::watch;
use tokio::time::sleep_until;
use tracing::{info, warn};

use a2uav_common::mav::level_param::LinkValues;

use crate::flight::EnergyModel;
use crate::stats::StatsHandle;
pub use crate::uav_controller::{AGENT_COMPONENT, Applied};
use crate::uav_controller::{Action, Input, Now, UavController, UavSetup};

#[derive(Clone, Debug)]
pub struct ControlConfig {
    pub endpoint: Endpoint,
    pub system_id: u8,
    pub home: Home,
    pub key: Option<SigningKey>,
    /// Forward the flight part of each mission to this autopilot.
    pub autopilot: Option<Endpoint>,
    /// Kinematic model speed, m/s.
    pub speed: f64,
    pub energy: EnergyModel,
}

fn now() -> Now {
    Now::read()
}

async fn recv_opt(l: Option<&Link>) -> io::Result<a2uav_common::mav::mavlink_link::Received> {
    match l {
        Some(l) => l.recv().await,
        None => std::future::pending().await,
    }
}

/// Does what the controller asked for.
async fn drain(
    core: &mut UavController,
    link: &Link,
    autopilot: Option<&Link>,
    applied: &watch::Sender<Option<Applied>>,
) {
    while let Some(a) = core.poll_action() {
        match a {
            Action::ToEdge { to, msg } => {
                if let Err(e) = link.send(to, &msg).await {
                    warn!(error = %e, "cannot send MAVLink message");
                }
            }
            Action::ToAutopilot { to, msg } => {
                if let Some(ap) = autopilot {
                    if let Err(e) = ap.send(Some(to), &msg).await {
                        warn!(error = %e, "cannot send to the autopilot");
                    }
                }
            }
            Action::Event { name, data } => emit(name, data),
            Action::Applied(a) => {
                applied.send_replace(a);
            }
        }
    }
}

/// Runs the control plane until `stop` is raised.
pub async fn run(
    cfg: ControlConfig,
    applied: watch::Sender<Option<Applied>>,
    stats: StatsHandle,
    mut stop: watch::Receiver<bool>,
) -> io::Result<()> {
    let me = (cfg.system_id, AGENT_COMPONENT);
    let link = Link::open(&cfg.endpoint, me, cfg.key.as_ref()).await?;
    let autopilot = match &cfg.autopilot {
        Some(ep) => Some(Link::open(ep, me, None).await?),
        None => None,
    };
    info!(endpoint = %cfg.endpoint, system = cfg.system_id, autopilot = ?cfg.autopilot, signed = cfg.key.is_some(), "MAVLink control plane up");
    let mut core = UavController::new(UavSetup {
        system_id: cfg.system_id,
        home: cfg.home,
        autopilot: autopilot.is_some(),
        speed: cfg.speed,
        energy: cfg.energy,
    });
    core.handle_timeout(now());
    loop {
        drain(&mut core, &link, autopilot.as_ref(), &applied).await;
        let deadline = core
            .poll_timeout()
            .unwrap_or_else(|| Instant::now() + Duration::from_secs(1));
        tokio::select! {
            r = link.recv() => match r {
                Ok(r) => core.handle(now(), Input::Edge { from: r.from, msg: &r.msg }),
                Err(e) => {
                    warn!(error = %e, "MAVLink receive failed");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            },
            r = recv_opt(autopilot.as_ref()) => match r {
                Ok(r) => core.handle(now(), Input::Autopilot { from: r.from, msg: &r.msg }),
                Err(e) => {
                    warn!(error = %e, "autopilot link receive failed");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            },
            () = sleep_until(deadline.into()) => {
                let l = stats.link();
                core.set_link(LinkValues {
                    goodput_bytes_per_s: l.goodput_bytes_per_s,
                    queueing_delay_s: l.queueing_delay_ms.map(|ms| ms / 1e3),
                    queued: l.queued,
                });
                core.handle_timeout(now());
            }
            _ = stop.changed() => break,
        }
    }
    Ok(())
}
