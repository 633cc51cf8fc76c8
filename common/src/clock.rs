//! Wall-clock time in µs since the Unix epoch: task creation stamps must be
//! comparable across machines (the edge checks them against its own clock).

use std::time::{SystemTime, UNIX_EPOCH};

pub fn now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}
