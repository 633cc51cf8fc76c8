//! The level controller in virtual time, over a fluid model of shaped
//! links: a step cut and its restoration, an oscillating link, two
//! watchers on one trunk, and the plan's split as the starting point.

use super::*;
use crate::planner::tests::test_q;
use crate::planner::{PlannerKind, plan};

const DELTA: u64 = 500_000;
const FPS: f64 = 24.0;

fn profile(scenario: &str) -> Vec<QEntry> {
    test_q().profile(scenario).unwrap().levels.clone()
}

fn load(p: &[QEntry], level: CompressionLevel) -> f64 {
    p.iter().find(|e| e.level == level).unwrap().mean_bytes * FPS
}

/// A link as a fluid queue: what is offered joins the queue, the link
/// serves its rate.
#[derive(Default)]
struct Fluid {
    queue: f64,
    served: f64,
    busy_s: f64,
}

impl Fluid {
    /// The agents drop what waited longer than Δ, so the queue holds at
    /// most Δ of the link's rate.
    fn step(&mut self, rate: f64, offered: f64, dt: f64) {
        self.queue = (self.queue + offered * dt).min(rate * DELTA as f64 / 1e6);
        let s = self.queue.min(rate * dt);
        self.queue -= s;
        self.served += s;
        self.busy_s += s / rate;
    }

    /// The uplink's report for the last interval; resets the meter.
    fn report(&mut self, rate: f64, task_bytes: f64) -> LinkReport {
        let r = LinkReport {
            goodput_bytes_per_s: (self.busy_s > 0.0).then(|| self.served / self.busy_s),
            queueing_delay_us: Some((self.queue / rate * 1e6) as u64),
            queued: (self.queue / task_bytes) as u64,
        };
        self.served = 0.0;
        self.busy_s = 0.0;
        r
    }
}

/// Runs `secs` of one-watcher-per-entry traffic over links whose rate at
/// time t is `rate(link, t)`; reports every second, ticks every 100 ms.
/// Returns, per 100 ms step, (time, levels, each link's queueing delay).
#[allow(clippy::type_complexity)]
fn run(
    c: &mut LevelController,
    links: &[LinkId],
    rate: impl Fn(LinkId, f64) -> f64,
    secs: f64,
) -> Vec<(f64, BTreeMap<u32, CompressionLevel>, BTreeMap<LinkId, f64>)> {
    let mut fluid: BTreeMap<LinkId, Fluid> = links.iter().map(|&l| (l, Fluid::default())).collect();
    let watchers = c.watchers.clone();
    let mut out = Vec::new();
    let dt = 0.1;
    for step in 0..(secs / dt) as u64 {
        let t = step as f64 * dt;
        let now = (t * 1e6) as u64;
        for (&l, f) in &mut fluid {
            let offered: f64 = watchers
                .iter()
                .filter(|w| w.path.contains(&l))
                .map(|w| load(&w.profile, c.levels()[&w.uav]))
                .sum();
            f.step(rate(l, t), offered, dt);
        }
        if step % 10 == 9 {
            for (&l, f) in &mut fluid {
                let n = watchers
                    .iter()
                    .filter(|w| w.path.contains(&l))
                    .count()
                    .max(1);
                let task = watchers
                    .iter()
                    .filter(|w| w.path.contains(&l))
                    .map(|w| load(&w.profile, c.levels()[&w.uav]) / FPS)
                    .sum::<f64>()
                    / n as f64;
                let r = f.report(rate(l, t), task.max(1.0));
                c.report(l, r, now);
            }
        }
        c.tick(now);
        let delays = fluid
            .iter()
            .map(|(&l, f)| (l, f.queue / rate(l, t)))
            .collect();
        out.push((t, c.levels().clone(), delays));
    }
    out
}

/// The formation's level per watcher.
fn watcher_levels(f: &Formation) -> BTreeMap<u32, CompressionLevel> {
    f.uavs
        .iter()
        .filter(|u| u.role == Role::Watch)
        .filter_map(|u| Some((u.id, u.level?)))
        .collect()
}

