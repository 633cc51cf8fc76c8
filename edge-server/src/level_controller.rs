//! Closed-loop compression: the watchers' levels follow what the links
//! are measured to carry, AWStream-style (degrade at once, probe upward
//! only after a quiet period, at most one upward change per interval).
//!
//! **Where the loop lives: at the edge.** A watcher sees only its own
//! uplink; the bottleneck is often a relay's trunk further up, shared with
//! other watchers. One controller per watcher at the agents would each
//! react to the same congestion and fight over the trunk (each backs off,
//! the trunk clears, each probes back). The edge already holds the
//! formation, every scenario's Q table and Alg. 2; every hop's uplink
//! measures itself (`uav-agent/src/uplink_policy.rs`) and
//! reports to the edge, and the edge computes one split for all watchers
//! and sends the levels that change. The split is Alg. 2 with
//! water-filling ([`split`]: targets in ascending order of best-quality
//! load, each link's residual shared among the targets still to be served
//! through it, the best level that fits; the rule of `greedy-archive`, see
//! [`crate::planner::compression`]), run over *budgets* in place of the
//! plan's link capacities, so watchers behind one bottleneck get a fair
//! split of what the bottleneck really carries. The plan's levels are the
//! ceiling, and they hold exactly for every watcher that no budgeted link
//! reaches (none on its path, nor on the paths of the watchers it shares
//! links with), whichever planner made them: the printed Alg. 2 of
//! `greedy` splits a trunk unevenly, so the water-filling split of the
//! capacities is not always the plan, and a cut in one branch of the tree
//! must not re-split another.
//!
//! **The rules**, per link, on each report:
//! - *congested*: the queueing delay passed `delay_fraction` × Δ, or
//!   `queue_tasks` tasks wait. The link's budget becomes `headroom` × the
//!   measured goodput (bytes per busy second, i.e. what the link carries
//!   when it has something to carry), and the split is recomputed at once.
//!   The budget is set from the rate, not multiplied down, so repeated
//!   reports of one congestion settle on one split instead of spiralling.
//! - *probe*: once no link has been congested for the quiet period, and
//!   no level has changed for `min_interval_us`, every budget below the
//!   plan's capacity grows by `probe_gain` (up to the capacity, where it
//!   is dropped and the plan's capacity counts again) until some level
//!   rises (the first step of a probe by the current gain, any further
//!   steps the same probe needs by `probe_gain`). Probing raises levels
//!   one interval at a time until a link
//!   congests again or the plan's levels are back. A probe that holds
//!   makes the next one bolder: the gain compounds (1.5, 2.25, 3.4, …,
//!   at most `max_probe_gain`) until a link congests, which sets it back
//!   to `probe_gain`. So a link that comes back after a deep cut is
//!   climbed in a few intervals instead of one 1.5× step each (from 0.8 ×
//!   0.6 MB/s back to a 2.5 MB/s plan: three probes, not five), while the
//!   first probe after a congestion is as cautious as ever. A²-TPP's
//!   levels are the ceiling: the controller never sends a watcher above
//!   the quality the plan gave it.
//! - *stall*: a congested report with no rate (nothing carried in the
//!   whole window) halves the link's budget, report after report.
//! - *backoff*: a probe followed by congestion within the base quiet
//!   period found the ceiling; the quiet period doubles (`quiet_us` up to
//!   `max_quiet_us`), so a link that stays low, or swings faster than the
//!   loop can follow, costs fewer failed probes. A probe that holds
//!   (no congestion for `quiet_us`) resets it. The cap is short (10 s, twice the base period) because a
//!   restored link is found only by probing: with a 60 s cap, measured on
//!   the testbed's trunk cut, the failed probes of a 60 s cut had grown
//!   the quiet period to 20–40 s, and for the 20 s after the restore the
//!   closed loop accomplished 0.80× the open loop's tasks
//!   (docs/closed-loop.md). A failed probe costs about one report period
//!   of queueing; a missed restore costs the quiet period at the cut's
//!   levels.
//!
//! Sans-IO: the caller hands in reports and the time (µs, any monotonic
//! origin) and sends the [`LevelChange`]s it gets back; the tests drive it
//! in virtual time over a fluid model of a shaped link.

use std::collections::BTreeMap;

use a2uav_common::CompressionLevel;
use a2uav_common::planning::formation::{Formation, UavPlan};
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::{QEntry, QTable};
use a2uav_common::planning::vocabulary::{NextHop, Role};
use serde::Serialize;

