//! QGroundControl `.plan` files for one UAV's mission, so an operator can
//! open, check and fly a plan with the standard ground station.
//!
//! Format: QGC's JSON plan (`fileType: "Plan"`, mission version 2). Every
//! mission item becomes a `SimpleItem` with its command, frame and the
//! seven params `[p1, p2, p3, p4, lat, lon, alt]`.

use mavlink::dialects::common::MISSION_ITEM_INT_DATA;
use serde_json::{Value, json};

use crate::planning::vocabulary::Home;

/// The `.plan` JSON for `items`, with σ (`home`) as the planned home.
pub fn plan_file(items: &[MISSION_ITEM_INT_DATA], home: Home, cruise_speed: f64) -> Value {
    let mission_items: Vec<Value> = items
        .iter()
        .enumerate()
        .map(|(i, it)| {
            // Positions are degrees × 10⁷; a MAV_FRAME_MISSION item's x/y are
            // plain numbers (our USER_1 item's x is the scenario tag).
            let mission_frame = it.frame == mavlink::dialects::common::MavFrame::MAV_FRAME_MISSION;
            let (lat, lon) = if mission_frame {
                (json!(it.x), json!(it.y))
            } else if it.x != 0 || it.y != 0 {
                (json!(f64::from(it.x) / 1e7), json!(f64::from(it.y) / 1e7))
            } else {
                (json!(0), json!(0))
            };
            json!({
                "type": "SimpleItem",
                "autoContinue": it.autocontinue != 0,
                "command": it.command as u32,
                "doJumpId": i + 1,
                "frame": it.frame as u32,
                "params": [it.param1, it.param2, it.param3, it.param4, lat, lon, it.z],
                "Altitude": it.z,
                "AltitudeMode": 1,
                "AMSLAltAboveTerrain": null,
            })
        })
        .collect();
    json!({
        "fileType": "Plan",
        "groundStation": "QGroundControl",
        "version": 1,
        "mission": {
            "version": 2,
            "firmwareType": 0,
            "vehicleType": 2,
            "cruiseSpeed": cruise_speed,
            "hoverSpeed": cruise_speed,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, 0],
            "items": mission_items,
        },
        "geoFence": { "circles": [], "polygons": [], "version": 2 },
        "rallyPoints": { "points": [], "version": 2 },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mav::mission_items::{Assignment, encode};
    use crate::planning::geometry::Point;
    use crate::planning::vocabulary::{NextHop, Role};

    #[test]
    fn plan_file_has_the_qgc_shape() {
        let home = Home {
            lat_deg: 47.0,
            lon_deg: 8.0,
        };
        let a = Assignment {
            position: Point::new(100.0, 50.0),
            altitude_m: 20.0,
            role: Role::Watch,
            target: Some(3),
            level: crate::CompressionLevel::new(12).ok(),
            next_hop: NextHop::Uav(2),
            scenario_tag: None,
        };
        let v = plan_file(&encode(&a, home, (5, 191)), home, 5.0);
        assert_eq!(v["fileType"], "Plan");
        let items = v["mission"]["items"].as_array().unwrap();
        assert_eq!(items.len(), 2);
        assert_eq!(items[0]["command"], 16);
        assert_eq!(items[0]["frame"], 3);
        let lat = items[0]["params"][4].as_f64().unwrap();
        assert!((lat - 47.0).abs() < 0.001 && lat > 47.0, "{lat}");
        assert_eq!(items[1]["command"], 31010);
        assert_eq!(items[1]["params"][1], 3.0);
        assert_eq!(items[1]["params"][3], 2.0);
    }
}
