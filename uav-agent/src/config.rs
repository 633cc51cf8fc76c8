//! Agent configuration: an optional TOML file, overridden field by field by
//! command-line flags, resolved against the fleet file into one
//! [`AgentConfig`]. Relative paths in the TOML are relative to that file.

use std::path::{Path, PathBuf};
use std::time::Duration;

use a2uav_common::config::{ConfigError, FieldError, Validate, load_toml, load_toml_or_json};
use std::collections::BTreeMap;

use a2uav_common::fleet::{Fleet, MavlinkSection, Transport, UavEntry};
use a2uav_common::mav::mavlink_link::{Endpoint, SigningKey};
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::vocabulary::{Home, NextHop, Role};
use a2uav_common::wire::pki::{FleetTls, Identity};
use a2uav_common::wire::tls::TcpTls;

use crate::control::ControlConfig;
use crate::flight::EnergyModel;
use a2uav_common::wire::uav_to_edge::Limits;
use clap::Args;
use serde::Deserialize;

/// Settings that may come from `agent.toml` or from flags (flags win).
#[derive(Args, Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSettings {
    /// This UAV's id (its `[[uav]]` entry in the fleet file; MAVLink system id).
    #[arg(long)]
    pub id: Option<u32>,
    /// Fleet TOML: every UAV's role, next hop and level.
    #[arg(long, env = "A2UAV_FLEET")]
    pub fleet: Option<PathBuf>,
    /// Scenarios TOML (the paper's six ship in config/scenarios.toml).
    #[arg(long)]
    pub scenarios: Option<PathBuf>,
    /// Folder of ImageNet-style `nXXXXXXXX_*.JPEG` images to replay; without
    /// it a watcher sends a synthetic test pattern.
    #[arg(long, env = "A2UAV_DATASET")]
    pub dataset: Option<PathBuf>,
    /// Label map TSV (index, wnid, name) for ground-truth class indices.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Frames per second a watcher generates (default 24).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Stop generating after this many tasks (default: until shutdown).
    #[arg(long)]
    pub tasks: Option<u64>,
    /// Seed for dataset sampling (default: the UAV id).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Capacity of the upstream queue, in tasks (default 64).
    #[arg(long)]
    pub queue: Option<usize>,
    /// Drop a task whose remaining slack is below the time the uplink's
    /// hop is measured to need for it, instead of sending it (default true).
    #[arg(long, value_name = "true|false")]
    pub hopeless_drop: Option<bool>,
    /// Largest task payload accepted from a child, in bytes (default 4 MiB).
    #[arg(long)]
    pub max_payload: Option<usize>,
    /// How long to keep sending after SIGTERM, in ms (default 3000).
    #[arg(long)]
    pub flush_timeout_ms: Option<u64>,
    /// Next hop address, overriding the one the fleet file implies.
    #[arg(long)]
    pub upstream: Option<String>,
    /// Relay listener address, overriding the fleet file's `data_addr`.
    #[arg(long)]
    pub listen: Option<String>,
    /// Scale frames whose shorter side is longer than PX down to it (aspect
    /// kept) before JPEG encoding; off unless set. For cameras larger than
    /// the edge's model needs: 384–512 suit a 224-px model (on 1920×1080
    /// frames, 384 lost 5 of 256 images' top-1 and 512 lost 2).
    /// docs/benchmarks.md has the edge's throughput with and without it.
    #[arg(long, value_name = "PX")]
    pub encode_shorter_side: Option<u32>,
    /// Test-pattern frame size `[width, height]` (default 640x480).
    #[arg(skip)]
    pub pattern_size: Option<[u32; 2]>,
    /// MAVLink control endpoint (`udpout:EDGE:14550`, `udpin:0.0.0.0:14550`,
    /// `serial:/dev/ttyAMA0:57600`). Default: `udpout:` to the fleet file's
    /// `[mavlink] edge`; without either, the fleet file's routing is static.
    #[arg(long)]
    pub mavlink: Option<String>,
    /// Autopilot endpoint to forward waypoints to (e.g. `udpout:127.0.0.1:14540`);
    /// without it the built-in kinematic model flies.
    #[arg(long)]
    pub autopilot: Option<String>,
    /// Kinematic model speed in m/s (default 5, the paper's maximum).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Kinematic model battery capacity in J (default: the mission file's
    /// `energy_j` for this UAV). Less than the plan assumed is a worn
    /// battery: the edge sees it drain faster and replaces the UAV.
    #[arg(long)]
    pub battery_j: Option<f64>,
    /// Mission TOML/JSON the edge plans: gives this UAV's energy model and
    /// each target's scenario (which images a replayed target shows).
    #[arg(long)]
    pub mission: Option<PathBuf>,
    /// Run this agent's clock this many ms off (testbeds: what an
    /// unsynchronised companion computer looks like to the edge).
    #[arg(long, allow_hyphen_values = true)]
    pub clock_skew_ms: Option<i64>,
    /// Uplink transport, overriding the fleet entry's `transport` (`tcp` or `quic`).
    #[arg(long, value_parser = parse_transport)]
    pub transport: Option<Transport>,
    /// Serve Prometheus metrics at http://ADDR/metrics (e.g. 127.0.0.1:9101;
    /// off unless set). TOML: `http_addr`.
    #[arg(long = "http", value_name = "ADDR")]
    pub http_addr: Option<String>,
}

