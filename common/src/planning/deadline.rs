//! When a task counts as accomplished (paper, Definition 2).
//!
//! A task is accomplished when it reaches the edge within Δ of its creation
//! *and* the DNN at the edge classifies it correctly. The paper measures the
//! deadline at arrival; a deployment may prefer to count the time after
//! inference too, so both instants are kept and the configuration picks one.

use serde::{Deserialize, Serialize};

/// Which instant is compared with the deadline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeadlineMode {
    /// `arrival − creation ≤ Δ` (the paper's definition).
    #[default]
    Arrival,
    /// `end of inference − creation ≤ Δ`.
    Completion,
}

/// Whether a task created at `created_us` is on time at `at_us` under `deadline_us`.
///
/// A clock that puts `at_us` before `created_us` (skew between machines) is
/// treated as zero latency rather than wrapping around.
pub fn on_time(created_us: u64, at_us: u64, deadline_us: u64) -> bool {
    at_us.saturating_sub(created_us) <= deadline_us
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundary_is_inclusive() {
        assert!(on_time(1_000, 101_000, 100_000));
        assert!(!on_time(1_000, 101_001, 100_000));
        assert!(on_time(5_000, 4_000, 0));
    }
}
