//! The A²-UAV agent that runs on each UAV's companion computer.
//!
//! A watcher turns frames ([`source`]) into JPEG tasks at its assigned
//! compression level ([`encoder`], [`generator`]); every agent relays its
//! children's tasks ([`relay`]) and sends everything to its next hop over
//! one TCP connection with a bounded, deadline-aware queue ([`uplink`]).
//! With a MAVLink endpoint, [`control`] (a thin loop around the sans-IO
//! [`uav_controller`]) receives each plan as a mission, flies ([`flight`]
//! or an autopilot), streams telemetry and retargets the data plane. [`run`] wires them together; [`config`] merges TOML and flags;
//! [`stats`] accounts for every task; events go to stdout through `a2uav_common::events`.

pub mod config;
pub mod control;
pub mod encoder;
pub mod flight;
pub mod generator;
pub mod metrics;
pub mod relay;
pub mod run;
pub mod source;
pub mod stats;
pub mod uav_controller;
pub mod uplink;
pub mod uplink_policy;
pub mod uplink_quic;