fn one_watcher() -> LevelController {
    let w = Watcher {
        uav: 1,
        path: vec![1],
        profile: profile("maritime"),
    };
    LevelController::new(
        ControllerConfig::for_deadline(DELTA),
        FPS,
        vec![w],
        &BTreeMap::from([(1, 2.5e6)]),
    )
}

#[test]
fn a_cut_degrades_at_once_and_the_restore_brings_the_plans_level_back() {
    let mut c = one_watcher();
    let planned = c.levels()[&1];
    let p = profile("maritime");
    assert!(load(&p, planned) <= 2.5e6, "the plan fits its link");
    // 2.5 MB/s, cut to 0.6 MB/s from 10 s to 70 s, then restored.
    let cut = |_: LinkId, t: f64| {
        if (10.0..70.0).contains(&t) {
            0.6e6
        } else {
            2.5e6
        }
    };
    let trace = run(&mut c, &[1], cut, 120.0);
    assert!(c.changes() >= 3, "{} changes", c.changes());
    let at = |t: f64| &trace[(t * 10.0).round() as usize];
    // Before the cut nothing moves.
    assert_eq!(at(9.9).1[&1], planned);
    // Within 2 s of the cut (at most two reports) the level is coarser
    // and its load fits the headroom of the cut rate.
    let degraded = at(12.0).1[&1];
    assert!(degraded > planned, "{degraded:?} after the cut");
    assert!(load(&p, degraded) <= 0.8 * 0.6e6 + 1.0);
    // The backlog drains within 5 s of the cut; afterwards the queueing
    // delay passes the congestion mark (Δ/4) only while a probe finds the
    // ceiling: under 10 % of the cut's remaining 55 s.
    let limit = DELTA as f64 / 1e6 / 4.0;
    assert!(at(15.0).2[&1] < limit, "delay {} s at 15 s", at(15.0).2[&1]);
    let over = trace[150..700].iter().filter(|s| s.2[&1] > limit).count();
    assert!(over < 55, "{over} of 550 steps over Δ/4 in the cut");
    // Failed probes back off: the waits between them never shrink and
    // grow from the base quiet period to its cap.
    let ups: Vec<f64> = trace[150..700]
        .windows(2)
        .filter(|w| w[1].1[&1] < w[0].1[&1])
        .map(|w| w[1].0)
        .collect();
    assert!((2..=6).contains(&ups.len()), "probes in the cut at {ups:?}");
    let gaps: Vec<f64> = ups.windows(2).map(|g| g[1] - g[0]).collect();
    for g in gaps.windows(2) {
        assert!(g[1] >= g[0] - 0.15, "probes at {ups:?}");
    }
    assert!(
        gaps.last().is_some_and(|&g| g > 10.0 && g < 12.0),
        "probes at {ups:?}"
    );
    // After the restore the probes climb back to the plan's level, never
    // beyond it: the first within the capped quiet period, the rest
    // compounding, so the plan's level is back within 20 s.
    let back = trace[700..]
        .iter()
        .find(|s| s.1[&1] == planned)
        .map(|s| s.0);
    assert!(
        back.is_some_and(|t| t < 90.0),
        "plan's level back at {back:?}"
    );
    assert!(
        trace[700..]
            .iter()
            .filter(|s| s.0 >= 90.0)
            .all(|s| s.1[&1] == planned)
    );
    assert!(trace.iter().all(|s| s.1[&1] >= planned));
}