fn parse_transport(s: &str) -> Result<Transport, String> {
    match s {
        "tcp" => Ok(Transport::Tcp),
        "quic" => Ok(Transport::Quic),
        _ => Err(format!("expected `tcp` or `quic`, got {s:?}")),
    }
}

impl Validate for AgentSettings {
    fn validate(&self) -> Result<(), FieldError> {
        a2uav_common::http::validate_addr(self.http_addr.as_deref())?;
        if let Some(fps) = self.fps {
            if !(fps > 0.0 && fps <= 240.0) {
                return Err(FieldError::new(
                    "fps",
                    format!("expected 0 < fps <= 240, got {fps}"),
                ));
            }
        }
        if self.queue == Some(0) {
            return Err(FieldError::new(
                "queue",
                "expected a capacity of at least 1 task",
            ));
        }
        if self.max_payload.is_some_and(|m| m < 1024) {
            return Err(FieldError::new(
                "max_payload",
                "expected at least 1024 bytes",
            ));
        }
        if let Some(v) = self.battery_j {
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(
                    "battery_j",
                    format!("expected a capacity > 0 J, got {v}"),
                ));
            }
        }
        if let Some(v) = self.speed {
            if !(v > 0.0 && v <= 100.0) {
                return Err(FieldError::new(
                    "speed",
                    format!("expected 0 < speed <= 100 m/s, got {v}"),
                ));
            }
        }
        for (field, ep) in [("mavlink", &self.mavlink), ("autopilot", &self.autopilot)] {
            if let Some(e) = ep {
                e.parse::<Endpoint>()
                    .map_err(|m| FieldError::new(field, m))?;
            }
        }
        if let Some(px) = self.encode_shorter_side {
            if !(16..=8192).contains(&px) {
                return Err(FieldError::new(
                    "encode_shorter_side",
                    format!("expected a shorter side in 16..=8192 px, got {px}"),
                ));
            }
        }
        if let Some([w, h]) = self.pattern_size {
            if w == 0 || h == 0 || w > 8192 || h > 8192 {
                return Err(FieldError::new(
                    "pattern_size",
                    "expected [width, height] in 1..=8192",
                ));
            }
        }
        Ok(())
    }
}

