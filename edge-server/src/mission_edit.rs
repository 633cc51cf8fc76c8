//! Operator changes to a running mission, sans-IO: a command and the
//! mission in force in, the edited mission out, or an error that says what
//! is wrong and changes nothing.
//!
//! The commands arrive as one JSON object per line on the edge's control
//! socket ([`crate::operator`]); `a2uav-edge mission …` sends them.

use a2uav_common::planning::mission::{Mission, TargetSpec};
use a2uav_common::planning::qtable::QTable;
use serde::{Deserialize, Serialize};

/// One operator command (`{"cmd": "add_target", …}`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum OperatorCommand {
    /// Watch a new target at (x, y) (mission metres) of `scenario`; `id`
    /// defaults to one more than the largest target id.
    AddTarget {
        x: f64,
        y: f64,
        scenario: String,
        #[serde(default)]
        id: Option<u32>,
    },
    /// Stop watching target `id`.
    RemoveTarget { id: u32 },
    /// The plan in force, unchanged.
    Status,
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EditError {
    #[error("scenario {name:?} is not in the Q table (known: {known})")]
    UnknownScenario { name: String, known: String },
    #[error(
        "position ({x}, {y}) is outside the mission area [0, {w}] × [0, {h}] m (or not a number)"
    )]
    OutsideArea { x: f64, y: f64, w: f64, h: f64 },
    #[error("target {0} already exists")]
    DuplicateTarget(u32),
    #[error("no target {0} in the mission (targets: {1})")]
    UnknownTarget(u32, String),
}

/// What an accepted edit did.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Edit {
    TargetAdded(u32),
    TargetRemoved(u32),
    Nothing,
}

fn ids(m: &Mission) -> String {
    let v: Vec<String> = m.targets.iter().map(|t| t.id.to_string()).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// Applies `cmd` to `m`; `q` names the scenarios a target may have.
pub fn apply(m: &Mission, q: &QTable, cmd: &OperatorCommand) -> Result<(Mission, Edit), EditError> {
    let mut out = m.clone();
    match cmd {
        OperatorCommand::AddTarget { x, y, scenario, id } => {
            if q.profile(scenario).is_err() {
                let known: Vec<&str> = q.scenarios.keys().map(String::as_str).collect();
                return Err(EditError::UnknownScenario {
                    name: scenario.clone(),
                    known: known.join(", "),
                });
            }
            let [w, h] = m.area;
            let inside = |v: f64, hi: f64| v.is_finite() && (0.0..=hi).contains(&v);
            if !inside(*x, w) || !inside(*y, h) {
                return Err(EditError::OutsideArea { x: *x, y: *y, w, h });
            }
            let id = id.unwrap_or_else(|| m.targets.iter().map(|t| t.id).max().unwrap_or(0) + 1);
            if m.targets.iter().any(|t| t.id == id) {
                return Err(EditError::DuplicateTarget(id));
            }
            out.targets.push(TargetSpec {
                id,
                x: *x,
                y: *y,
                scenario: scenario.clone(),
            });
            Ok((out, Edit::TargetAdded(id)))
        }
        OperatorCommand::RemoveTarget { id } => {
            if !m.targets.iter().any(|t| t.id == *id) {
                return Err(EditError::UnknownTarget(*id, ids(m)));
            }
            out.targets.retain(|t| t.id != *id);
            Ok((out, Edit::TargetRemoved(*id)))
        }
        OperatorCommand::Status => Ok((out, Edit::Nothing)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (Mission, QTable) {
        let q = QTable::synthetic(&[("maritime", 0.9), ("tools", 0.5)]);
        let m = Mission::random(1, 4, 2, &["maritime".to_string()]);
        (m, q)
    }

    #[test]
    fn add_target_appends_with_the_next_id() {
        let (m, q) = setup();
        let cmd = OperatorCommand::AddTarget {
            x: 10.0,
            y: 20.0,
            scenario: "tools".into(),
            id: None,
        };
        let (out, edit) = apply(&m, &q, &cmd).unwrap();
        assert_eq!(edit, Edit::TargetAdded(3));
        let t = out.targets.last().unwrap();
        assert_eq!(
            (t.id, t.x, t.y, t.scenario.as_str()),
            (3, 10.0, 20.0, "tools")
        );
        assert_eq!(out.targets.len(), 3);
    }

    #[test]
    fn bad_commands_are_refused_and_change_nothing() {
        let (m, q) = setup();
        let add = |x: f64, y: f64, scenario: &str, id: Option<u32>| OperatorCommand::AddTarget {
            x,
            y,
            scenario: scenario.into(),
            id,
        };
        let e = apply(&m, &q, &add(1.0, 1.0, "volcanoes", None)).unwrap_err();
        assert_eq!(
            e,
            EditError::UnknownScenario {
                name: "volcanoes".into(),
                known: "maritime, tools".into()
            }
        );
        for (x, y) in [
            (-1.0, 5.0),
            (5.0, 501.0),
            (f64::NAN, 1.0),
            (f64::INFINITY, 1.0),
        ] {
            let e = apply(&m, &q, &add(x, y, "tools", None)).unwrap_err();
            assert!(
                matches!(e, EditError::OutsideArea { .. }),
                "({x}, {y}): {e}"
            );
        }
        assert_eq!(
            apply(&m, &q, &add(1.0, 1.0, "tools", Some(2))).unwrap_err(),
            EditError::DuplicateTarget(2)
        );
        assert_eq!(
            apply(&m, &q, &OperatorCommand::RemoveTarget { id: 9 }).unwrap_err(),
            EditError::UnknownTarget(9, "1, 2".into())
        );
    }

    #[test]
    fn remove_target_drops_it() {
        let (m, q) = setup();
        let (out, edit) = apply(&m, &q, &OperatorCommand::RemoveTarget { id: 1 }).unwrap();
        assert_eq!(edit, Edit::TargetRemoved(1));
        assert_eq!(out.targets.iter().map(|t| t.id).collect::<Vec<_>>(), [2]);
    }

    #[test]
    fn commands_parse_from_json_lines_and_unknown_fields_are_refused() {
        let c: OperatorCommand =
            serde_json::from_str(r#"{"cmd":"add_target","x":1.5,"y":2,"scenario":"tools"}"#)
                .unwrap();
        assert_eq!(
            c,
            OperatorCommand::AddTarget {
                x: 1.5,
                y: 2.0,
                scenario: "tools".into(),
                id: None
            }
        );
        assert!(serde_json::from_str::<OperatorCommand>(r#"{"cmd":"add_target","x":1}"#).is_err());
        assert!(
            serde_json::from_str::<OperatorCommand>(
                r#"{"cmd":"remove_target","id":1,"force":true}"#
            )
            .is_err()
        );
        assert!(serde_json::from_str::<OperatorCommand>(r#"{"cmd":"launch"}"#).is_err());
    }
}
