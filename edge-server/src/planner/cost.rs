//! Cost_α (paper, Section IV): how much a candidate formation costs.
//!
//! Cost_α = α · mean L(t) + (1 − α) · (|V_i − V_{i−1}| − 1) / (|U| − |V_Ψ ∪ V_{i−1}|)
//!
//! The first term is the mean accuracy loss the compression step had to
//! impose; the second, the share of the still-available fleet the new
//! target's relays consume (the watcher itself, the "− 1", is free: covering
//! the target needs it anyway).

/// `added`: nodes the candidate adds; `used`: nodes of the formation so far;
/// `fleet`: |U|. Infinite when the fleet is exhausted.
pub fn cost_alpha(alpha: f64, mean_loss: f64, added: usize, used: usize, fleet: usize) -> f64 {
    let remaining = fleet.saturating_sub(used);
    if remaining == 0 || added > remaining {
        return f64::INFINITY;
    }
    let fleet_share = added.saturating_sub(1) as f64 / remaining as f64;
    alpha * mean_loss + (1.0 - alpha) * fleet_share
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_loss_against_fleet_use() {
        assert_eq!(cost_alpha(1.0, 0.2, 5, 0, 10), 0.2);
        assert_eq!(cost_alpha(0.0, 0.2, 5, 0, 10), 0.4);
        assert!((cost_alpha(0.5, 0.2, 5, 2, 10) - (0.1 + 0.25)).abs() < 1e-12);
        // A watcher alone (no relays) costs only its loss.
        assert_eq!(cost_alpha(0.5, 0.0, 1, 3, 10), 0.0);
        assert!(cost_alpha(0.5, 0.0, 4, 8, 10).is_infinite());
    }
}