#[test]
fn an_oscillating_link_changes_upward_at_most_once_per_interval() {
    let mut c = one_watcher();
    let cfg = ControllerConfig::for_deadline(DELTA);
    // 2 s at 2.5 MB/s, 2 s at 0.6 MB/s, for two minutes.
    let osc = |_: LinkId, t: f64| {
        if (t as u64 / 2) % 2 == 1 {
            0.6e6
        } else {
            2.5e6
        }
    };
    let trace = run(&mut c, &[1], osc, 120.0);
    let mut ups = Vec::new();
    for w in trace.windows(2) {
        if w[1].1[&1] < w[0].1[&1] {
            ups.push(w[1].0);
        }
    }
    for pair in ups.windows(2) {
        assert!(
            (pair[1] - pair[0]) * 1e6 >= cfg.min_interval_us as f64 - 1.0,
            "upward changes at {ups:?}"
        );
    }
    // It settles low and probes only after the quiet period instead of
    // chasing every swing: the period doubles from 5 s to its 10 s cap,
    // so after the first two probes they come at least 10 s apart: at
    // most ten in two minutes, against 30 swings, each probe one level
    // change up and one back down.
    assert!(!ups.is_empty() && ups.len() <= 10, "probed at {ups:?}");
    for g in ups.windows(2).skip(1) {
        assert!(
            (g[1] - g[0]) * 1e6 >= cfg.max_quiet_us as f64,
            "probed at {ups:?}"
        );
    }
    assert!(
        c.changes() <= 2 * ups.len() as u64 + 1,
        "{} changes",
        c.changes()
    );
}

#[test]
fn two_watchers_behind_one_trunk_converge_to_the_same_fair_split() {
    let watchers = vec![
        Watcher {
            uav: 1,
            path: vec![1, 3],
            profile: profile("maritime"),
        },
        Watcher {
            uav: 2,
            path: vec![2, 3],
            profile: profile("tools"),
        },
    ];
    let cap = BTreeMap::from([(1, 10e6), (2, 10e6), (3, 2.5e6)]);
    let mut c = LevelController::new(ControllerConfig::for_deadline(DELTA), FPS, watchers, &cap);
    let cut = |l: LinkId, t: f64| if l == 3 && t >= 5.0 { 0.6e6 } else { cap[&l] };
    let trace = run(&mut c, &[1, 2, 3], cut, 120.0);
    let last = &trace.last().unwrap().1;
    // Identical byte profiles: each gets half of the trunk's budget, and
    // they move together at every step (one split, no fight).
    assert_eq!(last[&1], last[&2], "{last:?}");
    // (Before the cut they hold the plan's split, where the one served
    // second takes what the first one's level left.)
    assert!(trace[60..].iter().all(|s| s.1[&1] == s.1[&2]));
    let total = load(&profile("maritime"), last[&1]) + load(&profile("tools"), last[&2]);
    assert!(total <= 0.8 * 0.6e6 + 1.0, "{total} B/s on the trunk");
    // Converged: in the last minute only probes (up and back down, for
    // both watchers at once), at most one per capped quiet period.
    let cfg = ControllerConfig::for_deadline(DELTA);
    let moves = trace[600..].windows(2).filter(|w| w[1].1 != w[0].1).count();
    let most = 2 * (60_000_000 / cfg.max_quiet_us) as usize;
    assert!(moves <= most, "{moves} moves in the last minute");
    // The watchers' own links never congested, so only the trunk has a
    // budget.
    assert_eq!((c.budget(1), c.budget(2)), (None, None));
    assert!(c.budget(3).is_some());
}

#[test]
fn repeated_reports_of_one_congestion_do_not_spiral() {
    let mut c = one_watcher();
    let r = congested(Some(0.6e6));
    let first = c.report(1, r, 1_000_000);
    assert_eq!(first.len(), 1);
    for i in 2..20 {
        assert!(c.report(1, r, i * 1_000_000).is_empty());
    }
    assert_eq!(c.budget(1), Some(0.8 * 0.6e6));
    // A report that shows no congestion changes nothing by itself.
    let calm = LinkReport {
        goodput_bytes_per_s: Some(0.6e6),
        queueing_delay_us: Some(1_000),
        queued: 0,
    };
    assert!(c.report(1, calm, 30_000_000).is_empty());
}

