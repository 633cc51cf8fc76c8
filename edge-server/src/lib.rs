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
//! - [`evaluate`], [`sweeps`]: the paper's experiments with ns-3 as the network (`evaluate`).
//! - [`sweep_jobs`]: a sweep as job files for GNU parallel or Slurm, and their collection.
//! - [`failure_sweep`]: sweep g, a relay fails: no repair, local repair, full re-plan.
//! - [`holdout`]: cross-fitting folds, so plans and scores never share images.
//! - [`paired`]: Greedy − best STBA on the same seeds, with its interval.
//! - [`config`]: `edge.toml` + flags.
pub mod analyzer;
pub mod battery_watch;
pub mod calibrate;
pub mod classifier;
pub mod closed_loop;
pub mod config;
pub mod control;
pub mod dashboard;
pub mod evaluate;
pub mod failure_sweep;
pub mod fleet_controller;
pub mod holdout;
pub mod level_controller;
pub mod metrics;
pub mod mission_edit;
pub mod model;
pub mod operator;
pub mod orchestrate;
pub mod paired;
pub mod planner;
pub mod plots;
pub mod preprocess;
pub mod record;
pub mod report;
pub mod serve;
pub mod sweep_jobs;
pub mod sweeps;