/// A link, named by the UAV whose uplink (to its next hop) it is.
pub type LinkId = u32;

/// The controller's thresholds.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Δ, µs.
    pub deadline_us: u64,
    /// Share of a congested link's measured rate its watchers may load.
    pub headroom: f64,
    /// Queueing delay, as a share of Δ, that counts as congestion.
    pub delay_fraction: f64,
    /// Tasks waiting at a hop that count as congestion.
    pub queue_tasks: u64,
    /// No probe before this long without congestion (µs).
    pub quiet_us: u64,
    /// At most one upward change per this (µs).
    pub min_interval_us: u64,
    /// A probe multiplies the budgets below capacity by this (the first
    /// probe after a congestion).
    pub probe_gain: f64,
    /// A probe that holds multiplies the next probe's gain by
    /// `probe_gain`, up to this.
    pub max_probe_gain: f64,
    /// A probe that congests a link within `quiet_us` doubles the quiet
    /// period, up to this (µs); one that holds for `quiet_us` resets it.
    pub max_quiet_us: u64,
}

impl ControllerConfig {
    /// The defaults for a mission with deadline `deadline_us`.
    pub fn for_deadline(deadline_us: u64) -> Self {
        Self {
            deadline_us,
            headroom: 0.8,
            delay_fraction: 0.25,
            queue_tasks: 4,
            quiet_us: 5_000_000,
            min_interval_us: 3_000_000,
            probe_gain: 1.5,
            max_probe_gain: 8.0,
            max_quiet_us: 10_000_000,
        }
    }

    /// Refuses thresholds that cannot work, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.headroom > 0.0 && self.headroom <= 1.0) {
            return Err(format!(
                "headroom: expected 0 < headroom <= 1, got {}",
                self.headroom
            ));
        }
        if !(self.delay_fraction > 0.0 && self.delay_fraction < 1.0) {
            return Err(format!(
                "delay_fraction: expected 0 < delay_fraction < 1, got {}",
                self.delay_fraction
            ));
        }
        if self.probe_gain.is_nan() || self.probe_gain <= 1.0 {
            return Err(format!("probe_gain: expected > 1, got {}", self.probe_gain));
        }
        if self.max_probe_gain.is_nan() || self.max_probe_gain < self.probe_gain {
            return Err(format!(
                "max_probe_gain: expected at least probe_gain ({}), got {}",
                self.probe_gain, self.max_probe_gain
            ));
        }
        if self.max_quiet_us < self.quiet_us {
            return Err(format!(
                "max_quiet_us: expected at least quiet_us ({}), got {}",
                self.quiet_us, self.max_quiet_us
            ));
        }
        if self.queue_tasks == 0 {
            return Err("queue_tasks: expected at least 1".into());
        }
        Ok(())
    }
}

/// One watcher: its UAV, the links from it to σ (its own uplink first),
/// and its target's Q profile (best quality first, as in the Q table).
#[derive(Clone, Debug)]
pub struct Watcher {
    pub uav: u32,
    pub path: Vec<LinkId>,
    pub profile: Vec<QEntry>,
}

/// What a hop's uplink reported.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkReport {
    /// Bytes per busy second; `None` when no send ended in the report's
    /// window (2 s at the agents): nothing sent yet, or a stalled hop.
    pub goodput_bytes_per_s: Option<f64>,
    /// Mean queueing delay over the report's window, µs.
    pub queueing_delay_us: Option<u64>,
    /// Tasks waiting at the hop.
    pub queued: u64,
}

/// A level to send to a watcher.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct LevelChange {
    pub uav: u32,
    pub level: CompressionLevel,
}

#[derive(Clone, Debug)]
struct Link {
    /// The plan's capacity W of the link (bytes/s).
    capacity: f64,
    /// What the controller lets the watchers load it with; `None`: the
    /// capacity.
    budget: Option<f64>,
}

/// The controller (see the module doc).
#[derive(Clone, Debug)]
pub struct LevelController {
    cfg: ControllerConfig,
    fps: f64,
    watchers: Vec<Watcher>,
    links: BTreeMap<LinkId, Link>,
    levels: BTreeMap<u32, CompressionLevel>,
    /// The plan's levels: the ceiling.
    planned: BTreeMap<u32, CompressionLevel>,
    last_congestion_us: Option<u64>,
    last_change_us: Option<u64>,
    changes: u64,
    /// The quiet period now (grows with failed probes).
    quiet_now_us: u64,
    /// The last probe, until it is judged.
    probe_at_us: Option<u64>,
    /// The next probe's gain (compounds while probes hold).
    gain_now: f64,
    /// Whether the last probe was credited as holding.
    probe_credited: bool,
}

