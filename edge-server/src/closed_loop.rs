//! `serve --mission --closed-loop`: the sans-IO [`LevelController`] fed by
//! the fleet's link reports and its level changes sent as `A2_LEVEL`.
//!
//! The loop: every hop's agent reports what its uplink measured
//! (`A2_LINK`, 4 Hz, [`a2uav_common::mav::level_param`]); the fleet
//! controller hands each report over; [`ClosedLoop::report`] and, once a
//! second, [`ClosedLoop::tick`] return the levels to change, which the
//! orchestrator sends through the control plane (`PARAM_SET A2_LEVEL`,
//! repeated until confirmed). A²-TPP still picks the initial levels, and
//! they stay the ceiling: whenever the formation in force changes (a
//! repair, an operator's edit, a re-plan) the controller is rebuilt from
//! the new plan ([`ClosedLoop::follow`]), so its budgets never outlive the
//! tree they were measured on.
//!
//! Why at the edge and not per watcher: see
//! [`crate::level_controller`]'s module doc (watchers behind one trunk
//! would fight over it).

use std::time::Instant;

use a2uav_common::mav::level_param::LinkValues;
use a2uav_common::planning::formation::Formation;
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::QTable;

use crate::level_controller::{ControllerConfig, LevelChange, LevelController, LinkReport};

/// The controller of the formation in force.
#[derive(Debug)]
pub struct ClosedLoop {
    cfg: ControllerConfig,
    formation: Formation,
    ctl: LevelController,
    origin: Instant,
}

/// A link report as the controller takes it.
pub fn report_of(v: LinkValues) -> LinkReport {
    LinkReport {
        goodput_bytes_per_s: v.goodput_bytes_per_s,
        queueing_delay_us: v.queueing_delay_s.map(|s| (s * 1e6) as u64),
        queued: v.queued,
    }
}

impl ClosedLoop {
    /// The loop for formation `f`; an error names what the plan lacks
    /// (a watcher's scenario not in the Q table, a broken next-hop chain).
    pub fn new(
        cfg: ControllerConfig,
        f: &Formation,
        m: &Mission,
        q: &QTable,
    ) -> Result<Self, String> {
        cfg.validate()?;
        Ok(Self {
            ctl: LevelController::from_plan(cfg.clone(), f, m, q)?,
            cfg,
            formation: f.clone(),
            origin: Instant::now(),
        })
    }

    fn now_us(&self) -> u64 {
        self.origin.elapsed().as_micros() as u64
    }

    /// Rebuilds the controller when the formation in force is not the one
    /// it was made for: `None` when it is, else the levels to send. The
    /// new controller starts at the new plan's levels, but a push sends
    /// missions only to the UAVs whose plan changed: a watcher the new
    /// plan left alone still flies with the level the old loop gave it,
    /// so every watcher of both controllers whose level differs gets the
    /// new plan's level again.
    pub fn follow(
        &mut self,
        f: &Formation,
        m: &Mission,
        q: &QTable,
    ) -> Result<Option<Vec<LevelChange>>, String> {
        if *f == self.formation {
            return Ok(None);
        }
        let next = LevelController::from_plan(self.cfg.clone(), f, m, q)?;
        let resend = next
            .levels()
            .iter()
            .filter(|&(uav, l)| self.ctl.level(*uav).is_some_and(|old| old != *l))
            .map(|(&uav, &level)| LevelChange { uav, level })
            .collect();
        self.ctl = next;
        self.formation = f.clone();
        Ok(Some(resend))
    }

    /// UAV `uav`'s uplink report.
    pub fn report(&mut self, uav: u8, v: LinkValues) -> Vec<LevelChange> {
        let now = self.now_us();
        self.ctl.report(u32::from(uav), report_of(v), now)
    }

    /// Time passes (call about once a second): probes upward when quiet.
    pub fn tick(&mut self) -> Vec<LevelChange> {
        let now = self.now_us();
        self.ctl.tick(now)
    }

