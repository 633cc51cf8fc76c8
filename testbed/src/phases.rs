//! A run cut into the schedule's phases: what the edge accomplished while
//! each setting of the links held.
//!
//! The edge's report counts a whole mission; a bandwidth cut needs the
//! figures *during* the cut. The testbed runs the edge with `--record`,
//! reads back every task outcome and assigns each task to the phase in
//! which it was created (the schedule's step times, counted from the start
//! of streaming). All namespaces share one kernel clock, so the agents'
//! creation times and the testbed's start time are on one time base.
//!
//! Per phase: tasks delivered, on time, accomplished (on time and
//! correct), accomplished per second, the 95th percentile of creation →
//! arrival latency, and the standard deviation of the per-second accuracy
//! (correct / labelled among the tasks created in that second, seconds
//! with at least one labelled task), the AWStream figure for how steady
//! the application's quality is, and the level changes the edge's
//! closed loop sent in the phase (with their rate per minute).

use serde::Serialize;

/// One task as the edge recorded it (times in µs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Task {
    pub created_us: u64,
    pub arrival_us: u64,
    pub correct: Option<bool>,
}

/// The figures of one phase.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Phase {
    /// Seconds after streaming began.
    pub from_s: f64,
    pub to_s: f64,
    pub delivered: u64,
    pub on_time: u64,
    pub accomplished: u64,
    pub accomplished_per_s: f64,
    pub p95_arrival_ms: Option<f64>,
    /// Standard deviation of the per-second accuracy, in percentage points.
    pub accuracy_sd_points: Option<f64>,
    /// Level changes sent (closed loop) during the phase, and per minute.
    pub level_changes: u64,
    pub level_changes_per_min: f64,
}

/// Cuts `tasks` and the level changes at `changes_s` (seconds after
/// `t0_us`) at `bounds` (seconds after `t0_us`, ascending; the last phase
/// ends at `end_s`). Tasks created before `t0_us` count in the first phase.
pub fn phases(
    tasks: &[Task],
    changes_s: &[f64],
    t0_us: u64,
    bounds: &[f64],
    end_s: f64,
    deadline_us: u64,
) -> Vec<Phase> {
    let mut edges = vec![0.0];
    edges.extend(bounds.iter().copied().filter(|&b| b > 0.0 && b < end_s));
    edges.dedup();
    let mut out = Vec::new();
    for (i, &from) in edges.iter().enumerate() {
        let to = edges.get(i + 1).copied().unwrap_or(end_s);
        let inside: Vec<&Task> = tasks
            .iter()
            .filter(|t| {
                let s = t.created_us.saturating_sub(t0_us) as f64 / 1e6;
                (s >= from || i == 0) && (s < to || i + 1 == edges.len())
            })
            .collect();
        let late = |t: &Task| t.arrival_us.saturating_sub(t.created_us) > deadline_us;
        let on_time = inside.iter().filter(|t| !late(t)).count() as u64;
        let accomplished = inside
            .iter()
            .filter(|t| !late(t) && t.correct == Some(true))
            .count() as u64;
        let mut lat: Vec<u64> = inside
            .iter()
            .map(|t| t.arrival_us.saturating_sub(t.created_us))
            .collect();
        lat.sort_unstable();
        let p95 = (!lat.is_empty()).then(|| {
            let k = ((lat.len() as f64 * 0.95).ceil() as usize).clamp(1, lat.len()) - 1;
            lat[k] as f64 / 1e3
        });
        // Per-second accuracy.
        let mut secs: std::collections::BTreeMap<u64, (u64, u64)> = Default::default();
        for t in &inside {
            if let Some(c) = t.correct {
                let e = secs
                    .entry(t.created_us.saturating_sub(t0_us) / 1_000_000)
                    .or_default();
                e.0 += u64::from(c);
                e.1 += 1;
            }
        }
        let acc: Vec<f64> = secs
            .values()
            .map(|&(c, n)| 100.0 * c as f64 / n as f64)
            .collect();
        let sd = (acc.len() >= 2).then(|| {
            let m = acc.iter().sum::<f64>() / acc.len() as f64;
            (acc.iter().map(|a| (a - m).powi(2)).sum::<f64>() / (acc.len() - 1) as f64).sqrt()
        });
        let last = i + 1 == edges.len();
        let level_changes = changes_s
            .iter()
            .filter(|&&c| (c >= from || i == 0) && (c < to || last))
            .count() as u64;
        out.push(Phase {
            level_changes,
            level_changes_per_min: if to > from {
                level_changes as f64 * 60.0 / (to - from)
            } else {
                0.0
            },
            from_s: from,
            to_s: to,
            delivered: inside.len() as u64,
            on_time,
            accomplished,
            accomplished_per_s: if to > from {
                accomplished as f64 / (to - from)
            } else {
                0.0
            },
            p95_arrival_ms: p95,
            accuracy_sd_points: sd,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(s: f64, latency_ms: u64, correct: bool) -> Task {
        let c = 1_000_000 + (s * 1e6) as u64;
        Task {
            created_us: c,
            arrival_us: c + latency_ms * 1000,
            correct: Some(correct),
        }
    }

    #[test]
    fn tasks_fall_into_the_phase_they_were_created_in() {
        let tasks = [
            task(0.5, 10, true),
            task(1.5, 600, true), // late: not accomplished
            task(2.5, 20, false), // on time, wrong
            task(2.6, 30, true),
            task(4.0, 40, true),
        ];
        let p = phases(
            &tasks,
            &[0.2, 1.1, 1.2, 4.5],
            1_000_000,
            &[1.0, 3.0],
            5.0,
            500_000,
        );
        assert_eq!(p.len(), 3);
        assert_eq!((p[0].from_s, p[0].to_s), (0.0, 1.0));
        assert_eq!((p[0].delivered, p[0].on_time, p[0].accomplished), (1, 1, 1));
        assert_eq!((p[1].delivered, p[1].on_time, p[1].accomplished), (3, 2, 1));
        assert_eq!(p[1].accomplished_per_s, 0.5);
        assert_eq!(p[1].p95_arrival_ms, Some(600.0));
        // Second 1: 1/1 correct, second 2: 1/2 → 100 and 50 points.
        let sd = p[1].accuracy_sd_points.unwrap();
        assert!((sd - 35.355).abs() < 0.01, "{sd}");
        assert_eq!((p[2].delivered, p[2].accomplished), (1, 1));
        assert_eq!(p[2].accuracy_sd_points, None);
        let changes: Vec<u64> = p.iter().map(|p| p.level_changes).collect();
        assert_eq!(changes, [1, 2, 1]);
        assert_eq!(p[1].level_changes_per_min, 60.0);
    }

    #[test]
    fn an_empty_phase_has_no_latency() {
        let p = phases(&[task(0.1, 5, true)], &[], 1_000_000, &[2.0], 4.0, 500_000);
        assert_eq!(p[1].delivered, 0);
        assert_eq!(p[1].p95_arrival_ms, None);
        assert_eq!(p[1].accomplished_per_s, 0.0);
    }
}