impl LevelController {
    /// A controller for `watchers` at `fps`, with the plan's link
    /// capacities. It starts at the water-filling split of those
    /// capacities, which is also its ceiling; [`LevelController::from_plan`]
    /// puts the formation's own levels in their place.
    pub fn new(
        cfg: ControllerConfig,
        fps: f64,
        watchers: Vec<Watcher>,
        capacity: &BTreeMap<LinkId, f64>,
    ) -> Self {
        let links = capacity
            .iter()
            .map(|(&id, &c)| {
                (
                    id,
                    Link {
                        capacity: c,
                        budget: None,
                    },
                )
            })
            .collect();
        let mut c = Self {
            quiet_now_us: cfg.quiet_us,
            gain_now: cfg.probe_gain,
            cfg,
            fps,
            watchers,
            links,
            levels: BTreeMap::new(),
            planned: BTreeMap::new(),
            last_congestion_us: None,
            last_change_us: None,
            changes: 0,
            probe_at_us: None,
            probe_credited: false,
        };
        c.levels = c.split_now();
        c.planned = c.levels.clone();
        c
    }

    /// The controller for a plan: its watchers, the next-hop chains from
    /// each to σ, and each link's capacity under the mission's link model.
    pub fn from_plan(
        cfg: ControllerConfig,
        f: &Formation,
        m: &Mission,
        q: &QTable,
    ) -> Result<Self, String> {
        let by_id: BTreeMap<u32, &UavPlan> = f.uavs.iter().map(|u| (u.id, u)).collect();
        let mut capacity = BTreeMap::new();
        let mut watchers = Vec::new();
        for u in f.uavs.iter().filter(|u| u.role == Role::Watch) {
            let Some(target) = u.target else { continue };
            let scenario = m
                .targets
                .iter()
                .find(|t| t.id == target)
                .map(|t| t.scenario.as_str())
                .ok_or_else(|| {
                    format!("UAV {} watches target {target}, not in the mission", u.id)
                })?;
            let profile = q
                .profile(scenario)
                .map_err(|e| format!("UAV {}: {e}", u.id))?
                .levels
                .clone();
            let mut path = Vec::new();
            let mut at: &UavPlan = u;
            loop {
                if path.contains(&at.id) || path.len() > f.uavs.len() {
                    return Err(format!("the next hops from UAV {} form a loop", u.id));
                }
                path.push(at.id);
                let (next_pos, next) = match at.next_hop {
                    Some(NextHop::Edge) => (f.edge, None),
                    Some(NextHop::Uav(j)) => {
                        let n = by_id.get(&j).ok_or_else(|| {
                            format!("UAV {}'s next hop {j} is not planned", at.id)
                        })?;
                        (n.pos(), Some(*n))
                    }
                    None => return Err(format!("UAV {} carries tasks but has no next hop", at.id)),
                };
                capacity.insert(at.id, m.link.capacity(at.pos().dist(next_pos), m.r_com));
                match next {
                    Some(n) => at = n,
                    None => break,
                }
            }
            watchers.push(Watcher {
                uav: u.id,
                path,
                profile,
            });
        }
        let mut c = Self::new(cfg, m.fps, watchers, &capacity);
        // The formation's own levels are what the watchers fly with and the
        // ceiling, whichever planner (or operator) set them; Alg. 2's split
        // of the capacities is only the fallback for a watcher without one.
        for u in f.uavs.iter().filter(|u| u.role == Role::Watch) {
            if let (Some(l), true) = (u.level, c.levels.contains_key(&u.id)) {
                c.levels.insert(u.id, l);
                c.planned.insert(u.id, l);
            }
        }
        Ok(c)
    }

    /// The level the controller last sent `uav` (or the plan's).
    pub fn level(&self, uav: u32) -> Option<CompressionLevel> {
        self.levels.get(&uav).copied()
    }

    /// Every watcher's current level.
    pub fn levels(&self) -> &BTreeMap<u32, CompressionLevel> {
        &self.levels
    }

    /// Level changes sent so far.
    pub fn changes(&self) -> u64 {
        self.changes
    }

