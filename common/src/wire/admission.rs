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
/// A frame reaching this node (the edge, or relay UAV R: [`Routes::at`])
/// from the peer whose certificate says UAV X is accepted if X is the hop
/// right before this node on the origin's route in the tree this node
/// knows: X is the origin or relays for it, *and* X's next hop is this
/// node. So a UAV cannot hand its tasks, or its subtree's, to a node other
/// than its planned next hop. The edge knows the whole tree (the fleet
/// file, then each plan it pushes); an agent taking plans over MAVLink
/// does not know the other UAVs' next hops, so it accepts relayed frames
/// of any fleet member from an authenticated UAV and leaves the check to
/// the edge.
///
/// What no route check can tell: whether a relay forwarded a frame of a
/// UAV behind it or made it up. Frames are not signed by their origin.
#[derive(Clone, Debug)]
pub struct Routes {
    known: Arc<RwLock<RouteKnowledge>>,
    /// Where this node is in the tree.
    at: NextHop,
}

impl Default for Routes {
    /// Nothing known (any member may send anything), at the edge.
    fn default() -> Self {
        Self {
            known: Arc::default(),
            at: NextHop::Edge,
        }
    }
}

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
    /// The fleet file's static tree, at the edge.
    pub fn tree(hops: impl IntoIterator<Item = (u32, NextHop)>) -> Self {
        Self {
            known: Arc::new(RwLock::new(RouteKnowledge::Tree(
                hops.into_iter().collect(),
            ))),
            at: NextHop::Edge,
        }
    }

    /// Only membership is known, at the edge.
    pub fn members(ids: impl IntoIterator<Item = u32>) -> Self {
        Self {
            known: Arc::new(RwLock::new(RouteKnowledge::MembersOf(
                ids.into_iter().collect(),
            ))),
            at: NextHop::Edge,
        }
    }

    /// The same knowledge, checked at `at` (a relay: `NextHop::Uav(me)`).
    #[must_use]
    pub fn at(mut self, at: NextHop) -> Self {
        self.at = at;
        self
    }

    /// Back to membership only: the tree being flown is not known (an edge
    /// that has just started among UAVs that may fly an earlier plan).
    pub fn members_only(&self, ids: impl IntoIterator<Item = u32>) {
        *self.known.write().unwrap_or_else(PoisonError::into_inner) =
            RouteKnowledge::MembersOf(ids.into_iter().collect());
    }

    /// A new plan's tree replaces what was known.
    pub fn replace(&self, hops: impl IntoIterator<Item = (u32, NextHop)>) {
        *self.known.write().unwrap_or_else(PoisonError::into_inner) =
            RouteKnowledge::Tree(hops.into_iter().collect());
    }

    /// A new plan's tree is allowed next to what is known, until
    /// [`Routes::replace`] settles on one.
    pub fn also(&self, hops: impl IntoIterator<Item = (u32, NextHop)>) {
        let new: BTreeMap<u32, NextHop> = hops.into_iter().collect();
        let mut k = self.known.write().unwrap_or_else(PoisonError::into_inner);
        *k = match std::mem::take(&mut *k) {
            RouteKnowledge::Tree(old) => RouteKnowledge::Trees(vec![old, new]),
            RouteKnowledge::Trees(mut v) => {
                v.push(new);
                RouteKnowledge::Trees(v)
            }
            _ => RouteKnowledge::Tree(new),
        };
    }

    /// Whether `peer` may hand this node a task of `origin`.
    pub fn allows(&self, peer: u32, origin: u32) -> bool {
        /// `peer` is on `origin`'s route and its next hop is `here`, over the
        /// union of the trees' links: while a plan is rolled out each UAV
        /// follows the old tree or the new one, so a frame's real path may
        /// mix them (a watcher's frame still queued at its old relay leaves
        /// by that relay's new link). With one tree this is its route.
        fn last_hop_any(
            v: &[BTreeMap<u32, NextHop>],
            here: NextHop,
            peer: u32,
            origin: u32,
        ) -> bool {
            if !v.iter().any(|t| t.get(&peer) == Some(&here)) {
                return false;
            }
            let mut seen = std::collections::BTreeSet::from([origin]);
            let mut todo = vec![origin];
            while let Some(cur) = todo.pop() {
                if cur == peer {
                    return true;
                }
                for t in v {
                    if let Some(NextHop::Uav(p)) = t.get(&cur) {
                        if seen.insert(*p) {
                            todo.push(*p);
                        }
                    }
                }
            }
            false
        }
        match &*self.known.read().unwrap_or_else(PoisonError::into_inner) {
            RouteKnowledge::Members => true,
            RouteKnowledge::MembersOf(m) => m.contains(&peer) && m.contains(&origin),
            RouteKnowledge::Tree(t) => last_hop_any(std::slice::from_ref(t), self.at, peer, origin),
            RouteKnowledge::Trees(v) => last_hop_any(v, self.at, peer, origin),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_allow_the_last_hop_of_each_route_and_nothing_else() {
        // 5 -> 3 -> 1 -> edge, 4 -> 2 -> edge
        let tree = [
            (1, NextHop::Edge),
            (2, NextHop::Edge),
            (3, NextHop::Uav(1)),
            (4, NextHop::Uav(2)),
            (5, NextHop::Uav(3)),
        ];
        let r = Routes::tree(tree);
        // At the edge: only 1 and 2 hand over tasks, each its subtree's.
        assert!(r.allows(1, 1) && r.allows(1, 3) && r.allows(1, 5));
        assert!(r.allows(2, 2) && r.allows(2, 4));
        assert!(!r.allows(2, 5), "5 does not route through 2");
        assert!(
            !r.allows(3, 5),
            "3 is on 5's route, but its next hop is 1, not the edge"
        );
        assert!(!r.allows(5, 5), "5 skipping its relays");
        assert!(!r.allows(1, 99), "unknown origin");
        // At relay 3: only 5. At relay 1: 3 with its subtree.
        let at3 = Routes::tree(tree).at(NextHop::Uav(3));
        assert!(at3.allows(5, 5) && !at3.allows(4, 4) && !at3.allows(1, 5));
        let at1 = Routes::tree(tree).at(NextHop::Uav(1));
        assert!(at1.allows(3, 3) && at1.allows(3, 5));
        assert!(!at1.allows(5, 5), "5 skipping relay 3");
        assert!(!at1.allows(1, 1), "a relay handing its tasks to itself");
        // During a push both the old and the new tree are allowed …
        r.also([(5, NextHop::Uav(2)), (2, NextHop::Edge)]);
        assert!(r.allows(2, 5) && r.allows(1, 5));
        assert!(!r.allows(4, 5), "in neither tree");
        // … then the new one alone.
        r.replace([(5, NextHop::Uav(2)), (2, NextHop::Edge)]);
        assert!(r.allows(2, 5) && !r.allows(1, 5));
        // A re-plan whose paths mix while it rolls out: old W(7) → A(8) →
        // C(9) → edge; new W → B(6) → edge and A → edge. W's frame still
        // queued at A leaves by A's new link: A → edge is in the new tree,
        // W → A in the old one.
        let mix = Routes::tree([
            (7, NextHop::Uav(8)),
            (8, NextHop::Uav(9)),
            (9, NextHop::Edge),
        ]);
        assert!(!mix.allows(8, 7), "before the plan A hands W's tasks to C");
        mix.also([
            (7, NextHop::Uav(6)),
            (6, NextHop::Edge),
            (8, NextHop::Edge),
            (9, NextHop::Edge),
        ]);
        assert!(mix.allows(8, 7) && mix.allows(6, 7) && mix.allows(9, 7));
        assert!(
            !mix.allows(7, 7),
            "W never hands its tasks to the edge itself"
        );
        mix.replace([
            (7, NextHop::Uav(6)),
            (6, NextHop::Edge),
            (8, NextHop::Edge),
            (9, NextHop::Edge),
        ]);
        assert!(!mix.allows(8, 7) && mix.allows(6, 7), "the new tree alone");
        // An edge that does not know which tree is flown knows members.
        mix.members_only([6, 7, 8, 9]);
        assert!(mix.allows(9, 7) && !mix.allows(9, 99));
        let m = Routes::members([1, 2, 3]);
        assert!(m.allows(1, 3) && m.allows(2, 2));
        assert!(!m.allows(1, 9) && !m.allows(9, 9), "9 is not a member");
    }
}
