//! The planning vocabulary every part speaks: where σ's frame sits on the
//! globe ([`Home`]), where a UAV sends ([`NextHop`]) and what it does
//! ([`Role`]). The fleet file, the plans and the MAVLink mission items all
//! use these; they live here, below all three, so none of those modules
//! needs another.

use serde::{Deserialize, Serialize};

use crate::planning::geometry::Point;

/// PX4 SITL's default home (Zürich), a common choice for loopback tests.
pub const DEFAULT_HOME: [f64; 2] = [47.397_742, 8.545_594];

/// What a UAV does in a formation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Watches a target and generates tasks (and relays any children).
    Watch,
    /// Only relays its children's tasks.
    Relay,
    /// Not needed by this plan; stays at σ.
    Idle,
}

/// Where a UAV sends its tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(untagged)]
pub enum NextHop {
    /// Another UAV, by id.
    Uav(u32),
    /// The edge server σ (written `"edge"`).
    #[serde(with = "edge_str")]
    Edge,
}

mod edge_str {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str("edge")
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<(), D::Error> {
        let s = String::deserialize(d)?;
        if s == "edge" {
            Ok(())
        } else {
            Err(D::Error::custom(format!(
                "expected \"edge\" or a UAV id, got {s:?}"
            )))
        }
    }
}

const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The geodetic origin of the mission's local frame (x east, y north).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Home {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

impl Default for Home {
    /// [`DEFAULT_HOME`].
    fn default() -> Self {
        Self {
            lat_deg: DEFAULT_HOME[0],
            lon_deg: DEFAULT_HOME[1],
        }
    }
}

impl Home {
    /// Local metres → (lat·10⁷, lon·10⁷).
    pub fn to_global(self, p: Point) -> (i32, i32) {
        let lat = self.lat_deg + (p.y / EARTH_RADIUS_M).to_degrees();
        let lon =
            self.lon_deg + (p.x / (EARTH_RADIUS_M * self.lat_deg.to_radians().cos())).to_degrees();
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }

    /// (lat·10⁷, lon·10⁷) → local metres.
    pub fn to_local(self, lat_e7: i32, lon_e7: i32) -> Point {
        let lat = f64::from(lat_e7) / 1e7;
        let lon = f64::from(lon_e7) / 1e7;
        Point::new(
            (lon - self.lon_deg).to_radians() * EARTH_RADIUS_M * self.lat_deg.to_radians().cos(),
            (lat - self.lat_deg).to_radians() * EARTH_RADIUS_M,
        )
    }
}
