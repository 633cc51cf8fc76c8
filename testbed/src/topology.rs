//! The emulated radio network as commands: one network namespace per UAV
//! and one for the edge, one veth pair per link of the fleet's tree, each
//! link shaped with `tc tbf` on the sender's side and given packet loss by
//! an nftables `numgen random` rule on the receiver's prerouting hook.
//!
//! Sans-IO: this module only says which `ip`, `tc` and `nft` commands
//! build, change and remove the network; [`crate::run`] executes them.
//!
//! Addresses. Every node has a node address on its loopback (UAV `n`:
//! `10.78.n/256.n%256`, the edge `10.79.0.1`) where its daemons listen, so
//! one `data_addr` serves all of its children. The link from child `c` to
//! its parent is the `c`-th /30 of `10.77.0.0/16` (the child holds its
//! first host address, the parent the second), and the child routes the
//! parent's node address over it. Daemons relay at the application
//! level, so nothing is forwarded by the kernel.
//!
//! The MAVLink control plane (a fleet planned by `serve --mission`) runs on
//! a separate, unshaped and lossless link per UAV to the edge (the
//! `c`-th /30 of `10.76.0.0/16`, device `mav0` in the UAV's namespace,
//! `m<c>` in the edge's), where the edge listens on `10.79.1.1`: the
//! telemetry radio of a real fleet (a SiK or similar 433/915 MHz modem)
//! is a radio of its own, so link reports and level changes do not wait
//! behind the congestion they react to.
//!
//! Why loss on the receiver's prerouting hook: a drop on the sender's
//! output hook returns `EPERM` to the sending socket, which TCP and QUIC
//! see as a local error rather than as a frame lost on the air. Only the
//! data direction is lossy; acknowledgements come back over the same veth
//! unshaped and unlossy (a radio's reverse direction is not modelled).

use std::collections::BTreeMap;
use std::net::Ipv4Addr;

use crate::schedule::Setting;

/// Where a link ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Node {
    Edge,
    Uav(u32),
}

/// The names of one run's namespaces (a tag keeps concurrent runs apart).
#[derive(Clone, Debug)]
pub struct Topology {
    tag: String,
    /// child → parent: the fleet's tree.
    pub links: BTreeMap<u32, Node>,
    /// UAVs outside the tree (idle in the plan): a namespace, no data link.
    pub idle: Vec<u32>,
    /// A MAVLink control link from every UAV to the edge.
    pub control: bool,
    /// TCP congestion control of every data link (set per route with
    /// `congctl`: namespaces inherit the host's default, which may be
    /// BBR, and may not change it; see [`DEFAULT_TCP_CC`]).
    pub tcp_cc: String,
}

/// Linux's default congestion control, what a Raspberry Pi or a Jetson
/// runs. Measured here: with the host's BBR (v1) a sender paces at the
/// veth's rate into the tbf bucket, which drops what exceeds its 100 ms
/// queue; BBR does not back off on loss, so about 45 % of the bytes sent
/// over a 0.6 MB/s link were retransmissions and the trunk once stalled
/// for a minute.
pub const DEFAULT_TCP_CC: &str = "cubic";

/// The name of the child's end of its uplink, in the child's namespace.
pub const UPLINK_DEV: &str = "up0";

impl Topology {
    /// The tree `links` (UAV → next hop) under the run tag `tag` (a few
    /// letters or digits).
    pub fn new(tag: &str, links: BTreeMap<u32, Node>) -> Self {
        Self {
            tag: tag.to_owned(),
            links,
            idle: Vec::new(),
            control: false,
            tcp_cc: DEFAULT_TCP_CC.to_owned(),
        }
    }

    /// With TCP congestion control `cc` (a name in
    /// `net.ipv4.tcp_available_congestion_control`).
    pub fn with_tcp_cc(mut self, cc: &str) -> Self {
        cc.clone_into(&mut self.tcp_cc);
        self
    }

    /// With UAVs `idle` outside the tree and a control link per UAV.
    pub fn with_control(mut self, idle: Vec<u32>) -> Self {
        self.idle = idle;
        self.control = true;
        self
    }

    /// Where the edge's MAVLink endpoint listens (on the control links).
    pub fn control_addr() -> Ipv4Addr {
        Ipv4Addr::new(10, 79, 1, 1)
    }

    /// The two ends of UAV `c`'s control link: (UAV's, edge's).
    pub fn control_addrs(c: u32) -> (Ipv4Addr, Ipv4Addr) {
        let base = (c % 16_384) * 4;
        let a = |k: u32| Ipv4Addr::new(10, 76, ((base + k) / 256) as u8, ((base + k) % 256) as u8);
        (a(1), a(2))
    }