impl AgentSettings {
    /// Reads `path` and makes its relative paths relative to the file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let mut s: Self = load_toml(path)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        for p in [
            &mut s.fleet,
            &mut s.scenarios,
            &mut s.dataset,
            &mut s.labels,
            &mut s.mission,
        ]
        .into_iter()
        .flatten()
        {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        }
        Ok(s)
    }

    /// `self` with every unset field taken from `file`.
    pub fn or(self, file: Self) -> Self {
        Self {
            id: self.id.or(file.id),
            fleet: self.fleet.or(file.fleet),
            scenarios: self.scenarios.or(file.scenarios),
            dataset: self.dataset.or(file.dataset),
            labels: self.labels.or(file.labels),
            fps: self.fps.or(file.fps),
            tasks: self.tasks.or(file.tasks),
            seed: self.seed.or(file.seed),
            queue: self.queue.or(file.queue),
            hopeless_drop: self.hopeless_drop.or(file.hopeless_drop),
            max_payload: self.max_payload.or(file.max_payload),
            flush_timeout_ms: self.flush_timeout_ms.or(file.flush_timeout_ms),
            upstream: self.upstream.or(file.upstream),
            listen: self.listen.or(file.listen),
            pattern_size: self.pattern_size.or(file.pattern_size),
            encode_shorter_side: self.encode_shorter_side.or(file.encode_shorter_side),
            mavlink: self.mavlink.or(file.mavlink),
            autopilot: self.autopilot.or(file.autopilot),
            speed: self.speed.or(file.speed),
            battery_j: self.battery_j.or(file.battery_j),
            mission: self.mission.or(file.mission),
            clock_skew_ms: self.clock_skew_ms.or(file.clock_skew_ms),
            transport: self.transport.or(file.transport),
            http_addr: self.http_addr.or(file.http_addr),
        }
    }
}

/// What a watcher replays.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceSpec {
    Dataset {
        folder: PathBuf,
        scenarios: Option<PathBuf>,
        labels: PathBuf,
    },
    TestPattern {
        width: u32,
        height: u32,
    },
}

/// Everything the agent needs, checked.
#[derive(Clone, Debug)]
pub struct AgentConfig {
    pub entry: UavEntry,
    pub fleet: Fleet,
    pub upstream: String,
    pub listen: String,
    pub source: SourceSpec,
    pub fps: f64,
    /// Frames are scaled down to this shorter side before encoding.
    pub encode_shorter_side: Option<u32>,
    pub tasks: Option<u64>,
    pub seed: u64,
    pub queue: usize,
    /// The uplink drops hopeless tasks ([`crate::uplink_policy`]).
    pub hopeless_drop: bool,
    pub limits: Limits,
    pub flush: Duration,
    pub deadline_us: u64,
    /// The MAVLink control plane, when the agent takes plans over MAVLink.
    pub control: Option<ControlConfig>,
    /// Target id → scenario, for replaying the right images.
    pub target_scenarios: BTreeMap<u32, String>,
    /// Scenario names of the scenarios file (plus `all`), to resolve the
    /// scenario tag of a target the mission file does not know.
    pub scenario_names: Vec<String>,
    pub clock_skew_ms: i64,
    /// The next hop the fleet file (or --upstream) implies, for QUIC's server name.
    pub upstream_hop: NextHop,
    pub transport: Transport,
    /// This UAV's certificate and the fleet CA, when the fleet names its
    /// certificate folder (`[certs] dir`).
    pub tls: Option<FleetTls>,
    /// TLS on the TCP hops (`[tcp] tls = true`): the relay listener and the
    /// TCP uplink; `None`: plain TCP.
    pub tcp_tls: Option<TcpTls>,
    /// The `/metrics` listener's address (`--http`); `None`: off.
    pub http: Option<String>,
}