/// A profile of all 100 levels whose load falls by 2 % per level: every
/// probe's first step up changes the level, so each probe's budget is
/// exactly one gain above the last.
fn fine_profile() -> Vec<QEntry> {
    (1..=100u32)
        .map(|l| QEntry {
            level: CompressionLevel::new(l).unwrap(),
            accuracy: 0.9,
            ci95: [0.8, 0.95],
            mean_bytes: 100_000.0 * 0.98f64.powi(l as i32 - 1),
            images: 25,
            per_class: BTreeMap::new(),
        })
        .collect()
}

/// One watcher with [`fine_profile`] on a 2.5 MB/s uplink.
fn fine_watcher(cfg: ControllerConfig) -> LevelController {
    let w = Watcher {
        uav: 1,
        path: vec![1],
        profile: fine_profile(),
    };
    LevelController::new(cfg, FPS, vec![w], &BTreeMap::from([(1, 2.5e6)]))
}

/// A report of congestion (400 ms of queueing, 20 tasks waiting) with
/// `goodput` measured (`None`: nothing carried in the window).
fn congested(goodput: Option<f64>) -> LinkReport {
    LinkReport {
        goodput_bytes_per_s: goodput,
        queueing_delay_us: Some(400_000),
        queued: 20,
    }
}

/// Ticks every 100 ms after `t` until a probe changes a level; its time.
fn next_probe(c: &mut LevelController, t: &mut u64) -> u64 {
    let start = *t;
    loop {
        *t += 100_000;
        assert!(
            *t < start + 100_000_000,
            "no probe within 100 s of {start} µs"
        );
        if !c.tick(*t).is_empty() {
            return *t;
        }
    }
}

#[test]
fn probes_that_hold_compound_and_a_congestion_makes_them_cautious_again() {
    let mut c = fine_watcher(ControllerConfig::for_deadline(DELTA));
    let jam = congested(Some(0.6e6));
    assert_eq!(c.report(1, jam, 0).len(), 1);
    // No congestion: each probe's budget against the one before.
    let mut budgets = vec![c.budget(1).unwrap()];
    let mut t = 0;
    for _ in 0..3 {
        next_probe(&mut c, &mut t);
        budgets.push(c.budget(1).unwrap_or(2.5e6));
    }
    let ratios: Vec<f64> = budgets.windows(2).map(|b| b[1] / b[0]).collect();
    for (r, want) in ratios.iter().zip([1.5, 2.25]) {
        assert!((r - want).abs() < 1e-9, "ratios {ratios:?}");
    }
    // From 0.8 × 0.6 MB/s: 0.72, then 1.62 MB/s; the third (× 3.375)
    // passes the capacity, so the budget is dropped and the plan's level
    // is back (one 1.5× step each would take five probes).
    assert_eq!(c.budget(1), None, "ratios {ratios:?}");
    // A congestion sets the gain back: the next probe is 1.5× again.
    t += 1_000_000;
    assert_eq!(c.report(1, jam, t).len(), 1);
    let b = c.budget(1).unwrap();
    next_probe(&mut c, &mut t);
    assert!((c.budget(1).unwrap() / b - 1.5).abs() < 1e-9);
    assert_eq!(c.changes(), 6);
}

#[test]
fn a_congestion_late_in_a_credited_probes_window_still_backs_off() {
    // A long cap, so that a second doubling shows.
    let mut c = fine_watcher(ControllerConfig {
        max_quiet_us: 40_000_000,
        ..ControllerConfig::for_deadline(DELTA)
    });
    let jam = congested(Some(0.6e6));
    let mut t = 0;
    assert_eq!(c.report(1, jam, t).len(), 1);
    let mut waits = Vec::new();
    for _ in 0..2 {
        let jammed = t;
        // A probe after the quiet period, a second one when the first is
        // credited (3 s), and a congestion 1 s later: the second probe
        // failed.
        let p1 = next_probe(&mut c, &mut t);
        waits.push(p1 - jammed);
        let p2 = next_probe(&mut c, &mut t);
        assert!((3_000_000..3_200_000).contains(&(p2 - p1)), "{p1} {p2}");
        t = p2 + 1_000_000;
        let _ = c.report(1, jam, t);
    }
    let jammed = t;
    waits.push(next_probe(&mut c, &mut t) - jammed);
    // 5 s, 10 s, 20 s: each failure doubles the period the last one grew,
    // although a credited probe came in between.
    for (w, want) in waits.iter().zip([5_000_000, 10_000_000, 20_000_000]) {
        assert!((want..want + 200_000).contains(w), "waits {waits:?}");
    }
}

