//! Sans-IO core shared by the A²-UAV daemons.
//!
//! Nothing in this crate touches a socket, a clock or the file system except
//! [`config::load_toml`], which only reads the one file it is given, and the
//! `tokio` feature's modules, which are the sockets. Time comes in as
//! arguments (`created_us`, `now_us`, `Instant`s), bytes come in and go out.
//!
//! Grouped by concern:
//!
//! - [`planning`]: the planning vocabulary and problem.
//!   [`planning::vocabulary`] (σ's [`planning::vocabulary::Home`], a UAV's
//!   [`planning::vocabulary::NextHop`] and [`planning::vocabulary::Role`]:
//!   the words the fleet file, the plans and the mission items share);
//!   [`planning::level`] (the paper's compression level l ∈ 1..=100, JPEG
//!   quality 101 − l); [`planning::geometry`] (points, relay chains, Fermat
//!   points); [`planning::mission`] (fleet, targets, ranges, link model);
//!   [`planning::formation`] (a plan and its validation);
//!   [`planning::qtable`] (the A²-TA table Q(s, l)); [`planning::scenario`]
//!   (application scenarios as class sets); [`planning::labels`] (ImageNet
//!   wnid ↔ class index); [`planning::deadline`] (the accomplished-task
//!   rule, Definition 2).
//! - [`mav`]: MAVLink. [`mav::mission_items`] (an assignment as mission
//!   items and back); the mission protocol as state machines: the receiver
//!   ([`mav::mission_protocol`], which also serves downloads), the sender
//!   ([`mav::mission_upload`]) and the reader ([`mav::mission_download`]);
//!   [`mav::timesync`] (clock offsets from `TIMESYNC`); [`mav::qgc`]
//!   (QGroundControl `.plan` files); `mav::mavlink_link` (feature `tokio`:
//!   a UDP or serial endpoint, signed or not).
//! - [`wire`]: the task data plane. [`wire::uav_to_edge`] (the versioned
//!   task frame, with a streaming `check`/`decode` that bounds every length
//!   before allocating); `wire::connection` and `wire::quic` (feature
//!   `tokio`: the one place bytes come off a TCP socket and become frames;
//!   QUIC with mutual TLS from a fleet CA).
//! - At the top: [`fleet`] (the static fleet description and its validation
//!   as a tree rooted at the edge), [`config`] (TOML loading with errors that
//!   name the file and field), [`events`] (JSON-line events on stdout),
//!   [`clock`], and `daemon` (feature `tokio`: logging, signals, systemd
//!   notify).

pub mod clock;
pub mod config;
#[cfg(feature = "tokio")]
pub mod daemon;
pub mod events;
pub mod fleet;
#[cfg(feature = "tokio")]
pub mod http;

/// The planning vocabulary and problem (see the crate doc).
pub mod planning {
    pub mod deadline;
    pub mod formation;
    pub mod geometry;
    pub mod labels;
    pub mod level;
    pub mod mission;
    pub mod qtable;
    pub mod scenario;
    pub mod vocabulary;
}

/// MAVLink: mission items, the mission protocol, TIMESYNC, endpoints.
pub mod mav {
    /// The agents' MAVLink component id (`MAV_COMP_ID_ONBOARD_COMPUTER`);
    /// an agent's system id is its UAV id.
    pub const AGENT_COMPONENT: u8 = 191;
    /// The edge's MAVLink address: system 254, component 190
    /// (`MAV_COMP_ID_MISSIONPLANNER`).
    pub const EDGE: mission_protocol::Peer = (254, 190);

    pub mod level_param;
    #[cfg(feature = "tokio")]
    pub mod mavlink_link;
    pub mod mission_download;
    pub mod mission_items;
    pub mod mission_protocol;
    pub mod mission_upload;
    pub mod qgc;
    pub mod timesync;
}

/// The task data plane: frames, connections, QUIC.
pub mod wire {
    pub mod admission;
    #[cfg(feature = "tokio")]
    pub mod connection;
    #[cfg(feature = "tokio")]
    pub mod pki;
    #[cfg(feature = "tokio")]
    pub mod quic;
    #[cfg(feature = "tokio")]
    pub mod tls;
    pub mod uav_to_edge;
}

pub use planning::level::CompressionLevel;