    /// The link budget the controller allows UAV `uav`'s uplink (bytes/s),
    /// `None` while it is the plan's capacity.
    pub fn budget(&self, uav: u8) -> Option<f64> {
        self.ctl.budget(u32::from(uav))
    }

    /// The level the loop last sent `uav` (or the plan's).
    pub fn level(&self, uav: u8) -> Option<a2uav_common::CompressionLevel> {
        self.ctl.level(u32::from(uav))
    }

    /// Level changes so far under the formation in force.
    pub fn changes(&self) -> u64 {
        self.ctl.changes()
    }
}

#[cfg(test)]
mod tests {
    use a2uav_common::planning::vocabulary::Role;

    use super::*;
    use crate::planner::tests::test_q;
    use crate::planner::{PlannerKind, plan};

    fn setup() -> (Mission, Formation, QTable, u8) {
        let q = test_q();
        let m = Mission::random(3, 20, 3, &["maritime".to_string()]);
        let f = plan(PlannerKind::Greedy, &m, &q).unwrap();
        let w = f
            .uavs
            .iter()
            .find(|u| u.role == Role::Watch)
            .expect("a watcher");
        (m, f.clone(), q, u8::try_from(w.id).unwrap())
    }

    #[test]
    fn a_congested_uplink_lowers_its_watchers_level_and_a_new_plan_resets_the_loop() {
        let (m, f, q, w) = setup();
        let mut l = ClosedLoop::new(ControllerConfig::for_deadline(500_000), &f, &m, &q).unwrap();
        let planned = f
            .uavs
            .iter()
            .find(|u| u.id == u32::from(w))
            .unwrap()
            .level
            .unwrap();
        // 200 ms of queueing at 20 kB/s on the watcher's own uplink.
        let changes = l.report(
            w,
            LinkValues {
                goodput_bytes_per_s: Some(20_000.0),
                queueing_delay_s: Some(0.2),
                queued: 6,
            },
        );
        let mine = changes
            .iter()
            .find(|c| c.uav == u32::from(w))
            .expect("a change");
        assert!(mine.level > planned, "{planned} → {}", mine.level);
        assert_eq!(l.budget(w), Some(16_000.0));
        assert!(l.changes() >= 1);
        // The same formation: kept. Another one: rebuilt at the plan's
        // levels, and the watcher the loop had degraded, which the new
        // plan leaves alone (so no mission reaches it), is sent its plan
        // level again.
        assert_eq!(l.follow(&f, &m, &q).unwrap(), None);
        let mut g = f.clone();
        g.uavs.retain(|u| u.role != Role::Idle);
        g.uavs.push(a2uav_common::planning::formation::UavPlan {
            id: 999,
            x: 0.0,
            y: 0.0,
            role: Role::Idle,
            target: None,
            next_hop: None,
            level: None,
        });
        let resend = l.follow(&g, &m, &q).unwrap().expect("rebuilt");
        assert_eq!(
            resend,
            vec![LevelChange {
                uav: u32::from(w),
                level: planned
            }]
        );
        assert_eq!(l.level(w), Some(planned));
        assert_eq!(l.budget(w), None);
        assert_eq!(l.changes(), 0);
    }

    #[test]
    fn thresholds_that_cannot_work_are_refused() {
        let (m, f, q, _) = setup();
        let cfg = ControllerConfig {
            headroom: 1.5,
            ..ControllerConfig::for_deadline(500_000)
        };
        let e = ClosedLoop::new(cfg, &f, &m, &q).unwrap_err();
        assert!(e.starts_with("headroom:"), "{e}");
    }

    #[test]
    fn a_report_converts_seconds_to_microseconds() {
        let r = report_of(LinkValues {
            goodput_bytes_per_s: Some(5e5),
            queueing_delay_s: Some(0.125),
            queued: 9,
        });
        assert_eq!(r.queueing_delay_us, Some(125_000));
        assert_eq!(report_of(LinkValues::default()), LinkReport::default());
    }
}
