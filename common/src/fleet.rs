//! The static fleet description: who watches which target at which level,
//! and who relays to whom.
//!
//! Until a plan arrives over MAVLink, routing is static: a fleet TOML lists
//! every UAV's id, the address its relay listener binds, its next hop (the
//! edge or another UAV), its role and, for watchers, target, scenario and
//! compression level. The edge and every agent read the same file; validation
//! checks that the next hops form a tree rooted at the edge, which is the
//! shape the paper's planners produce.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::config::{FieldError, Validate};
use crate::planning::level::CompressionLevel;
use crate::planning::vocabulary::{NextHop, Role};

/// `fleet.toml`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Fleet {
    /// Task deadline Δ in milliseconds (paper testbed: 100–500 ms).
    pub deadline_ms: u64,
    pub edge: EdgeEntry,
    /// The MAVLink control plane; without it the routing above is static.
    #[serde(default)]
    pub mavlink: Option<MavlinkSection>,
    /// QUIC with mutual TLS. Its `certs` names the certificate folder in
    /// files written before `[certs]` existed.
    #[serde(default)]
    pub quic: Option<QuicSection>,
    /// The fleet's certificate folder, for QUIC and TLS on TCP.
    #[serde(default)]
    pub certs: Option<CertsSection>,
    /// The TCP data plane: `tls = true` authenticates every hop.
    #[serde(default)]
    pub tcp: Option<TcpSection>,
    #[serde(rename = "uav")]
    pub uavs: Vec<UavEntry>,
}

/// `[mavlink]`: where the edge's control endpoint is and how plans map to
/// the globe. MAVLink system id = UAV id (1..=255).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkSection {
    /// The edge's MAVLink UDP endpoint (`host:port`); agents send there.
    pub edge: String,
    /// σ's location, `[lat, lon]` in degrees. Plans are metres from σ
    /// (x east, y north); UAVs take off from σ.
    #[serde(default = "default_home")]
    pub home: [f64; 2],
    /// Flight altitude above home, metres.
    #[serde(default = "default_altitude")]
    pub altitude_m: f32,
    /// File holding the fleet's MAVLink 2 signing key (64 hex digits or a
    /// passphrase; relative to the fleet file). Unset: unsigned.
    #[serde(default)]
    pub signing_key_file: Option<std::path::PathBuf>,
}

/// `[quic]`: the older place of the certificate folder (`certs = "DIR"`);
/// `[certs] dir` says the same for both transports.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct QuicSection {
    /// Folder with `ca.pem` and each node's `edge|uav-N.pem/.key`
    /// (relative to the fleet file; written by `a2uav-edge certs`).
    pub certs: std::path::PathBuf,
}

/// `[certs]`: the fleet CA's folder, used by QUIC and by TLS on TCP.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CertsSection {
    /// Folder with `ca.pem`, each node's `edge|uav-N.pem/.key` and, once a
    /// certificate is revoked, `crl.pem` (relative to the fleet file;
    /// written by `a2uav-edge certs`).
    pub dir: std::path::PathBuf,
}

/// `[tcp]`: the TCP data plane.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TcpSection {
    /// TLS 1.3 with the fleet CA on every TCP hop (needs `[certs] dir`).
    /// Off: plain TCP, unauthenticated (the daemons warn at start-up).
    #[serde(default)]
    pub tls: bool,
}

/// A path from the fleet file: relative paths are relative to its folder.
pub fn beside_fleet(fleet_path: &std::path::Path, p: &std::path::Path) -> std::path::PathBuf {
    if p.is_relative() {
        fleet_path
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .join(p)
    } else {
        p.to_path_buf()
    }
}

impl Fleet {
    /// The certificate folder (`[certs] dir`, or the older `[quic] certs`),
    /// relative paths resolved against the fleet file's folder.
    pub fn certs_dir(&self, fleet_path: &std::path::Path) -> Option<std::path::PathBuf> {
        self.certs
            .as_ref()
            .map(|c| &c.dir)
            .or(self.quic.as_ref().map(|q| &q.certs))
            .map(|d| beside_fleet(fleet_path, d))
    }

    /// Whether every TCP hop runs TLS.
    pub fn tcp_tls(&self) -> bool {
        self.tcp.as_ref().is_some_and(|t| t.tls)
    }
}

/// How a UAV's tasks travel to its next hop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// One TCP connection, frames back to back (the paper's testbed).
    #[default]
    Tcp,
    /// One QUIC connection, one stream per task, expired streams reset.
    Quic,
}

impl MavlinkSection {
    /// σ's location as the origin of mission positions.
    pub fn home(&self) -> crate::planning::vocabulary::Home {
        crate::planning::vocabulary::Home {
            lat_deg: self.home[0],
            lon_deg: self.home[1],
        }
    }
}

use crate::planning::vocabulary::DEFAULT_HOME;

fn default_home() -> [f64; 2] {
    DEFAULT_HOME
}