    /// The budget of `link` (bytes/s), `None` while it is the plan's
    /// capacity.
    pub fn budget(&self, link: LinkId) -> Option<f64> {
        self.links.get(&link).and_then(|l| l.budget)
    }

    /// A report of `link` at `now_us`; degrades at once when it shows
    /// congestion.
    pub fn report(&mut self, link: LinkId, r: LinkReport, now_us: u64) -> Vec<LevelChange> {
        // A link outside the plan (an idle UAV's, a stale tree's) says
        // nothing about the watchers' paths.
        if !self.links.contains_key(&link) {
            return Vec::new();
        }
        let limit_us = (self.cfg.deadline_us as f64 * self.cfg.delay_fraction) as u64;
        let congested =
            r.queued >= self.cfg.queue_tasks || r.queueing_delay_us.is_some_and(|d| d > limit_us);
        if !congested {
            return Vec::new();
        }
        self.last_congestion_us = Some(now_us);
        self.gain_now = self.cfg.probe_gain;
        if let Some(t) = self.probe_at_us.take() {
            if now_us.saturating_sub(t) < self.cfg.quiet_us {
                // The probe found the ceiling: wait longer before the next.
                // Judged over the base quiet period, not only until the
                // probe was credited as holding (`min_interval_us`): a
                // small overshoot fills the queue slowly, and a failure
                // seen after the credit must still back off.
                self.quiet_now_us = (self.quiet_now_us * 2).min(self.cfg.max_quiet_us);
            }
        }
        let Some(l) = self.links.get_mut(&link) else {
            return Vec::new();
        };
        let budget = match r.goodput_bytes_per_s.filter(|g| g.is_finite() && *g > 0.0) {
            Some(rate) => (self.cfg.headroom * rate).min(l.capacity),
            // Congested, and nothing carried in the whole window: the hop
            // is stalled (out of range, a blocked socket). Halve what it
            // may carry on every such report, down to the coarsest
            // levels, instead of waiting for a rate that never comes. The
            // floor (a thousandth of the capacity, below any watcher's
            // coarsest level) keeps a long stall from halving it to 0.
            None => (0.5 * l.budget.unwrap_or(l.capacity)).max(1e-3 * l.capacity),
        };
        // Only ever lowered here: a congested link does not earn more, and
        // one measured to carry its plan capacity keeps the plan.
        if budget >= l.capacity || l.budget.is_some_and(|b| b <= budget) {
            return Vec::new();
        }
        l.budget = Some(budget);
        self.apply(now_us)
    }

    /// Time passes; probes upward when the links have been quiet.
    pub fn tick(&mut self, now_us: u64) -> Vec<LevelChange> {
        if let Some(t) = self.probe_at_us {
            let age = now_us.saturating_sub(t);
            if age >= self.cfg.min_interval_us && !self.probe_credited {
                // The probe held for an interval: the next may follow,
                // bolder.
                self.probe_credited = true;
                self.gain_now = (self.gain_now * self.cfg.probe_gain).min(self.cfg.max_probe_gain);
            }
            if age >= self.cfg.quiet_us {
                // Out of the failure window: the quiet period is the base
                // one again (reset only now, so that a failure late in the
                // window doubles the grown period, not the base).
                self.probe_at_us = None;
                self.quiet_now_us = self.cfg.quiet_us;
            }
        }
        let quiet = self
            .last_congestion_us
            .is_none_or(|t| now_us.saturating_sub(t) >= self.quiet_now_us);
        let settled = self
            .last_change_us
            .is_none_or(|t| now_us.saturating_sub(t) >= self.cfg.min_interval_us);
        if !quiet || !settled || self.levels == self.planned {
            return Vec::new();
        }
        // Raise every budget until some level changes (or all are back at
        // capacity): one upward step per interval.
        let mut gain = self.gain_now;
        loop {
            let mut raised = false;
            for l in self.links.values_mut() {
                if let Some(b) = l.budget {
                    let next = b * gain;
                    // A budget that does not grow (0) goes back to the
                    // capacity, so the loop ends.
                    l.budget = (next < l.capacity && next > b).then_some(next);
                    raised = true;
                }
            }
            let changes = self.apply(now_us);
            if !changes.is_empty() {
                self.probe_at_us = Some(now_us);
                self.probe_credited = false;
                return changes;
            }
            if !raised {
                return changes;
            }
            // A step that changed no level was too small to count: the
            // next is the cautious one.
            gain = self.cfg.probe_gain;
        }
    }