    /// Every node: the edge first, then the UAVs in id order.
    pub fn nodes(&self) -> Vec<Node> {
        let mut v = vec![Node::Edge];
        let mut ids: Vec<u32> = self.links.keys().copied().collect();
        for p in self.links.values() {
            if let Node::Uav(id) = p {
                ids.push(*id);
            }
        }
        ids.extend(&self.idle);
        ids.sort_unstable();
        ids.dedup();
        v.extend(ids.into_iter().map(Node::Uav));
        v
    }

    pub fn netns(&self, n: Node) -> String {
        match n {
            Node::Edge => format!("a2tb{}-edge", self.tag),
            Node::Uav(id) => format!("a2tb{}-u{id}", self.tag),
        }
    }

    /// Where `n`'s daemons listen.
    pub fn node_addr(n: Node) -> Ipv4Addr {
        match n {
            Node::Edge => Ipv4Addr::new(10, 79, 0, 1),
            Node::Uav(id) => Ipv4Addr::new(10, 78, (id / 256) as u8, (id % 256) as u8),
        }
    }

    /// The two ends of child `c`'s uplink: (child's, parent's).
    pub fn link_addrs(c: u32) -> (Ipv4Addr, Ipv4Addr) {
        // 16 384 /30s fit in 10.77.0.0/16; UAV ids are MAVLink system ids (≤ 255).
        let base = (c % 16_384) * 4;
        let a = |k: u32| Ipv4Addr::new(10, 77, ((base + k) / 256) as u8, ((base + k) % 256) as u8);
        (a(1), a(2))
    }

    /// The parent's end of child `c`'s uplink, in the parent's namespace.
    pub fn child_dev(c: u32) -> String {
        format!("c{c}")
    }

    /// Commands that build the network (run in order).
    pub fn setup(&self) -> Vec<Vec<String>> {
        let mut out = Vec::new();
        for n in self.nodes() {
            let ns = self.netns(n);
            out.push(cmd(&["ip", "netns", "add", &ns]));
            out.push(cmd(&["ip", "-n", &ns, "link", "set", "lo", "up"]));
            out.push(cmd(&[
                "ip",
                "-n",
                &ns,
                "addr",
                "add",
                &format!("{}/32", Self::node_addr(n)),
                "dev",
                "lo",
            ]));
        }
        for (&c, &p) in &self.links {
            let (cns, pns) = (self.netns(Node::Uav(c)), self.netns(p));
            let (ca, pa) = Self::link_addrs(c);
            let pdev = Self::child_dev(c);
            out.push(cmd(&[
                "ip", "-n", &cns, "link", "add", UPLINK_DEV, "type", "veth", "peer", "name", &pdev,
                "netns", &pns,
            ]));
            out.push(cmd(&[
                "ip",
                "-n",
                &cns,
                "addr",
                "add",
                &format!("{ca}/30"),
                "dev",
                UPLINK_DEV,
            ]));
            out.push(cmd(&[
                "ip",
                "-n",
                &pns,
                "addr",
                "add",
                &format!("{pa}/30"),
                "dev",
                &pdev,
            ]));
            // One segment per packet on the shaped side. A tbf change
            // keeps the packets already queued, and one larger than the
            // new bucket never gets the tokens to leave: measured here, a
            // TCP segmentation-offload packet queued at 2.5 MB/s (bucket
            // 50 kB) blocked the cut link (bucket 16 KiB) until the
            // restore, a minute later (docs/closed-loop.md). TCP builds no
            // packet over `gso_max_segs` segments; QUIC (quinn) batches at
            // most 10 datagrams, under the 16 KiB the bucket never goes
            // below.
            out.push(cmd(&[
                "ip",
                "-n",
                &cns,
                "link",
                "set",
                UPLINK_DEV,
                "gso_max_segs",
                "1",
            ]));
            out.push(cmd(&["ip", "-n", &cns, "link", "set", UPLINK_DEV, "up"]));
            out.push(cmd(&["ip", "-n", &pns, "link", "set", &pdev, "up"]));
            out.push(cmd(&[
                "ip",
                "-n",
                &cns,
                "route",
                "add",
                &format!("{}/32", Self::node_addr(p)),
                "via",
                &pa.to_string(),
                // Per route: a namespace may not change its default.
                "congctl",
                &self.tcp_cc,
            ]));
        }
        if self.control {
            let ens = self.netns(Node::Edge);
            let ctl = format!("{}/32", Self::control_addr());
            out.push(cmd(&["ip", "-n", &ens, "addr", "add", &ctl, "dev", "lo"]));
            for n in self.nodes() {
                let Node::Uav(c) = n else { continue };
                let uns = self.netns(n);
                let (ua, ea) = Self::control_addrs(c);
                let edev = format!("m{c}");
                out.push(cmd(&[
                    "ip", "-n", &uns, "link", "add", "mav0", "type", "veth", "peer", "name", &edev,
                    "netns", &ens,
                ]));
                out.push(cmd(&[
                    "ip",
                    "-n",
                    &uns,
                    "addr",
                    "add",
                    &format!("{ua}/30"),
                    "dev",
                    "mav0",
                ]));
                out.push(cmd(&[
                    "ip",
                    "-n",
                    &ens,
                    "addr",
                    "add",
                    &format!("{ea}/30"),
                    "dev",
                    &edev,
                ]));
                out.push(cmd(&["ip", "-n", &uns, "link", "set", "mav0", "up"]));
                out.push(cmd(&["ip", "-n", &ens, "link", "set", &edev, "up"]));
                out.push(cmd(&[
                    "ip",
                    "-n",
                    &uns,
                    "route",
                    "add",
                    &ctl,
                    "via",
                    &ea.to_string(),
                ]));
            }
        }
        out
    }