#[test]
fn the_controller_starts_from_the_plans_levels() {
    let q = test_q();
    let scen = vec!["maritime".to_string(), "tools".to_string()];
    let mut compared = 0;
    for seed in 0..6 {
        let m = Mission::random(seed, 30, 5, &scen);
        let f = plan(PlannerKind::Greedy, &m, &q).unwrap();
        let c =
            LevelController::from_plan(ControllerConfig::for_deadline(DELTA), &f, &m, &q).unwrap();
        let planned = watcher_levels(&f);
        assert_eq!(c.levels(), &planned, "seed {seed}");
        compared += planned.len();
    }
    assert!(compared >= 6, "only {compared} watchers compared");
}

#[test]
fn a_plan_with_a_dangling_next_hop_is_refused() {
    let q = test_q();
    let scen = vec!["maritime".to_string()];
    let m = Mission::random(1, 20, 3, &scen);
    let mut f = plan(PlannerKind::Greedy, &m, &q).unwrap();
    let w = f
        .uavs
        .iter_mut()
        .find(|u| u.role == Role::Watch)
        .expect("a watcher");
    w.next_hop = Some(NextHop::Uav(999));
    let id = w.id;
    let e =
        LevelController::from_plan(ControllerConfig::for_deadline(DELTA), &f, &m, &q).unwrap_err();
    assert_eq!(e, format!("UAV {id}'s next hop 999 is not planned"));
}

#[test]
fn thresholds_that_cannot_work_are_refused_by_name() {
    let ok = ControllerConfig::for_deadline(DELTA);
    assert_eq!(ok.validate(), Ok(()));
    for (cfg, field) in [
        (
            ControllerConfig {
                headroom: 0.0,
                ..ok.clone()
            },
            "headroom",
        ),
        (
            ControllerConfig {
                headroom: 1.5,
                ..ok.clone()
            },
            "headroom",
        ),
        (
            ControllerConfig {
                delay_fraction: 1.0,
                ..ok.clone()
            },
            "delay_fraction",
        ),
        (
            ControllerConfig {
                probe_gain: 1.0,
                ..ok.clone()
            },
            "probe_gain",
        ),
        (
            ControllerConfig {
                queue_tasks: 0,
                ..ok.clone()
            },
            "queue_tasks",
        ),
        (
            ControllerConfig {
                max_quiet_us: 1,
                ..ok.clone()
            },
            "max_quiet_us",
        ),
        (
            ControllerConfig {
                max_probe_gain: 1.2,
                ..ok.clone()
            },
            "max_probe_gain",
        ),
        (
            ControllerConfig {
                max_probe_gain: f64::NAN,
                ..ok.clone()
            },
            "max_probe_gain",
        ),
    ] {
        let e = cfg.validate().unwrap_err();
        assert!(e.starts_with(&format!("{field}: expected")), "{e}");
    }
}

#[test]
fn a_congested_report_with_no_rate_halves_the_budget_and_an_unknown_link_changes_nothing() {
    let mut c = one_watcher();
    let planned = c.levels()[&1];
    // A stalled hop: a queue, and nothing carried in the window (no rate,
    // or a rate of 0).
    let stall = congested(None);
    assert_eq!(c.report(1, stall, 1_000_000).len(), 1);
    assert_eq!(c.budget(1), Some(1.25e6), "half the capacity");
    let zero = LinkReport {
        goodput_bytes_per_s: Some(0.0),
        ..stall
    };
    let _ = c.report(1, zero, 1_250_000);
    assert_eq!(c.budget(1), Some(0.625e6));
    let mut t = 1_250_000;
    while c.level(1) != Some(CompressionLevel::new(100).unwrap()) {
        t += 250_000;
        assert!(t < 10_000_000, "still at {:?}", c.level(1));
        let _ = c.report(1, stall, t);
    }
    assert!(c.level(1).unwrap() > planned);
    // A link the plan does not have is not congestion either.
    let before = c.budget(1);
    let real = LinkReport {
        goodput_bytes_per_s: Some(10_000.0),
        ..stall
    };
    assert!(c.report(77, real, t + 1).is_empty());
    assert_eq!((c.budget(77), c.budget(1)), (None, before));
    // Probing from the stall climbs back to the plan's level, and the
    // probe loop ends every time (no step runs forever).
    for t in (12..120).map(|s| s * 1_000_000) {
        let _ = c.tick(t);
    }
    assert_eq!(c.level(1), Some(planned));
}