    fn split_now(&self) -> BTreeMap<u32, CompressionLevel> {
        let residual: BTreeMap<LinkId, f64> = self
            .links
            .iter()
            .map(|(&id, l)| (id, l.budget.unwrap_or(l.capacity)))
            .collect();
        split(&self.watchers, residual, self.fps)
    }

    /// The watchers no budget reaches: none of the links on their paths,
    /// nor on the paths of the watchers they share a link with (and so
    /// on), has a budget. They are split-independent of every budgeted
    /// link, so the plan's own levels hold for them.
    fn untouched(&self) -> Vec<u32> {
        let mut hot: std::collections::BTreeSet<LinkId> = self
            .links
            .iter()
            .filter(|(_, l)| l.budget.is_some())
            .map(|(&id, _)| id)
            .collect();
        let mut touched = vec![false; self.watchers.len()];
        loop {
            let mut grew = false;
            for (i, w) in self.watchers.iter().enumerate() {
                if !touched[i] && w.path.iter().any(|l| hot.contains(l)) {
                    touched[i] = true;
                    grew = true;
                    hot.extend(w.path.iter().copied());
                }
            }
            if !grew {
                break;
            }
        }
        self.watchers
            .iter()
            .zip(touched)
            .filter(|(_, t)| !t)
            .map(|(w, _)| w.uav)
            .collect()
    }

    fn apply(&mut self, now_us: u64) -> Vec<LevelChange> {
        // Where no budget reaches (a branch of the tree whose links are
        // all at their plan capacity, or the whole tree once restored) the
        // plan's own levels hold, whichever rule made them: `greedy`'s
        // printed Alg. 2 gives the first targets on a trunk more than the
        // water-filling split would, so the split of the capacities is not
        // always the plan. Watchers that share no link split
        // independently, so the split elsewhere is unchanged by this.
        let mut next = self.split_now();
        for uav in self.untouched() {
            if let Some(&l) = self.planned.get(&uav) {
                next.insert(uav, l);
            }
        }
        let mut out = Vec::new();
        for (&uav, &level) in &next {
            // Never above the plan's quality.
            let ceiling = self.planned.get(&uav).copied().unwrap_or(level);
            let level = level.max(ceiling);
            if self.levels.get(&uav) != Some(&level) {
                self.levels.insert(uav, level);
                out.push(LevelChange { uav, level });
            }
        }
        if !out.is_empty() {
            self.last_change_us = Some(now_us);
            self.changes += out.len() as u64;
        }
        out
    }
}

/// Alg. 2's water-filling (see [`crate::planner::compression`]) over
/// `residual` (bytes/s per link): targets in ascending order of their
/// best-quality load, each given the best level whose load fits the
/// smallest residual-per-remaining-target along its path (level 100 when
/// none does); what it carries is taken from every link of its path. A
/// link missing from `residual` does not constrain.
pub fn split(
    watchers: &[Watcher],
    mut residual: BTreeMap<LinkId, f64>,
    fps: f64,
) -> BTreeMap<u32, CompressionLevel> {
    let mut order: Vec<&Watcher> = watchers.iter().filter(|w| !w.profile.is_empty()).collect();
    order.sort_by(|a, b| a.profile[0].mean_bytes.total_cmp(&b.profile[0].mean_bytes));
    let mut users: BTreeMap<LinkId, usize> = BTreeMap::new();
    for w in &order {
        for l in &w.path {
            *users.entry(*l).or_default() += 1;
        }
    }
    let mut out = BTreeMap::new();
    for w in order {
        let b = w
            .path
            .iter()
            .filter_map(|l| residual.get(l).map(|r| r / users[l].max(1) as f64))
            .fold(f64::INFINITY, f64::min);
        for l in &w.path {
            if let Some(u) = users.get_mut(l) {
                *u -= 1;
            }
        }
        let best = &w.profile[0];
        let cap = b.min(best.mean_bytes * fps) + 1e-9;
        let entry = w
            .profile
            .iter()
            .find(|e| e.mean_bytes * fps <= cap)
            .unwrap_or_else(|| w.profile.last().unwrap_or(best));
        let carried = (entry.mean_bytes * fps).min(b.max(0.0));
        for l in &w.path {
            if let Some(r) = residual.get_mut(l) {
                *r -= carried;
            }
        }
        out.insert(w.uav, entry.level);
    }
    out
}

#[cfg(test)]
mod tests;
