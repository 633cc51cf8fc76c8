use super::*;
use crate::planner::tests::test_q;

/// σ ← relay ← relay ← watcher, the other UAVs idle at σ.
fn chain_mission(uavs: usize) -> Mission {
    crate::planner::repair::tests::mission(uavs)
}

fn plan(m: &Mission) -> Formation {
    plan_with(PlannerKind::Greedy, m, &test_q(), &MilpOptions::default()).unwrap()
}

fn watcher(f: &Formation) -> u32 {
    f.active_uavs().find(|u| u.role == Role::Watch).unwrap().id
}

#[test]
fn the_relay_with_the_most_watchers_behind_it_fails() {
    let m = chain_mission(5);
    let f = plan(&m);
    let (relay, orphans) = failing_relay(&f).unwrap();
    let w = watcher(&f);
    assert_eq!(orphans, [w]);
    // Both relays carry the one watcher: the tie goes to the lower id.
    let relays: Vec<u32> = f
        .active_uavs()
        .filter(|u| u.role == Role::Relay)
        .map(|u| u.id)
        .collect();
    assert_eq!(relays.len(), 2, "{:?}", f.uavs);
    assert_eq!(relay, *relays.iter().min().unwrap());
    // A watcher next to σ needs no relay: nothing to fail.
    let mut near = chain_mission(3);
    near.targets[0].y = 8.0;
    assert_eq!(failing_relay(&plan(&near)), None);
}

#[test]
fn the_local_repair_flies_one_idle_uav_in_and_only_reroutes_the_orphan() {
    let m = chain_mission(5);
    let f = plan(&m);
    let (relay, orphans) = failing_relay(&f).unwrap();
    let q = test_q();
    let rec = recover(&f, &m, &q, relay, Response::Local, &MilpOptions::default())
        .unwrap()
        .unwrap();
    let hole = f.uavs.iter().find(|u| u.id == relay).unwrap();
    assert_eq!(rec.moving.len(), 1, "{rec:?}");
    let by = rec.moving[0];
    let from = f.uavs.iter().find(|u| u.id == by).unwrap();
    assert_eq!(from.role, Role::Idle);
    // The orphan's child link changes, it does not move: it keeps streaming.
    assert!(rec.changed.contains(&by));
    assert!(!rec.moving.contains(&orphans[0]));
    let flight = from.pos().dist(hole.pos()) / SPEED_M_S;
    assert!(
        (rec.applied_at_s - (FAIL_AT_S + DETECT_S + PUSH_S + flight)).abs() <= 1e-6,
        "{rec:?}"
    );
    assert!(rec.formation.uavs.iter().all(|u| u.id != relay));
    // No repair: nothing.
    assert!(
        recover(&f, &m, &q, relay, Response::None, &MilpOptions::default())
            .unwrap()
            .is_none()
    );
}

#[test]
fn without_an_idle_uav_the_local_repair_is_refused() {
    let m = chain_mission(3);
    let f = plan(&m);
    assert_eq!(f.active_uavs().count(), 3, "every UAV is in the chain");
    let (relay, _) = failing_relay(&f).unwrap();
    let e = recover(
        &f,
        &m,
        &test_q(),
        relay,
        Response::Local,
        &MilpOptions::default(),
    )
    .unwrap_err();
    assert!(e.contains("no idle UAV"), "{e}");
}

fn task(src: u32, seq: u64, t: f64) -> SimTask {
    SimTask {
        src,
        seq,
        bytes: 1000,
        created_s: t,
        correct: true,
        correct_best: true,
    }
}

#[test]
fn tasks_switch_formation_when_the_repair_is_in_place() {
    let m = chain_mission(5);
    let f = plan(&m);
    let rec = Recovery {
        formation: f.clone(),
        changed: vec![7, 8],
        moving: vec![7],
        applied_at_s: 12.0,
    };
    let times = [1.0, 8.0, 9.0, 11.9, 12.0, 14.0];
    let before: Vec<SimTask> = times
        .iter()
        .enumerate()
        .flat_map(|(k, &t)| [task(7, k as u64, t), task(8, k as u64, t)])
        .collect();
    let later: Vec<SimTask> = times
        .iter()
        .enumerate()
        .map(|(k, &t)| task(9, k as u64, t))
        .collect();
    let got = spliced_tasks(&before, Some((&rec, &later)));
    let of = |src: u32| -> Vec<f64> {
        got.iter()
            .filter(|t| t.src == src)
            .map(|t| t.created_s)
            .collect()
    };
    // 7 leaves when the push reaches it (8.3 s); 8 streams until the repair.
    assert_eq!(of(7), [1.0, 8.0]);
    assert_eq!(of(8), [1.0, 8.0, 9.0, 11.9]);
    assert_eq!(of(9), [12.0, 14.0]);
    assert!(
        got.iter()
            .filter(|t| t.src == 9)
            .all(|t| t.seq >= PHASE2_SEQ)
    );
    // No repair: the tasks as planned.
    assert_eq!(spliced_tasks(&before, None), before);
}

