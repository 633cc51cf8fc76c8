//! The schedule: how each link's rate and loss change over the run.
//!
//! ```toml
//! [[step]]
//! at_s = 0
//! link = "all"               # or a UAV id: that UAV's uplink to its next hop
//! rate_bytes_per_s = 2500000
//! loss = 0.0                 # 0..1, dropped on the receiving side
//!
//! [[step]]
//! at_s = 20
//! link = 1
//! rate_bytes_per_s = 600000  # a step that leaves a field out keeps it
//! ```
//!
//! Times count from the moment the fleet starts streaming. Every check
//! runs before anything is set up: a schedule naming an unknown link, a
//! negative rate or a loss outside [0, 1] is refused with the file, the
//! step and what was expected.

use std::collections::BTreeMap;
use std::path::Path;

use a2uav_common::config::{ConfigError, FieldError, Validate};
use serde::Deserialize;

/// Rate and loss before the first step that sets them.
pub const DEFAULT_RATE: f64 = 2_500_000.0;

/// A link, as the schedule names it.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum LinkSel {
    Uav(u32),
    Name(String),
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    pub at_s: f64,
    pub link: LinkSel,
    #[serde(default)]
    pub rate_bytes_per_s: Option<f64>,
    #[serde(default)]
    pub loss: Option<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    #[serde(default, rename = "step")]
    pub steps: Vec<Step>,
}

impl Validate for Schedule {
    fn validate(&self) -> Result<(), FieldError> {
        let mut last = 0.0;
        for (i, s) in self.steps.iter().enumerate() {
            let f = |name: &str| format!("step[{i}].{name}");
            if !(s.at_s.is_finite() && s.at_s >= 0.0) {
                return Err(FieldError::new(
                    f("at_s"),
                    format!("expected seconds >= 0, got {}", s.at_s),
                ));
            }
            if s.at_s < last {
                return Err(FieldError::new(
                    f("at_s"),
                    format!("expected steps in time order, got {} after {last}", s.at_s),
                ));
            }
            last = s.at_s;
            if let LinkSel::Name(n) = &s.link {
                if n != "all" {
                    return Err(FieldError::new(
                        f("link"),
                        format!("expected \"all\" or a UAV id, got {n:?}"),
                    ));
                }
            }
            if let Some(r) = s.rate_bytes_per_s {
                // tc's tbf takes no less than about 1 kB/s and its rate is
                // an integer number of bits per second.
                if !(r.is_finite() && r >= 1000.0) {
                    return Err(FieldError::new(
                        f("rate_bytes_per_s"),
                        format!("expected a rate >= 1000 bytes/s, got {r}"),
                    ));
                }
            }
            if let Some(l) = s.loss {
                if !(0.0..=1.0).contains(&l) {
                    return Err(FieldError::new(
                        f("loss"),
                        format!("expected a loss in [0, 1], got {l}"),
                    ));
                }
            }
            if s.rate_bytes_per_s.is_none() && s.loss.is_none() {
                return Err(FieldError::new(
                    f("rate_bytes_per_s"),
                    "expected rate_bytes_per_s or loss (a step that changes nothing)",
                ));
            }
        }
        Ok(())
    }
}

/// One link's setting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setting {
    pub rate_bytes_per_s: f64,
    pub loss: f64,
}

impl Default for Setting {
    fn default() -> Self {
        Self {
            rate_bytes_per_s: DEFAULT_RATE,
            loss: 0.0,
        }
    }
}

/// The schedule resolved against the fleet's links: at each step time,
/// the full setting of every link it changes.
#[derive(Clone, Debug, PartialEq)]
pub struct Timeline {
    /// The setting of every link at time 0 (before streaming starts).
    pub initial: BTreeMap<u32, Setting>,
    /// (time s, link, its new setting), in time order; steps at time 0
    /// are folded into `initial`.
    pub changes: Vec<(f64, u32, Setting)>,
}

