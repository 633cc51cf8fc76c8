//! Wall-clock time in µs since the Unix epoch: task creation stamps must be
//! comparable across machines (the edge checks them against its own clock,
//! after correcting for the offset it measured with TIMESYNC).
//!
//! [`set_skew_us`] shifts this process's clock, to reproduce on one machine
//! what two unsynchronised machines see (the agent's `--clock-skew-ms`).

use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

static SKEW_US: AtomicI64 = AtomicI64::new(0);

/// Shifts every later [`now_us`] of this process by `skew` µs.
pub fn set_skew_us(skew: i64) {
    SKEW_US.store(skew, Ordering::Relaxed);
}

/// The two clocks a sans-IO controller is handed at every step (the edge's
/// fleet controller, the agent's UAV controller): monotonic for timers,
/// and wall time in ns (this process's [`now_us`] clock) for `TIMESYNC`.
#[derive(Clone, Copy, Debug)]
pub struct Now {
    pub mono: std::time::Instant,
    pub wall_ns: i64,
}

impl Now {
    /// The clocks as they read now.
    pub fn read() -> Self {
        Self {
            mono: std::time::Instant::now(),
            wall_ns: now_us() as i64 * 1000,
        }
    }
}

pub fn now_us() -> u64 {
    let t = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64);
    (t + SKEW_US.load(Ordering::Relaxed)).max(0) as u64
}