#[test]
fn the_formations_own_levels_are_the_start_and_the_ceiling() {
    let q = test_q();
    let m = Mission::random(3, 20, 3, &["maritime".to_string()]);
    let mut f = plan(PlannerKind::Greedy, &m, &q).unwrap();
    // An operator (or another planner) gave a watcher a lower quality.
    let w = f
        .uavs
        .iter_mut()
        .find(|u| u.role == Role::Watch)
        .expect("a watcher");
    w.level = Some(CompressionLevel::new(90).unwrap());
    let id = w.id;
    let mut c =
        LevelController::from_plan(ControllerConfig::for_deadline(DELTA), &f, &m, &q).unwrap();
    assert_eq!(c.level(id), Some(CompressionLevel::new(90).unwrap()));
    // A stall degrades it to the coarsest level; then quiet links for
    // minutes: the probes climb back to the formation's level, never
    // above it.
    let stall = congested(None);
    for i in 0..20 {
        let _ = c.report(id, stall, i * 250_000);
    }
    assert_eq!(c.level(id), Some(CompressionLevel::new(100).unwrap()));
    for t in (6..300).map(|s| s * 1_000_000) {
        for ch in c.tick(t) {
            assert!(
                ch.uav != id || ch.level >= CompressionLevel::new(90).unwrap(),
                "{ch:?}"
            );
        }
    }
    assert_eq!(c.level(id), Some(CompressionLevel::new(90).unwrap()));
}

#[test]
fn a_printed_greedy_plan_on_a_shared_trunk_comes_back_exactly_after_a_cut() {
    // σ at (100, 0), the fleet starting there, two `maritime` targets 40 m
    // out and 10 m apart, α = 0 (only UAVs count), 1 fps, 250 kB/s links:
    // printed Greedy grows one tree, so both watchers share the link into
    // σ, and its printed Alg. 2 gives the first target the whole
    // bottleneck, the second what is left.
    let q = test_q();
    let mut m = Mission::random(1, 10, 2, &["maritime".to_string()]);
    m.edge = a2uav_common::planning::geometry::Point::new(100.0, 0.0);
    m.alpha = 0.0;
    m.fps = 1.0;
    m.link = a2uav_common::planning::mission::LinkModel::Constant {
        bytes_per_s: 250_000.0,
    };
    for (t, y) in m.targets.iter_mut().zip([0.0, 10.0]) {
        (t.x, t.y, t.scenario) = (140.0, y, "maritime".into());
    }
    for u in &mut m.uavs {
        (u.x, u.y) = (100.0, 0.0);
    }
    let f = plan(PlannerKind::Greedy, &m, &q).unwrap();
    let planned = watcher_levels(&f);
    assert_eq!(planned.len(), 2, "{f:?}");
    let trunk = f
        .uavs
        .iter()
        .find(|u| u.next_hop == Some(NextHop::Edge))
        .expect("a UAV linked to σ")
        .id;
    let cfg = ControllerConfig::for_deadline(DELTA);
    let mut c = LevelController::from_plan(cfg.clone(), &f, &m, &q).unwrap();
    assert!(c.watchers.iter().all(|w| w.path.contains(&trunk)));
    assert_eq!(c.levels(), &planned);
    // The premise: the water-filling split of the same capacities is not
    // the plan, so a controller that restored by re-splitting would not
    // give the plan back.
    let capacity: BTreeMap<LinkId, f64> = c.links.iter().map(|(&l, k)| (l, k.capacity)).collect();
    let water = LevelController::new(cfg, m.fps, c.watchers.clone(), &capacity);
    assert!(
        water.levels().iter().any(|(u, l)| *l > planned[u]),
        "water-filling {:?} is nowhere coarser than the plan {planned:?}",
        water.levels()
    );
    // The trunk carries a third of its rate for a while: both degrade.
    for i in 0..5 {
        let _ = c.report(trunk, congested(Some(80_000.0)), i * 1_000_000);
    }
    for (&u, &l) in &planned {
        assert!(c.level(u).unwrap() > l, "UAV {u} still at {l:?}");
    }
    // Then quiet minutes: the probes climb until every budget is the
    // capacity again, and the plan's own levels are back.
    for t in (6..300).map(|s| s * 1_000_000) {
        for ch in c.tick(t) {
            assert!(ch.level >= planned[&ch.uav], "above the plan: {ch:?}");
        }
    }
    assert_eq!(c.budget(trunk), None);
    assert_eq!(c.levels(), &planned);
}