impl Schedule {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        a2uav_common::config::load_toml(path)
    }

    /// Resolves the steps against `links` (the UAVs with a next hop).
    /// `path` names the file in the error.
    pub fn resolve(&self, path: &Path, links: &[u32]) -> Result<Timeline, ConfigError> {
        let mut now: BTreeMap<u32, Setting> =
            links.iter().map(|&l| (l, Setting::default())).collect();
        let mut initial = None;
        let mut changes = Vec::new();
        for (i, s) in self.steps.iter().enumerate() {
            let targets: Vec<u32> = match &s.link {
                LinkSel::Name(_) => links.to_vec(),
                LinkSel::Uav(id) if now.contains_key(id) => vec![*id],
                LinkSel::Uav(id) => {
                    return Err(ConfigError::Invalid {
                        path: path.to_owned(),
                        field: format!("step[{i}].link"),
                        message: format!(
                            "expected \"all\" or the id of a UAV with a next hop ({}), got {id}",
                            links
                                .iter()
                                .map(u32::to_string)
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    });
                }
            };
            if s.at_s > 0.0 && initial.is_none() {
                initial = Some(now.clone());
            }
            for l in targets {
                let set = now.get_mut(&l).expect("resolved above");
                if let Some(r) = s.rate_bytes_per_s {
                    set.rate_bytes_per_s = r;
                }
                if let Some(x) = s.loss {
                    set.loss = x;
                }
                if s.at_s > 0.0 {
                    changes.push((s.at_s, l, *set));
                }
            }
        }
        Ok(Timeline {
            initial: initial.unwrap_or(now),
            changes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Schedule, ConfigError> {
        a2uav_common::config::parse_toml(Path::new("cut.toml"), text)
    }

    #[test]
    fn steps_resolve_per_link_and_keep_what_they_leave_out() {
        let s = parse(
            r#"
            [[step]]
            at_s = 0
            link = "all"
            rate_bytes_per_s = 2500000
            loss = 0.05
            [[step]]
            at_s = 10
            link = 1
            rate_bytes_per_s = 600000
            [[step]]
            at_s = 70
            link = 1
            rate_bytes_per_s = 2500000
            [[step]]
            at_s = 70
            link = "all"
            loss = 0
            "#,
        )
        .unwrap();
        let t = s.resolve(Path::new("cut.toml"), &[1, 3]).unwrap();
        let at = |r, l| Setting {
            rate_bytes_per_s: r,
            loss: l,
        };
        assert_eq!(
            t.initial,
            BTreeMap::from([(1, at(2.5e6, 0.05)), (3, at(2.5e6, 0.05))])
        );
        assert_eq!(
            t.changes,
            vec![
                (10.0, 1, at(0.6e6, 0.05)),
                (70.0, 1, at(2.5e6, 0.05)),
                (70.0, 1, at(2.5e6, 0.0)),
                (70.0, 3, at(2.5e6, 0.0)),
            ]
        );
        // No steps: every link at the defaults, nothing changes.
        let none = Schedule::default().resolve(Path::new("x"), &[2]).unwrap();
        assert_eq!(none.initial, BTreeMap::from([(2, Setting::default())]));
        assert!(none.changes.is_empty());
    }

    #[test]
    fn bad_steps_are_refused_naming_the_file_step_and_field() {
        for (step, want) in [
            (
                "at_s = 1\nlink = 1\nrate_bytes_per_s = -5",
                "cut.toml: field `step[0].rate_bytes_per_s`: expected a rate >= 1000 bytes/s, got -5",
            ),
            (
                "at_s = 1\nlink = 1\nloss = 1.5",
                "cut.toml: field `step[0].loss`: expected a loss in [0, 1], got 1.5",
            ),
            (
                "at_s = 1\nlink = 1\nloss = -0.1",
                "cut.toml: field `step[0].loss`: expected a loss in [0, 1], got -0.1",
            ),
            (
                "at_s = -1\nlink = 1\nloss = 0",
                "cut.toml: field `step[0].at_s`: expected seconds >= 0, got -1",
            ),
            (
                "at_s = 1\nlink = \"trunk\"\nloss = 0",
                "cut.toml: field `step[0].link`: expected \"all\" or a UAV id, got \"trunk\"",
            ),
            (
                "at_s = 1\nlink = 1",
                "cut.toml: field `step[0].rate_bytes_per_s`: expected rate_bytes_per_s or loss (a step that changes nothing)",
            ),
        ] {
            let e = parse(&format!("[[step]]\n{step}\n")).unwrap_err();
            assert_eq!(e.to_string(), want);
        }
        let e = parse(
            "[[step]]\nat_s = 5\nlink = 1\nloss = 0\n[[step]]\nat_s = 2\nlink = 1\nloss = 0\n",
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "cut.toml: field `step[1].at_s`: expected steps in time order, got 2 after 5"
        );
        // An unknown field is a parse error that names it.
        let e = parse("[[step]]\nat_s = 1\nlink = 1\nrate = 5\n").unwrap_err();
        assert!(e.to_string().contains("rate"), "{e}");
    }

    #[test]
    fn a_link_the_fleet_does_not_have_is_refused() {
        let s = parse("[[step]]\nat_s = 1\nlink = 9\nloss = 0.1\n").unwrap();
        let e = s.resolve(Path::new("cut.toml"), &[1, 2, 3]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cut.toml: field `step[0].link`: expected \"all\" or the id of a UAV with a next hop (1, 2, 3), got 9"
        );
    }
}
