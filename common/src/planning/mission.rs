//! The planning problem (paper, Section III-A): the area, the edge σ, the
//! fleet with its energy, the targets with their scenarios, radio and
//! sensing ranges, the frame rate, the link model and the weights of the
//! objective. Read from TOML or JSON; [`Mission::random`] builds the paper's
//! simulation instances deterministically from a seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{FieldError, Validate};
use crate::planning::geometry::Point;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UavSpec {
    pub id: u32,
    /// Start position (the paper's UAVs start at σ).
    pub x: f64,
    pub y: f64,
    /// Energy budget φ_u, joules.
    pub energy_j: f64,
    /// β_u: energy per metre flown, J/m.
    pub beta_j_per_m: f64,
    /// α_u: energy per second of the mission (hover + compute), J/s.
    pub alpha_j_per_s: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub scenario: String,
}

/// Link capacity as a function of distance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LinkModel {
    /// Every link in range carries `bytes_per_s`.
    Constant { bytes_per_s: f64 },
    /// Falls linearly from `at_zero` (distance 0) to `at_range` (distance r_com).
    Linear { at_zero: f64, at_range: f64 },
}

impl LinkModel {
    /// Capacity of a link of length `d` (0 beyond `r_com`).
    pub fn capacity(&self, d: f64, r_com: f64) -> f64 {
        if d > r_com + 1e-9 {
            return 0.0;
        }
        match *self {
            Self::Constant { bytes_per_s } => bytes_per_s,
            Self::Linear { at_zero, at_range } => {
                at_zero + (at_range - at_zero) * (d / r_com).clamp(0.0, 1.0)
            }
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    /// Width and height of the area, metres; positions lie in [0, w] × [0, h].
    pub area: [f64; 2],
    pub edge: Point,
    pub r_com: f64,
    pub r_sens: f64,
    /// Frames per second each watcher sends.
    pub fps: f64,
    /// Mission duration Λ, seconds.
    pub duration_s: f64,
    pub link: LinkModel,
    /// α of Cost_α: weight of accuracy loss against fleet use.
    pub alpha: f64,
    #[serde(rename = "uav")]
    pub uavs: Vec<UavSpec>,
    #[serde(rename = "target")]
    pub targets: Vec<TargetSpec>,
}

/// Defaults of the paper-parameter instances (the paper leaves the energy
/// model and link rate unstated; these are documented choices).
pub mod defaults {
    /// 802.11n at 2.4 GHz, one spatial stream, MCS 7 (65 Mbit/s PHY): about
    /// 20 Mbit/s of TCP goodput per hop.
    pub const LINK_BYTES_PER_S: f64 = 2.5e6;
    pub const FPS: f64 = 24.0;
    pub const DURATION_S: f64 = 600.0;
    pub const ALPHA: f64 = 0.5;
    /// A small quadcopter battery (≈ 80 Wh).
    pub const ENERGY_J: f64 = 288_000.0;
    pub const BETA_J_PER_M: f64 = 60.0;
    pub const ALPHA_J_PER_S: f64 = 200.0;
}

impl Mission {
    /// The paper's simulation instance: 500×500 m, σ at the centre of the
    /// bottom border, targets uniform, UAVs starting at σ, r_com = 16 m,
    /// r_sens = 1 m. Scenarios are drawn from `scenarios` round robin.
    pub fn random(seed: u64, uavs: usize, targets: usize, scenarios: &[String]) -> Self {
        use defaults::*;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let edge = Point::new(250.0, 0.0);
        let scen = |i: usize| {
            scenarios
                .get(i % scenarios.len().max(1))
                .cloned()
                .unwrap_or_else(|| "all".into())
        };
        Self {
            area: [500.0, 500.0],
            edge,
            r_com: 16.0,
            r_sens: 1.0,
            fps: FPS,
            duration_s: DURATION_S,
            link: LinkModel::Constant {
                bytes_per_s: LINK_BYTES_PER_S,
            },
            alpha: ALPHA,
            uavs: (0..uavs)
                .map(|i| UavSpec {
                    id: i as u32 + 1,
                    x: edge.x,
                    y: edge.y,
                    energy_j: ENERGY_J,
                    beta_j_per_m: BETA_J_PER_M,
                    alpha_j_per_s: ALPHA_J_PER_S,
                })
                .collect(),
            targets: (0..targets)
                .map(|i| TargetSpec {
                    id: i as u32 + 1,
                    x: rng.random_range(0.0..500.0),
                    y: rng.random_range(0.0..500.0),
                    scenario: scen(i),
                })
                .collect(),
        }
    }

    pub fn target_pos(&self, i: usize) -> Point {
        Point::new(self.targets[i].x, self.targets[i].y)
    }
}

impl Validate for Mission {
    fn validate(&self) -> Result<(), FieldError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(self.area[0]) && pos(self.area[1])) {
            return Err(FieldError::new(
                "area",
                "expected [width, height] > 0 metres",
            ));
        }
        if !pos(self.r_com) {
            return Err(FieldError::new("r_com", "expected a radio range > 0 m"));
        }
        if !pos(self.r_sens) {
            return Err(FieldError::new("r_sens", "expected a sensing range > 0 m"));
        }
        if !pos(self.fps) {
            return Err(FieldError::new("fps", "expected a frame rate > 0"));
        }
        if !(self.duration_s.is_finite() && self.duration_s >= 0.0) {
            return Err(FieldError::new("duration_s", "expected a duration >= 0 s"));
        }
        if !(0.0..=1.0).contains(&self.alpha) {
            return Err(FieldError::new("alpha", "expected 0 <= alpha <= 1"));
        }
        match self.link {
            LinkModel::Constant { bytes_per_s } if !pos(bytes_per_s) => {
                return Err(FieldError::new(
                    "link.bytes_per_s",
                    "expected a rate > 0 bytes/s",
                ));
            }
            LinkModel::Linear { at_zero, at_range } if !(pos(at_zero) && pos(at_range)) => {
                return Err(FieldError::new(
                    "link",
                    "expected at_zero and at_range > 0 bytes/s",
                ));
            }
            _ => {}
        }
        let inside =
            |x: f64, y: f64| (0.0..=self.area[0]).contains(&x) && (0.0..=self.area[1]).contains(&y);
        if !inside(self.edge.x, self.edge.y) {
            return Err(FieldError::new("edge", "expected σ inside the area"));
        }
        let mut ids = std::collections::BTreeSet::new();
        for (i, t) in self.targets.iter().enumerate() {
            if !inside(t.x, t.y) {
                return Err(FieldError::new(
                    format!("target[{i}]"),
                    format!(
                        "target {} at ({}, {}) is outside the {}×{} m area",
                        t.id, t.x, t.y, self.area[0], self.area[1]
                    ),
                ));
            }
            if !ids.insert(t.id) {
                return Err(FieldError::new(
                    format!("target[{i}].id"),
                    format!("target id {} repeated", t.id),
                ));
            }
        }
        let mut ids = std::collections::BTreeSet::new();
        for (i, u) in self.uavs.iter().enumerate() {
            if !ids.insert(u.id) {
                return Err(FieldError::new(
                    format!("uav[{i}].id"),
                    format!("UAV id {} repeated", u.id),
                ));
            }
            if !(u.energy_j >= 0.0 && u.beta_j_per_m >= 0.0 && u.alpha_j_per_s >= 0.0) {
                return Err(FieldError::new(
                    format!("uav[{i}]"),
                    "expected energy_j, beta_j_per_m, alpha_j_per_s >= 0",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_missions_are_deterministic_and_valid() {
        let s = vec!["maritime".to_string(), "tools".to_string()];
        let a = Mission::random(7, 20, 10, &s);
        assert_eq!(a, Mission::random(7, 20, 10, &s));
        assert_ne!(a, Mission::random(8, 20, 10, &s));
        assert_eq!(a.uavs.len(), 20);
        assert_eq!(a.targets[1].scenario, "tools");
        assert!(a.validate().is_ok());
    }

    #[test]
    fn bad_fields_are_named() {
        let s = vec!["all".to_string()];
        let mut m = Mission::random(1, 2, 2, &s);
        m.targets[1].x = 900.0;
        assert_eq!(m.validate().unwrap_err().field, "target[1]");
        let mut m = Mission::random(1, 2, 2, &s);
        m.r_com = 0.0;
        assert_eq!(m.validate().unwrap_err().field, "r_com");
        let mut m = Mission::random(1, 2, 2, &s);
        m.link = LinkModel::Constant { bytes_per_s: -1.0 };
        assert_eq!(m.validate().unwrap_err().field, "link.bytes_per_s");
    }

    #[test]
    fn link_models() {
        let c = LinkModel::Constant { bytes_per_s: 5.0 };
        assert_eq!(c.capacity(10.0, 16.0), 5.0);
        assert_eq!(c.capacity(17.0, 16.0), 0.0);
        let l = LinkModel::Linear {
            at_zero: 10.0,
            at_range: 2.0,
        };
        assert_eq!(l.capacity(8.0, 16.0), 6.0);
    }
}