    /// The command that shapes child `c`'s uplink to `rate` bytes/s.
    /// Burst: 20 ms of the rate, at least 16 KiB (several full-size
    /// frames, as a radio's aggregation would, and more than any packet
    /// the shaped side sends: see `gso_max_segs` in [`Self::setup`]);
    /// queue: 100 ms of the rate.
    pub fn shape(&self, c: u32, s: Setting) -> Vec<String> {
        let rate = s.rate_bytes_per_s;
        let burst = ((rate * 0.02) as u64).max(16 * 1024);
        let ns = self.netns(Node::Uav(c));
        cmd(&[
            "tc",
            "-n",
            &ns,
            "qdisc",
            "replace",
            "dev",
            UPLINK_DEV,
            "root",
            "tbf",
            "rate",
            &format!("{}bit", (rate * 8.0).round() as u64),
            "burst",
            &burst.to_string(),
            "latency",
            "100ms",
        ])
    }

    /// The nftables ruleset (for `nft -f -` in `parent`'s namespace) that
    /// drops the share `loss` of what each of `parent`'s children sends it.
    pub fn loss_ruleset(&self, parent: Node, loss: &BTreeMap<u32, f64>) -> String {
        let mut s = String::from(
            "table inet a2tb {}\nflush table inet a2tb\ntable inet a2tb {\n  chain pre {\n    type filter hook prerouting priority raw; policy accept;\n",
        );
        for (&c, &p) in &self.links {
            if p != parent {
                continue;
            }
            let share = loss.get(&c).copied().unwrap_or(0.0);
            let per_million = (share * 1e6).round() as u64;
            if per_million > 0 {
                s.push_str(&format!(
                    "    iifname \"{}\" numgen random mod 1000000 < {per_million} drop\n",
                    Self::child_dev(c)
                ));
            }
        }
        s.push_str("  }\n}\n");
        s
    }

    /// The parents (nodes with children).
    pub fn parents(&self) -> Vec<Node> {
        let mut v: Vec<Node> = self.links.values().copied().collect();
        v.sort();
        v.dedup();
        v
    }

    /// Commands that remove the network (deleting a namespace removes its
    /// veth ends, qdiscs and rules).
    pub fn teardown(&self) -> Vec<Vec<String>> {
        self.nodes()
            .into_iter()
            .map(|n| cmd(&["ip", "netns", "del", &self.netns(n)]))
            .collect()
    }
}

