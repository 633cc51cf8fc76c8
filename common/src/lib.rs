//! Sans-IO core shared by the A²-UAV daemons.
//!
//! Nothing in this crate touches a socket, a clock or the file system except
//! [`config::load_toml`], which only reads the one file it is given. Time comes
//! in as arguments (`created_us`, `now_us`), bytes come in and go out.
//!
//! - [`uav_to_edge`]: the task frame a UAV sends toward the edge server σ
//!   (versioned header + JPEG payload), with a streaming `check`/`decode`
//!   pair that bounds every length before allocating.
//! - [`level`]: the paper's compression level l ∈ 1..=100 (JPEG quality
//!   101 − l; level 1 is the best quality).
//! - [`labels`]: ImageNet wnid ↔ class index, and dataset file naming.
//! - [`qgc`]: QGroundControl `.plan` files for a UAV's mission.
//! - [`qtable`]: the A²-TA table Q(s, l) the analyzer writes and planners read.
//! - [`scenario`]: the paper's application scenarios (sets of classes).
//! - [`geometry`]: points, relay chains, Fermat points.
//! - [`mission`]: the planning problem (fleet, targets, ranges, link model).
//! - [`formation`]: a plan (positions, roles, next hops, levels) and its validation.
//! - [`mission_items`]: a UAV's assignment as MAVLink mission items and back.
//! - [`mission_protocol`]: the mission upload receiver as a state machine.
//! - [`mission_upload`]: the mission upload sender as a state machine.
//! - [`timesync`]: clock offset estimation from MAVLink `TIMESYNC` replies.
//! - `quic` (feature `tokio`): QUIC + mutual TLS from a fleet CA for the task relay.
//! - `mavlink_link` (feature `tokio`): a MAVLink endpoint (UDP, serial), signed or not.
//! - [`fleet`]: the static fleet description (who watches what, who relays
//!   to whom) and its validation as a tree rooted at the edge.
//! - `connection` (feature `tokio`): the one place bytes come off a socket
//!   and become frames.
//! - `daemon` (feature `tokio`): logging, signals, systemd notify.
//! - [`config`]: TOML loading with errors that name the file and field.
//! - [`events`]: JSON-lines events on stdout for operators and tests.
//! - [`deadline`]: the accomplished-task rule of the paper (Definition 2).

pub mod clock;
pub mod config;
#[cfg(feature = "tokio")]
pub mod connection;
#[cfg(feature = "tokio")]
pub mod daemon;
pub mod deadline;
pub mod events;
pub mod fleet;
pub mod formation;
pub mod geometry;
pub mod labels;
pub mod level;
#[cfg(feature = "tokio")]
pub mod mavlink_link;
pub mod mission;
pub mod mission_download;
pub mod mission_items;
pub mod mission_protocol;
pub mod mission_upload;
pub mod qgc;
pub mod qtable;
#[cfg(feature = "tokio")]
pub mod quic;
pub mod scenario;
pub mod timesync;
pub mod uav_to_edge;

pub use level::CompressionLevel;