/// A configuration that cannot run.
#[derive(Debug, thiserror::Error)]
pub enum AgentConfigError {
    #[error(transparent)]
    File(#[from] ConfigError),
    #[error("{0}")]
    Missing(String),
}

impl AgentConfig {
    pub fn resolve(s: AgentSettings) -> Result<Self, AgentConfigError> {
        s.validate().map_err(|e| {
            AgentConfigError::Missing(format!(
                "command line: `--{}`: {}",
                e.field.replace('_', "-"),
                e.message
            ))
        })?;
        let id = s.id.ok_or_else(|| {
            AgentConfigError::Missing("no UAV id: pass --id N or set `id` in the agent TOML".into())
        })?;
        let fleet_path = s.fleet.clone().ok_or_else(|| {
            AgentConfigError::Missing(
                "no fleet file: pass --fleet FILE, set `fleet` or $A2UAV_FLEET".into(),
            )
        })?;
        let fleet: Fleet = load_toml(&fleet_path)?;
        let entry = fleet.uav(id).cloned().ok_or_else(|| {
            AgentConfigError::Missing(format!(
                "{}: no [[uav]] with id = {id}",
                fleet_path.display()
            ))
        })?;
        let upstream = match (&s.upstream, entry.next_hop) {
            (Some(u), _) => u.clone(),
            (None, NextHop::Edge) => fleet.edge.data_addr.clone(),
            (None, NextHop::Uav(p)) => fleet
                .uav(p)
                .map(|u| u.data_addr.clone())
                .unwrap_or_default(),
        };
        let mission: Option<Mission> = match &s.mission {
            Some(p) => Some(load_toml_or_json(p)?),
            None => None,
        };
        let target_scenarios = mission
            .iter()
            .flat_map(|m| m.targets.iter().map(|t| (t.id, t.scenario.clone())))
            .collect();
        let mut scenario_names: Vec<String> = match &s.scenarios {
            Some(p) => load_toml::<a2uav_common::planning::scenario::Scenarios>(p)?
                .scenarios
                .into_iter()
                .map(|x| x.name)
                .collect(),
            None => Vec::new(),
        };
        scenario_names.push(a2uav_common::planning::scenario::ALL.to_string());
        let control = control_config(&s, &fleet, &fleet_path, id, mission.as_ref())?;
        let transport = s.transport.unwrap_or(entry.transport);
        let tls = match fleet.certs_dir(&fleet_path) {
            Some(dir) => Some(
                FleetTls::load(&dir, Identity::Uav(id))
                    .map_err(|e| AgentConfigError::Missing(format!("[certs] dir: {e}")))?,
            ),
            None if transport == Transport::Quic => {
                return Err(AgentConfigError::Missing(format!(
                    "{}: `--transport quic` needs the fleet's certificates: a [certs] section with `dir = \"DIR\"`",
                    fleet_path.display()
                )));
            }
            None => None,
        };
        let tcp_tls = match (&tls, fleet.tcp_tls()) {
            (Some(t), true) => Some(
                TcpTls::new(t)
                    .map_err(|e| AgentConfigError::Missing(format!("[certs] dir: {e}")))?,
            ),
            _ => None,
        };
        let source = match &s.dataset {
            Some(folder) if entry.role == Role::Watch || control.is_some() => SourceSpec::Dataset {
                folder: folder.clone(),
                scenarios: s.scenarios.clone(),
                labels: s.labels.clone().unwrap_or_else(|| {
                    folder
                        .parent()
                        .unwrap_or(Path::new("."))
                        .join("imagenet-classes.tsv")
                }),
            },
            _ => {
                let [width, height] = s.pattern_size.unwrap_or([640, 480]);
                SourceSpec::TestPattern { width, height }
            }
        };
        Ok(Self {
            listen: s.listen.clone().unwrap_or_else(|| entry.data_addr.clone()),
            upstream,
            source,
            fps: s.fps.unwrap_or(24.0),
            encode_shorter_side: s.encode_shorter_side,
            tasks: s.tasks,
            seed: s.seed.unwrap_or(u64::from(id)),
            queue: s.queue.unwrap_or(64),
            hopeless_drop: s.hopeless_drop.unwrap_or(true),
            limits: Limits {
                max_payload: s.max_payload.unwrap_or(4 << 20),
                ..Limits::default()
            },
            flush: Duration::from_millis(s.flush_timeout_ms.unwrap_or(3000)),
            deadline_us: fleet.deadline_ms * 1000,
            control,
            target_scenarios,
            scenario_names,
            clock_skew_ms: s.clock_skew_ms.unwrap_or(0),
            upstream_hop: entry.next_hop,
            transport,
            tls,
            tcp_tls,
            http: s.http_addr.clone(),
            entry,
            fleet,
        })
    }
}

fn control_config(
    s: &AgentSettings,
    fleet: &Fleet,
    fleet_path: &Path,
    id: u32,
    mission: Option<&Mission>,
) -> Result<Option<ControlConfig>, AgentConfigError> {
    let endpoint = match (&s.mavlink, &fleet.mavlink) {
        (Some(e), _) => e.clone(),
        (None, Some(m)) => format!("udpout:{}", m.edge),
        (None, None) => return Ok(None),
    };
    let endpoint: Endpoint = endpoint
        .parse()
        .map_err(|e| AgentConfigError::Missing(format!("`--mavlink`: {e}")))?;
    let autopilot = s
        .autopilot
        .as_deref()
        .map(str::parse::<Endpoint>)
        .transpose()
        .map_err(|e| AgentConfigError::Missing(format!("`--autopilot`: {e}")))?;
    let system_id = u8::try_from(id).ok().filter(|&i| i > 0).ok_or_else(|| {
        AgentConfigError::Missing(format!("UAV id {id} is not a MAVLink system id (1..=255)"))
    })?;
    let section = fleet.mavlink.as_ref();
    let home = section.map_or_else(Home::default, MavlinkSection::home);
    let key = match section {
        Some(m) => SigningKey::from_fleet(m, fleet_path).map_err(AgentConfigError::Missing)?,
        None => None,
    };
    let energy = mission
        .and_then(|m| m.uavs.iter().find(|u| u.id == id))
        .map_or_else(EnergyModel::default, |u| EnergyModel {
            capacity_j: u.energy_j,
            beta_j_per_m: u.beta_j_per_m,
            alpha_j_per_s: u.alpha_j_per_s,
        });
    let energy = EnergyModel {
        capacity_j: s.battery_j.unwrap_or(energy.capacity_j),
        ..energy
    };
    Ok(Some(ControlConfig {
        endpoint,
        system_id,
        home,
        key,
        autopilot,
        speed: s.speed.unwrap_or(5.0),
        energy,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_override_file() {
        let file = AgentSettings {
            id: Some(1),
            fps: Some(10.0),
            ..AgentSettings::default()
        };
        let cli = AgentSettings {
            fps: Some(5.0),
            ..AgentSettings::default()
        };
        let merged = cli.or(file);
        assert_eq!(merged.id, Some(1));
        assert_eq!(merged.fps, Some(5.0));
    }

    #[test]
    fn bad_values_are_named() {
        let s = AgentSettings {
            fps: Some(0.0),
            ..AgentSettings::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "fps");
        for px in [0, 15, 8193] {
            let s = AgentSettings {
                encode_shorter_side: Some(px),
                ..AgentSettings::default()
            };
            let e = s.validate().unwrap_err();
            assert_eq!(e.field, "encode_shorter_side");
            assert_eq!(
                e.message,
                format!("expected a shorter side in 16..=8192 px, got {px}")
            );
        }
        let ok = AgentSettings {
            encode_shorter_side: Some(384),
            ..AgentSettings::default()
        };
        assert!(ok.validate().is_ok());
        for v in [0.0, -5.0, f64::NAN] {
            let s = AgentSettings {
                battery_j: Some(v),
                ..AgentSettings::default()
            };
            let e = s.validate().unwrap_err();
            assert_eq!(e.field, "battery_j");
            assert!(e.message.contains("expected a capacity > 0 J"), "{e:?}");
        }
        let err = a2uav_common::config::parse_toml::<AgentSettings>(
            Path::new("agent.toml"),
            "fps = \"fast\"",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.starts_with("agent.toml:") && err.contains("fps"),
            "{err}"
        );
        let err = a2uav_common::config::parse_toml::<AgentSettings>(
            Path::new("agent.toml"),
            "http_addr = \"localhost:9201\"",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            err,
            "agent.toml: field `http_addr`: expected IP:PORT like \"127.0.0.1:9100\", got \"localhost:9201\""
        );
    }
}