fn cmd(parts: &[&str]) -> Vec<String> {
    parts.iter().map(|s| (*s).to_owned()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loopback fleet: 3 → 1 → edge, 4 → 2 → edge.
    fn loopback() -> Topology {
        Topology::new(
            "t",
            BTreeMap::from([
                (1, Node::Edge),
                (2, Node::Edge),
                (3, Node::Uav(1)),
                (4, Node::Uav(2)),
            ]),
        )
    }

    #[test]
    fn one_namespace_per_node_and_one_veth_per_link() {
        let t = loopback();
        let setup = t.setup();
        let adds: Vec<&str> = setup
            .iter()
            .filter(|c| c[..3] == ["ip", "netns", "add"])
            .map(|c| c[3].as_str())
            .collect();
        assert_eq!(
            adds,
            ["a2tbt-edge", "a2tbt-u1", "a2tbt-u2", "a2tbt-u3", "a2tbt-u4"]
        );
        let veths: Vec<String> = setup
            .iter()
            .filter(|c| c.contains(&"veth".to_string()))
            .map(|c| format!("{}:{}>{}", c[2], c[10], c[12]))
            .collect();
        assert_eq!(
            veths,
            [
                "a2tbt-u1:c1>a2tbt-edge",
                "a2tbt-u2:c2>a2tbt-edge",
                "a2tbt-u3:c3>a2tbt-u1",
                "a2tbt-u4:c4>a2tbt-u2"
            ]
        );
        // UAV 3 reaches its parent's node address over its uplink, with
        // Linux's default congestion control.
        assert!(
            setup.iter().any(|c| c.join(" ")
                == "ip -n a2tbt-u3 route add 10.78.0.1/32 via 10.77.0.14 congctl cubic")
        );
        // Every shaped side sends one segment per packet, before its link
        // comes up (a tbf change cannot strand an offload packet larger
        // than the new bucket).
        for u in 1..=4 {
            let ns = format!("a2tbt-u{u}");
            let at = |want: &str| {
                setup
                    .iter()
                    .position(|c| c.join(" ") == format!("ip -n {ns} link set up0 {want}"))
            };
            let (segs, up) = (at("gso_max_segs 1"), at("up"));
            assert!(segs.is_some() && segs < up, "UAV {u}: {segs:?} {up:?}");
        }
        assert_eq!(t.teardown().len(), 5);
    }

    #[test]
    fn a_controlled_fleet_gets_one_control_link_per_uav_idle_ones_included() {
        let t = loopback().with_control(vec![5]);
        let setup = t.setup();
        assert!(setup.iter().any(|c| c.join(" ") == "ip netns add a2tbt-u5"));
        let ctl: Vec<String> = setup
            .iter()
            .filter(|c| c.contains(&"mav0".to_string()) && c.contains(&"veth".to_string()))
            .map(|c| format!("{}>{}", c[2], c[10]))
            .collect();
        assert_eq!(
            ctl,
            [
                "a2tbt-u1>m1",
                "a2tbt-u2>m2",
                "a2tbt-u3>m3",
                "a2tbt-u4>m4",
                "a2tbt-u5>m5"
            ]
        );
        // UAV 3, two data hops from the edge, reaches the MAVLink endpoint
        // directly; the idle UAV has no data link.
        assert!(
            setup
                .iter()
                .any(|c| c.join(" ") == "ip -n a2tbt-u3 route add 10.79.1.1/32 via 10.76.0.14")
        );
        assert!(
            setup
                .iter()
                .any(|c| c.join(" ") == "ip -n a2tbt-edge addr add 10.79.1.1/32 dev lo")
        );
        assert!(
            !setup
                .iter()
                .any(|c| c[2] == "a2tbt-u5" && c.contains(&UPLINK_DEV.to_string()))
        );
        assert_eq!(t.teardown().len(), 6);
        // Without control: none of it.
        assert!(
            !loopback()
                .setup()
                .iter()
                .any(|c| c.contains(&"mav0".to_string()))
        );
    }

    #[test]
    fn link_addresses_are_distinct_thirties() {
        let mut seen = std::collections::BTreeSet::new();
        for c in 0..=255 {
            let (a, b) = Topology::link_addrs(c);
            assert_eq!(u32::from(b) - u32::from(a), 1);
            assert_eq!(u32::from(a) % 4, 1, "{a} is the first host of its /30");
            assert!(seen.insert(a));
        }
    }

    #[test]
    fn shaping_and_loss_rules_follow_the_setting() {
        let t = loopback();
        let s = Setting {
            rate_bytes_per_s: 600_000.0,
            loss: 0.05,
        };
        assert_eq!(
            t.shape(3, s).join(" "),
            "tc -n a2tbt-u3 qdisc replace dev up0 root tbf rate 4800000bit burst 16384 latency 100ms"
        );
        let rules = t.loss_ruleset(Node::Uav(1), &BTreeMap::from([(3, 0.05), (4, 0.5)]));
        // UAV 1 receives from UAV 3 only; 4's loss belongs to UAV 2.
        assert!(rules.contains("iifname \"c3\" numgen random mod 1000000 < 50000 drop"));
        assert!(!rules.contains("c4"), "{rules}");
        assert!(rules.contains("hook prerouting"));
        // No loss, no rule (but the table is still flushed).
        let none = t.loss_ruleset(Node::Edge, &BTreeMap::new());
        assert!(none.contains("flush table inet a2tb") && !none.contains("drop"));
        assert_eq!(t.parents(), vec![Node::Edge, Node::Uav(1), Node::Uav(2)]);
    }
}
