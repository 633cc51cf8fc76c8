//! The paper's experiments, with ns-3 as the network (`a2uav-edge evaluate`).
//!
//! A module tree of its own, so that the serve path (listener, inference,
//! planners, control plane) depends on none of it, and a reader sees at a
//! glance what is the product and what measures it:
//!
//! - [`evaluate`]: one instance simulated in ns-3 (`deploy/ns3/a2uav-scenario`),
//!   with the agents' drop rule, scored by the paper's metric.
//! - [`sweeps`]: the figures' sweeps (a–f and one point), every planner on the same seeds,
//!   cached under a hash of every input.
//! - [`sweep_jobs`]: a sweep as job files for GNU parallel or Slurm, and their collection.
//! - [`failure_sweep`]: sweep g, a relay fails: no repair, local repair, full re-plan.
//! - [`holdout`]: cross-fitting folds, so plans and scores never share images.
//! - [`paired`]: Greedy − best STBA on the same seeds, with its interval.
//! - [`calibrate`]: `--sweep chain`, what a simulated relay chain carries (the link rate W).
pub mod calibrate;
pub mod evaluate;
pub mod failure_sweep;
pub mod holdout;
pub mod paired;
pub mod sweep_jobs;
pub mod sweeps;