fn default_altitude() -> f32 {
    20.0
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeEntry {
    /// Where the edge's task listener is reached (`host:port`).
    pub data_addr: String,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct UavEntry {
    pub id: u32,
    /// Address this UAV's relay listener binds (`host:port`; port 0 = any).
    pub data_addr: String,
    pub next_hop: NextHop,
    pub role: Role,
    #[serde(default)]
    pub target: Option<u32>,
    #[serde(default)]
    pub scenario: Option<String>,
    #[serde(default)]
    pub level: Option<CompressionLevel>,
    /// Transport of this UAV's uplink (`tcp` or `quic`).
    #[serde(default)]
    pub transport: Transport,
}

impl Fleet {
    pub fn uav(&self, id: u32) -> Option<&UavEntry> {
        self.uavs.iter().find(|u| u.id == id)
    }

    /// Number of UAV hops from `id` to the edge (1 = sends straight to σ).
    pub fn hops_to_edge(&self, id: u32) -> Option<usize> {
        let mut at = self.uav(id)?;
        for hops in 1..=self.uavs.len() {
            match at.next_hop {
                NextHop::Edge => return Some(hops),
                NextHop::Uav(p) => at = self.uav(p)?,
            }
        }
        None
    }
}

impl Validate for Fleet {
    fn validate(&self) -> Result<(), FieldError> {
        if self.deadline_ms == 0 {
            return Err(FieldError::new(
                "deadline_ms",
                "expected a deadline Δ > 0 ms",
            ));
        }
        if self.edge.data_addr.trim().is_empty() {
            return Err(FieldError::new("edge.data_addr", "expected host:port"));
        }
        if let Some(m) = &self.mavlink {
            if m.edge.parse::<std::net::SocketAddr>().is_err() {
                return Err(FieldError::new(
                    "mavlink.edge",
                    format!("expected an IP:port UDP address, got {:?}", m.edge),
                ));
            }
            let [lat, lon] = m.home;
            if !(lat.abs() <= 90.0 && lon.abs() <= 180.0) {
                return Err(FieldError::new(
                    "mavlink.home",
                    "expected [lat, lon] in degrees (|lat| <= 90, |lon| <= 180)",
                ));
            }
            if !(m.altitude_m > 0.0 && m.altitude_m <= 500.0) {
                return Err(FieldError::new(
                    "mavlink.altitude_m",
                    "expected 0 < altitude <= 500 m",
                ));
            }
            if let Some(u) = self.uavs.iter().find(|u| u.id == 0 || u.id > 255) {
                return Err(FieldError::new(
                    "uav.id",
                    format!("UAV id {} is not a MAVLink system id (1..=255)", u.id),
                ));
            }
        }
        if self.quic.is_some() && self.certs.is_some() {
            return Err(FieldError::new(
                "quic.certs",
                "the certificate folder is given twice ([quic] certs and [certs] dir): keep [certs] dir and remove [quic]",
            ));
        }
        let has_certs = self.quic.is_some() || self.certs.is_some();
        if !has_certs {
            if let Some((i, _)) = self
                .uavs
                .iter()
                .enumerate()
                .find(|(_, u)| u.transport == Transport::Quic)
            {
                return Err(FieldError::new(
                    format!("uav[{i}].transport"),
                    "`quic` needs the fleet's certificates: a [certs] section with `dir = \"DIR\"` (see `a2uav-edge certs`)",
                ));
            }
            if self.tcp_tls() {
                return Err(FieldError::new(
                    "tcp.tls",
                    "`tls = true` needs the fleet's certificates: a [certs] section with `dir = \"DIR\"` (see `a2uav-edge certs`)",
                ));
            }
        }
        if self.uavs.is_empty() {
            return Err(FieldError::new(
                "uav",
                "expected at least one [[uav]] entry",
            ));
        }
        let mut ids = BTreeSet::new();
        for (i, u) in self.uavs.iter().enumerate() {
            let field = |f: &str| format!("uav[{i}].{f}");
            if !ids.insert(u.id) {
                return Err(FieldError::new(
                    field("id"),
                    format!("UAV id {} is listed twice", u.id),
                ));
            }
            if u.data_addr.trim().is_empty() {
                return Err(FieldError::new(field("data_addr"), "expected host:port"));
            }
            if u.role == Role::Idle {
                return Err(FieldError::new(
                    field("role"),
                    "a fleet entry watches or relays (\"watch\" or \"relay\"); \"idle\" is what a plan makes of a UAV it does not use",
                ));
            }
            if u.role == Role::Watch {
                if u.target.is_none() {
                    return Err(FieldError::new(
                        field("target"),
                        "a watcher needs a target id",
                    ));
                }
                if u.scenario.as_deref().is_none_or(str::is_empty) {
                    return Err(FieldError::new(
                        field("scenario"),
                        "a watcher needs a scenario name",
                    ));
                }
                if u.level.is_none() {
                    return Err(FieldError::new(
                        field("level"),
                        "a watcher needs a compression level 1..=100",
                    ));
                }
            }
        }
        let by_id: BTreeMap<u32, &UavEntry> = self.uavs.iter().map(|u| (u.id, u)).collect();
        for (i, u) in self.uavs.iter().enumerate() {
            if let NextHop::Uav(p) = u.next_hop {
                if !by_id.contains_key(&p) {
                    return Err(FieldError::new(
                        format!("uav[{i}].next_hop"),
                        format!("UAV {} names next hop {p}, which is not in the fleet", u.id),
                    ));
                }
            }
            if self.hops_to_edge(u.id).is_none() {
                return Err(FieldError::new(
                    format!("uav[{i}].next_hop"),
                    format!(
                        "UAV {}'s next hops form a cycle and never reach the edge",
                        u.id
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ConfigError, parse_toml};
    use std::path::Path;

    const FLEET: &str = r#"
deadline_ms = 500
[edge]
data_addr = "127.0.0.1:7000"
[[uav]]
id = 1
data_addr = "127.0.0.1:0"
next_hop = "edge"
role = "relay"
[[uav]]
id = 2
data_addr = "127.0.0.1:0"
next_hop = 1
role = "watch"
target = 1
scenario = "maritime"
level = 10
"#;

    fn parse(text: &str) -> Result<Fleet, ConfigError> {
        parse_toml(Path::new("fleet.toml"), text)
    }

    #[test]
    fn parses_a_two_hop_tree() {
        let f = parse(FLEET).unwrap();
        assert_eq!(f.uav(2).unwrap().next_hop, NextHop::Uav(1));
        assert_eq!(f.uav(1).unwrap().next_hop, NextHop::Edge);
        assert_eq!(f.hops_to_edge(2), Some(2));
        assert_eq!(f.hops_to_edge(1), Some(1));
    }

    #[test]
    fn tls_and_certificate_folders_are_checked() {
        let with = |extra: &str| FLEET.replacen("[edge]", &format!("{extra}\n[edge]"), 1);
        // TLS without certificates names the field and what to add.
        let err = parse(&with("[tcp]\ntls = true")).unwrap_err().to_string();
        assert!(
            err.contains("fleet.toml: field `tcp.tls`") && err.contains("[certs]"),
            "{err}"
        );
        // The folder given twice (old and new place) is refused.
        let err = parse(&with("[quic]\ncerts = \"a\"\n[certs]\ndir = \"b\""))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("field `quic.certs`") && err.contains("keep [certs] dir"),
            "{err}"
        );
        // A typo in the section is an unknown field, not TLS off.
        let err = parse(&with("[tcp]\ntsl = true")).unwrap_err().to_string();
        assert!(err.contains("tsl"), "{err}");
        // Both places resolve beside the fleet file; old files keep working.
        let path = Path::new("/etc/a2uav/fleet.toml");
        let f = parse(&with("[certs]\ndir = \"certs\"\n[tcp]\ntls = true")).unwrap();
        assert!(f.tcp_tls());
        assert_eq!(f.certs_dir(path), Some("/etc/a2uav/certs".into()));
        let f = parse(&with("[quic]\ncerts = \"old\"")).unwrap();
        assert!(!f.tcp_tls());
        assert_eq!(f.certs_dir(path), Some("/etc/a2uav/old".into()));
        assert_eq!(parse(FLEET).unwrap().certs_dir(path), None);
    }

    #[test]
    fn cycle_is_named() {
        let text = FLEET.replace("next_hop = \"edge\"", "next_hop = 2");
        let err = parse(&text).unwrap_err().to_string();
        assert!(
            err.starts_with("fleet.toml: field `uav[0].next_hop`"),
            "{err}"
        );
        assert!(err.contains("cycle"), "{err}");
    }

    #[test]
    fn unknown_next_hop_and_missing_level() {
        let err = parse(&FLEET.replace("next_hop = 1", "next_hop = 9"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("uav[1].next_hop") && err.contains("9"),
            "{err}"
        );
        let err = parse(&FLEET.replace("level = 10\n", ""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("uav[1].level"), "{err}");
    }

    #[test]
    fn wrong_types_and_unknown_fields_name_the_field() {
        let err = parse(&FLEET.replace("level = 10", "level = 0"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("fleet.toml") && err.contains("1..=100"),
            "{err}"
        );
        let err = parse(&FLEET.replace("role = \"relay\"", "role = \"relay\"\nspeed = 3"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `speed`"), "{err}");
        let err = parse(&FLEET.replace("next_hop = \"edge\"", "next_hop = \"cloud\""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("next_hop"), "{err}");
    }

    #[test]
    fn an_idle_fleet_entry_is_refused_with_what_to_write() {
        let err = parse(&FLEET.replace("role = \"relay\"", "role = \"idle\""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("uav[0].role"), "{err}");
        assert!(err.contains("\"watch\" or \"relay\""), "{err}");
    }
}
