//! The built-in kinematic flight model, sans-IO: for an agent with no
//! autopilot (the loopback testbed, a bench Pi). The UAV flies a straight
//! line to its waypoint at a constant speed (the paper's 5 m/s at most) and
//! spends energy as the planner's model says: β J per metre flown plus α J
//! per second of mission, so the battery the edge sees in `BATTERY_STATUS`
//! drains the way the energy constraint of the plan assumed.

use a2uav_common::planning::geometry::Point;

/// The planner's energy model for one UAV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnergyModel {
    /// φ_u, joules at take-off.
    pub capacity_j: f64,
    /// β_u, J/m.
    pub beta_j_per_m: f64,
    /// α_u, J/s.
    pub alpha_j_per_s: f64,
}

impl Default for EnergyModel {
    fn default() -> Self {
        use a2uav_common::planning::mission::defaults::*;
        Self {
            capacity_j: ENERGY_J,
            beta_j_per_m: BETA_J_PER_M,
            alpha_j_per_s: ALPHA_J_PER_S,
        }
    }
}

/// Position, goal and battery of one simulated UAV.
#[derive(Clone, Debug)]
pub struct Kinematic {
    pub position: Point,
    goal: Option<Point>,
    speed: f64,
    energy: EnergyModel,
    used_j: f64,
    /// Velocity of the last step, m/s (x east, y north).
    pub velocity: (f64, f64),
}

impl Kinematic {
    pub fn new(start: Point, speed_m_per_s: f64, energy: EnergyModel) -> Self {
        Self {
            position: start,
            goal: None,
            speed: speed_m_per_s,
            energy,
            used_j: 0.0,
            velocity: (0.0, 0.0),
        }
    }

    /// Fly to `goal` from wherever the UAV is now.
    pub fn go_to(&mut self, goal: Point) {
        self.goal = Some(goal);
    }

    /// True while flying toward a goal.
    pub fn flying(&self) -> bool {
        self.goal.is_some()
    }

    /// Advances `dt` seconds; true exactly on the step the goal is reached.
    pub fn step(&mut self, dt: f64) -> bool {
        self.used_j += self.energy.alpha_j_per_s * dt;
        let Some(goal) = self.goal else {
            self.velocity = (0.0, 0.0);
            return false;
        };
        let (dx, dy) = (goal.x - self.position.x, goal.y - self.position.y);
        let dist = dx.hypot(dy);
        let reach = self.speed * dt;
        if dist <= reach {
            self.used_j += self.energy.beta_j_per_m * dist;
            self.velocity = if dt > 0.0 {
                (dx / dt, dy / dt)
            } else {
                (0.0, 0.0)
            };
            self.position = goal;
            self.goal = None;
            return true;
        }
        let (ux, uy) = (dx / dist, dy / dist);
        self.position = Point::new(self.position.x + ux * reach, self.position.y + uy * reach);
        self.velocity = (ux * self.speed, uy * self.speed);
        self.used_j += self.energy.beta_j_per_m * reach;
        false
    }

    pub fn energy_used_j(&self) -> f64 {
        self.used_j
    }

    /// Remaining battery, 0..=100 %.
    pub fn battery_percent(&self) -> f64 {
        if self.energy.capacity_j <= 0.0 {
            return 0.0;
        }
        (100.0 * (1.0 - self.used_j / self.energy.capacity_j)).clamp(0.0, 100.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flies_straight_at_speed_and_stops_on_the_goal() {
        // 50 m east at 5 m/s in steps of 1/8 s (exact in binary): 80 steps.
        let mut k = Kinematic::new(Point::new(0.0, 0.0), 5.0, EnergyModel::default());
        k.go_to(Point::new(50.0, 0.0));
        let mut reached_at = None;
        for i in 1..=120 {
            if k.step(0.125) {
                assert!(reached_at.is_none(), "reached twice");
                reached_at = Some(i);
            }
        }
        assert_eq!(reached_at, Some(80));
        assert_eq!(k.position, Point::new(50.0, 0.0));
        assert!(!k.flying());
        assert_eq!(k.velocity, (0.0, 0.0));
        // Diagonal: 50 m takes 10 s, give or take one step of rounding,
        // and ends exactly on the goal.
        let mut k = Kinematic::new(Point::new(0.0, 0.0), 5.0, EnergyModel::default());
        k.go_to(Point::new(30.0, 40.0));
        let steps = (1..=200).find(|_| k.step(0.1)).unwrap();
        assert!((100..=101).contains(&steps), "{steps}");
        assert_eq!(k.position, Point::new(30.0, 40.0));
    }

    #[test]
    fn energy_is_beta_per_metre_plus_alpha_per_second() {
        let e = EnergyModel {
            capacity_j: 10_000.0,
            beta_j_per_m: 10.0,
            alpha_j_per_s: 100.0,
        };
        let mut k = Kinematic::new(Point::new(0.0, 0.0), 5.0, e);
        k.go_to(Point::new(50.0, 0.0));
        for _ in 0..20 {
            k.step(1.0);
        }
        // 50 m × 10 J/m + 20 s × 100 J/s.
        assert!((k.energy_used_j() - 2_500.0).abs() < 1e-6);
        assert!((k.battery_percent() - 75.0).abs() < 1e-9);
        for _ in 0..100 {
            k.step(1.0);
        }
        assert_eq!(k.battery_percent(), 0.0);
    }
}