#[test]
fn a_cut_in_one_branch_does_not_re_split_another() {
    // Watchers 1 and 2 share trunk 10 (250 kB/s); watcher 3 has its own
    // link. The plan is printed Alg. 2's: watcher 1 (first of two equal
    // loads) keeps level 1, watcher 2 the finest level that fits the rest,
    // an uneven split that water-filling over the same links would not make.
    let p = profile("maritime");
    let fps = 1.0;
    let w = |uav, path: Vec<LinkId>| Watcher {
        uav,
        path,
        profile: p.clone(),
    };
    let caps = BTreeMap::from([(1, 1e9), (2, 1e9), (10, 250_000.0), (3, 250_000.0)]);
    let cfg = ControllerConfig::for_deadline(DELTA);
    let mut c = LevelController::new(
        cfg,
        fps,
        vec![w(1, vec![1, 10]), w(2, vec![2, 10]), w(3, vec![3])],
        &caps,
    );
    let first = p[0].level;
    let rest = 250_000.0 - p[0].mean_bytes * fps;
    let second = p
        .iter()
        .find(|e| e.mean_bytes * fps <= rest)
        .expect("a level fits the rest")
        .level;
    let planned = BTreeMap::from([(1, first), (2, second), (3, first)]);
    // As `from_plan` does: the formation's levels are the start and ceiling.
    c.levels = planned.clone();
    c.planned = planned.clone();
    assert!(
        c.split_now()[&1] > first,
        "premise: water-filling is coarser"
    );
    // Watcher 3's link carries a fifth of its rate, report after report,
    // for two minutes of probes: only watcher 3 ever changes.
    let mut t = 0;
    for s in 0..120u64 {
        t = s * 1_000_000;
        let mut changed = c.tick(t);
        if s % 2 == 0 {
            changed.extend(c.report(3, congested(Some(50_000.0)), t));
        }
        for ch in changed {
            assert_eq!(ch.uav, 3, "{ch:?} at {t} µs");
        }
    }
    assert!(c.level(3).unwrap() > first);
    assert_eq!((c.level(1), c.level(2)), (Some(first), Some(second)));
    // A cut on the trunk re-splits its two watchers (and not watcher 3).
    for ch in c.report(10, congested(Some(100_000.0)), t + 100_000) {
        assert_ne!(ch.uav, 3, "{ch:?}");
    }
    assert!(c.level(1).unwrap() > first, "{:?}", c.levels());
    // A congested report at the trunk's full capacity changes nothing.
    let mut fresh = LevelController::new(
        ControllerConfig::for_deadline(DELTA),
        fps,
        vec![w(1, vec![1, 10])],
        &caps,
    );
    assert!(fresh.report(10, congested(Some(1e6)), 1_000_000).is_empty());
    assert_eq!(fresh.budget(10), None);
}
