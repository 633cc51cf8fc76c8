//! One module per subcommand of `a2uav-edge`; `main.rs` only parses and
//! dispatches. The work itself lives in the library (`a2uav_edge`).

pub(crate) mod analyze;
pub(crate) mod certs;
pub(crate) mod evaluate;
pub(crate) mod mission;
pub(crate) mod plan;
pub(crate) mod push;
pub(crate) mod report;
pub(crate) mod serve;
pub(crate) mod validate;

pub(crate) use analyze::*;
pub(crate) use certs::*;
pub(crate) use evaluate::*;
pub(crate) use mission::*;
pub(crate) use plan::*;
pub(crate) use push::*;
pub(crate) use report::*;
pub(crate) use serve::*;
pub(crate) use validate::*;

pub(crate) use a2uav_edge::config::{ServeConfig, ServeSettings};
