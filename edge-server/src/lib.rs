//! The A²-UAV edge server σ.
//!
//! - [`analyzer`]: A²-TA, the Q(s, l) table (`a2uav-edge analyze`).
//! - [`plots`]: Fig. 3 style plots of Q tables.
//! - [`planner`]: Greedy-A²-TPP, STBA H/M/L (`a2uav-edge plan`).
//! - [`serve`]: task listener + inference worker pool (`a2uav-edge serve`).
//! - [`report`]: accomplished-task accounting (paper, Definition 2).
//! - [`record`]: the mission record in SQLite (`serve --record`, `report --db`).
//! - [`classifier`]: ONNX Runtime session (`ort`, loaded dynamically).
//! - [`preprocess`]: JPEG → normalised CHW tensor.
//! - [`model`]: the model TOML shared by the inference worker and A²-TA.
//! - [`fleet_controller`]: the sans-IO fleet controller (liveness, repair triggers, TIMESYNC, uploads).
//! - [`control`]: the MAVLink control plane, a thin loop around it.
//! - [`orchestrate`]: `serve --mission`: plan, push over MAVLink, serve, repair, take operator commands.
//! - [`mission_edit`], [`operator`]: operator commands (add/remove a target) and the control socket.
//! - [`evaluation`]: the paper's experiments with ns-3 as the network
//!   (`a2uav-edge evaluate`): sweeps, their job files, the failure sweep,
//!   cross-fitting folds, paired statistics and the link calibration. Its
//!   own module tree: nothing on the serve path depends on it.
//! - [`config`]: `edge.toml` + flags.
pub mod analyzer;
pub mod battery_watch;
pub mod classifier;
pub mod closed_loop;
pub mod config;
pub mod control;
pub mod dashboard;
pub mod evaluation;
pub mod fleet_controller;
pub mod level_controller;
pub mod metrics;
pub mod mission_edit;
pub mod model;
pub mod operator;
pub mod orchestrate;
pub mod planner;
pub mod plots;
pub mod preprocess;
pub mod record;
pub mod report;
pub mod serve;
