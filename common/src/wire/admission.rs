//! Who may send what: which hop may relay frames of which origin UAV, and
//! why a peer, a connection or a frame was refused. Shared by the QUIC
//! receiver and the TLS-over-TCP listeners of the edge and the relays.

use std::collections::BTreeMap;
use std::fmt;
use std::sync::{Arc, PoisonError, RwLock};

use serde::{Deserialize, Serialize};

use crate::planning::vocabulary::NextHop;

/// Why a peer, a connection or a frame was refused (QUIC, or TLS on TCP).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    /// The TLS handshake failed (expired certificate, another CA, no certificate).
    Handshake,
    /// The certificate is valid but names no UAV (e.g. the edge's own).
    NotFleetUav,
    /// The frame's header declares a payload or scenario name over the
    /// limits; stream stopped. (Only for the payload is the sender certain
    /// to see the stop: see [`STOP_REFUSED`].)
    TooLong,
    /// The stream ended mid-frame or held a malformed frame.
    Malformed,
    /// Bytes after a whole frame.
    TrailingBytes,
    /// The frame's origin does not route through the peer; connection closed.
    WrongOrigin,
    /// The peer's certificate is on the fleet CA's revocation list.
    Revoked,
    /// The peer did not finish its TLS handshake in time (TCP).
    SlowHandshake,
}

impl Refusal {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Handshake => "handshake",
            Self::NotFleetUav => "not_fleet_uav",
            Self::TooLong => "too_long",
            Self::Malformed => "malformed",
            Self::TrailingBytes => "trailing_bytes",
            Self::WrongOrigin => "wrong_origin",
            Self::Revoked => "revoked",
            Self::SlowHandshake => "slow_handshake",
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which hop may send frames of which origin UAV.
///
/// A frame from the peer whose certificate says UAV X is accepted if its
/// origin is X, or if the routing tree this node knows sends the origin's
/// tasks through X. The edge knows the whole tree (the fleet file, then
/// each plan it pushes); an agent taking plans over MAVLink does not know
/// the other UAVs' next hops, so it accepts relayed frames of any fleet
/// member from an authenticated UAV and leaves the full check to the edge.
#[derive(Clone, Debug, Default)]
pub struct Routes(Arc<RwLock<RouteKnowledge>>);

#[derive(Clone, Debug, Default)]
enum RouteKnowledge {
    /// Every UAV's next hop.
    Tree(BTreeMap<u32, NextHop>),
    /// While a new plan is being pushed: the old tree and the new one
    /// (a UAV follows the old route until it has applied its new mission).
    Trees(Vec<BTreeMap<u32, NextHop>>),
    /// Only who belongs to the fleet.
    #[default]
    Members,
    MembersOf(std::collections::BTreeSet<u32>),
}

impl Routes {
    /// The fleet file's static tree.
    pub fn tree(hops: impl IntoIterator<Item = (u32, NextHop)>) -> Self {
        Self(Arc::new(RwLock::new(RouteKnowledge::Tree(
            hops.into_iter().collect(),
        ))))
    }

    /// Only membership is known.
    pub fn members(ids: impl IntoIterator<Item = u32>) -> Self {
        Self(Arc::new(RwLock::new(RouteKnowledge::MembersOf(
            ids.into_iter().collect(),
        ))))
    }

    /// A new plan's tree replaces what was known.
    pub fn replace(&self, hops: impl IntoIterator<Item = (u32, NextHop)>) {
        *self.0.write().unwrap_or_else(PoisonError::into_inner) =
            RouteKnowledge::Tree(hops.into_iter().collect());
    }

    /// A new plan's tree is allowed next to what is known, until
    /// [`Routes::replace`] settles on one.
    pub fn also(&self, hops: impl IntoIterator<Item = (u32, NextHop)>) {
        let new: BTreeMap<u32, NextHop> = hops.into_iter().collect();
        let mut k = self.0.write().unwrap_or_else(PoisonError::into_inner);
        *k = match std::mem::take(&mut *k) {
            RouteKnowledge::Tree(old) => RouteKnowledge::Trees(vec![old, new]),
            RouteKnowledge::Trees(mut v) => {
                v.push(new);
                RouteKnowledge::Trees(v)
            }
            _ => RouteKnowledge::Tree(new),
        };
    }

    pub fn allows(&self, peer: u32, origin: u32) -> bool {
        fn through(t: &BTreeMap<u32, NextHop>, peer: u32, origin: u32) -> bool {
            let mut at = origin;
            for _ in 0..=t.len() {
                match t.get(&at) {
                    Some(NextHop::Uav(p)) if *p == peer => return true,
                    Some(NextHop::Uav(p)) => at = *p,
                    _ => return false,
                }
            }
            false
        }
        if peer == origin {
            return true;
        }
        match &*self.0.read().unwrap_or_else(PoisonError::into_inner) {
            RouteKnowledge::Members => true,
            RouteKnowledge::MembersOf(m) => m.contains(&origin),
            RouteKnowledge::Tree(t) => through(t, peer, origin),
            RouteKnowledge::Trees(v) => v.iter().any(|t| through(t, peer, origin)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_allow_own_frames_and_frames_of_the_subtree() {
        // 5 -> 3 -> 1 -> edge, 4 -> 2 -> edge
        let r = Routes::tree([
            (1, NextHop::Edge),
            (2, NextHop::Edge),
            (3, NextHop::Uav(1)),
            (4, NextHop::Uav(2)),
            (5, NextHop::Uav(3)),
        ]);
        assert!(r.allows(4, 4));
        assert!(r.allows(1, 5) && r.allows(3, 5) && r.allows(2, 4));
        assert!(!r.allows(2, 5), "5 does not route through 2");
        assert!(!r.allows(5, 3), "a child cannot speak for its parent");
        assert!(!r.allows(1, 99), "unknown origin");
        // During a push both the old and the new tree are allowed …
        r.also([(5, NextHop::Uav(2)), (2, NextHop::Edge)]);
        assert!(r.allows(2, 5) && r.allows(1, 5));
        assert!(!r.allows(4, 5), "in neither tree");
        // … then the new one alone.
        r.replace([(5, NextHop::Uav(2)), (2, NextHop::Edge)]);
        assert!(r.allows(2, 5) && !r.allows(1, 5));
        let m = Routes::members([1, 2, 3]);
        assert!(m.allows(1, 3) && !m.allows(1, 9));
    }
}