#[test]
fn the_scenario_fails_the_relay_and_flies_the_replacement_in() {
    let m = chain_mission(5);
    let f = plan(&m);
    let (relay, orphans) = failing_relay(&f).unwrap();
    let q = test_q();
    let rec = recover(&f, &m, &q, relay, Response::Local, &MilpOptions::default())
        .unwrap()
        .unwrap();
    let by = rec.moving[0];
    let tasks = [task(orphans[0], 0, 0.5)];
    let text = scenario(
        &f,
        Some(&rec),
        relay,
        &tasks,
        &NetParams::default(),
        m.r_com,
        1,
    );
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.contains(&format!("fail {FAIL_AT_S} {relay}").as_str()));
    let hole = f.uavs.iter().find(|u| u.id == relay).unwrap();
    let t = rec.applied_at_s;
    assert!(
        lines.contains(&format!("move {t} {by} {} {}", hole.x, hole.y).as_str()),
        "{text}"
    );
    let parent = match hole.next_hop {
        Some(NextHop::Uav(p)) => p,
        _ => 0,
    };
    assert!(
        lines.contains(&format!("reroute {t} {by} {parent}").as_str()),
        "{text}"
    );
    // The failed relay's child (a relay or the watcher) now sends to the replacement.
    let child = f
        .uavs
        .iter()
        .find(|u| u.next_hop == Some(NextHop::Uav(relay)))
        .unwrap()
        .id;
    assert!(
        lines.contains(&format!("reroute {t} {child} {by}").as_str()),
        "{text}"
    );
    // The replacement was idle: it is declared as a node, silent until then.
    assert!(
        lines.iter().any(|l| l.starts_with(&format!("node {by} "))),
        "{text}"
    );
    // Without a repair only the failure is added.
    let none = scenario(&f, None, relay, &tasks, &NetParams::default(), m.r_com, 1);
    assert!(
        !none.contains("reroute") && none.contains("fail "),
        "{none}"
    );
}

fn run(seed: u64, response: Response, after: f64, skipped: bool) -> FailureRun {
    let mut r = super::skipped(seed, response, "no idle UAV".into());
    if !skipped {
        r.skipped = None;
    }
    r.after_pct = after;
    r.recover_s = (after > 0.0).then_some(4.0);
    r
}

#[test]
fn summaries_and_paired_differences_use_the_seeds_every_response_scored() {
    let runs = vec![
        run(1, Response::None, 10.0, false),
        run(1, Response::Local, 50.0, false),
        run(1, Response::Full, 40.0, false),
        run(2, Response::None, 20.0, false),
        run(2, Response::Local, 60.0, false),
        run(2, Response::Full, 60.0, false),
        // Seed 3 had no local repair: left out of every summary.
        run(3, Response::None, 0.0, false),
        run(3, Response::Local, 0.0, true),
        run(3, Response::Full, 90.0, false),
    ];
    let (sums, seeds) = summarize(&runs);
    assert_eq!(seeds, [1, 2]);
    let full = sums.iter().find(|s| s.response == Response::Full).unwrap();
    assert_eq!(full.seeds, 2);
    assert!((full.after_pct.0 - 50.0).abs() < 1e-9, "{full:?}");
    let none = sums.iter().find(|s| s.response == Response::None).unwrap();
    assert_eq!(none.never_recovered, 0);
    let (d, h, n) = paired(&runs, &seeds, Response::Local, Response::None, |r| {
        r.after_pct
    });
    assert_eq!(n, 2);
    assert!((d - 40.0).abs() < 1e-9 && h.abs() < 1e-9, "{d} ± {h}");
    let (d, _, _) = paired(&runs, &seeds, Response::Local, Response::Full, |r| {
        r.after_pct
    });
    assert!((d - 5.0).abs() < 1e-9, "{d}");
}

#[test]
fn a_mission_too_short_for_the_after_window_is_refused() {
    let e = check_tasks(100, 24.0).unwrap_err();
    assert!(e.contains("--tasks 100") && e.contains("432"), "{e}");
    check_tasks(500, 24.0).unwrap();
}

#[test]
fn a_share_counts_on_time_correct_tasks_of_the_targets_in_the_window() {
    let mk = |src: u32, seq: u64, t: f64, correct: bool| SimTask {
        correct,
        ..task(src, seq, t)
    };
    let tasks = [
        mk(1, 0, 1.0, true),  // on time
        mk(1, 1, 2.0, true),  // late
        mk(1, 2, 3.0, false), // on time, wrong
        mk(1, 3, 6.0, true),  // on time, after the window
        mk(1, 4, 4.0, true),  // never arrived
        mk(2, 0, 1.0, true),  // another target, on time
    ];
    let mut sim = SimResult::default();
    for (src, seq, at) in [
        (1, 0, 1.05),
        (1, 1, 2.2),
        (1, 2, 3.01),
        (1, 3, 6.01),
        (2, 0, 1.02),
    ] {
        sim.delivered.insert((src, seq), at);
    }
    let target_of = |t: &SimTask| Some(t.src * 10);
    let s = |targets: &[u32], win, nominal| share(&tasks, &sim, &target_of, targets, win, nominal);
    assert_eq!(s(&[10], (0.0, 5.0), 4), 25.0);
    assert_eq!(s(&[10], (0.0, f64::MAX), 4), 50.0);
    assert_eq!(s(&[10, 20], (0.0, 5.0), 8), 25.0);
    assert_eq!(s(&[20], (5.0, f64::MAX), 4), 0.0);
    assert_eq!(s(&[10], (0.0, 5.0), 0), 0.0, "no frames: 0, not NaN");
}
