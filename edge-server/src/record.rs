//! The mission record: every task outcome, every bad connection and every
//! control-plane event of `a2uav-edge serve`, written to an embedded SQLite
//! database as it happens (`serve --record FILE`, read back with
//! `a2uav-edge report --db FILE`).
//!
//! Why: without it the report lives in the edge's memory until SIGTERM or
//! SIGUSR1, so a `kill -9`, a panic or the OOM killer loses the mission's
//! results. With it, a restarted edge on the same file continues the same
//! report, and a user can read the record of a dead edge.
//!
//! Durability: the database is in WAL mode with `synchronous = NORMAL`.
//! Each write is a transaction committed before the call returns, so it is
//! in the WAL file (the kernel's page cache) and survives any crash of the
//! process. A power cut can lose the last commits (SQLite's documented
//! trade-off for NORMAL in WAL mode); the data is never corrupted.
//!
//! What is stored is raw input, not derived counts: [`Outcome`]s, refusals
//! and events. The [`Accounting`] is sans-IO and rebuilt by replaying the
//! outcomes, so `report --db`, a restarted edge and a live edge compute the
//! report with the same code. Each edge start is a `run` with its own Δ and
//! deadline mode; a replay judges every task by the newest run's Δ.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use a2uav_common::clock::now_us;
use a2uav_common::planning::deadline::DeadlineMode;
use a2uav_common::wire::admission::Refusal;
use rusqlite::{Connection, OpenFlags, OptionalExtension, params};
use serde::Serialize;
use serde_json::Value;

use crate::report::{Accounting, Outcome, Report};

/// Bumped whenever the tables change; an edge refuses a record of another version.
pub const SCHEMA_VERSION: i64 = 2;

/// Events not worth recording: they are reports, derived from the record itself.
const DERIVED_EVENTS: [&str; 2] = ["report", "report_snapshot"];

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run INTEGER PRIMARY KEY,
    started_us INTEGER NOT NULL,
    deadline_us INTEGER NOT NULL,
    deadline_mode TEXT NOT NULL,
    version TEXT NOT NULL,
    serving_us INTEGER
);
CREATE TABLE IF NOT EXISTS tasks (
    run INTEGER NOT NULL,
    origin_uav INTEGER NOT NULL,
    task_id INTEGER NOT NULL,
    target_id INTEGER NOT NULL,
    created_us INTEGER NOT NULL,
    arrival_us INTEGER NOT NULL,
    completion_us INTEGER NOT NULL,
    predicted INTEGER,
    ground_truth INTEGER
);
CREATE TABLE IF NOT EXISTS refusals (
    run INTEGER NOT NULL,
    at_us INTEGER NOT NULL,
    reason TEXT
);
CREATE TABLE IF NOT EXISTS events (
    seq INTEGER PRIMARY KEY,
    run INTEGER NOT NULL,
    at_us INTEGER NOT NULL,
    name TEXT NOT NULL,
    fields TEXT NOT NULL
);
";

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Sql {
        path: PathBuf,
        source: rusqlite::Error,
    },
    #[error("{path}: not an A²-UAV mission record ({why})")]
    Foreign { path: PathBuf, why: String },
    #[error(
        "{path}: mission record schema {found}, this edge writes {SCHEMA_VERSION}; \
         record to a new file or read it with the edge version that wrote it"
    )]
    Version { path: PathBuf, found: i64 },
    #[error("{path}: no such mission record")]
    Missing { path: PathBuf },
    #[error(
        "{path}: another edge is recording to it (it holds {lock}); give this one its own --record file"
    )]
    Busy { path: PathBuf, lock: PathBuf },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// One edge start, as recorded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Run {
    pub run: i64,
    pub started_us: u64,
    /// When this run began serving; `None`: it never did (a failed start),
    /// so its Δ does not judge the record.
    pub serving_us: Option<u64>,
    pub deadline_us: u64,
    pub deadline_mode: DeadlineMode,
    pub version: String,
}

/// One recorded event.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Event {
    pub run: i64,
    pub at_us: u64,
    pub name: String,
    pub fields: Value,
}

/// An open record that `serve` writes to.
pub struct MissionRecord {
    conn: Connection,
    path: PathBuf,
    run: i64,
    /// `FILE.lock`, held (flock) while this edge records: one writer per file.
    _lock: std::fs::File,
    /// Writes that failed (disk full, …): the mission goes on, counted here.
    failed_writes: u64,
    /// A failure count to announce as an event once the record is unlocked.
    announce: Option<u64>,
}

impl std::fmt::Debug for MissionRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MissionRecord")
            .field("path", &self.path)
            .field("run", &self.run)
            .finish_non_exhaustive()
    }
}

/// The record shared by the listener, the workers and the event sink.
pub type SharedRecord = Arc<Mutex<MissionRecord>>;

pub fn lock(r: &SharedRecord) -> std::sync::MutexGuard<'_, MissionRecord> {
    r.lock().unwrap_or_else(PoisonError::into_inner)
}

fn sql(path: &Path) -> impl Fn(rusqlite::Error) -> RecordError + '_ {
    move |source| RecordError::Sql {
        path: path.to_path_buf(),
        source,
    }
}

fn mode_name(m: DeadlineMode) -> &'static str {
    match m {
        DeadlineMode::Arrival => "arrival",
        DeadlineMode::Completion => "completion",
    }
}

/// Checks that `conn` holds a record of this schema (`create`: an empty
/// database may become one).
fn check_schema(conn: &Connection, path: &Path, create: bool) -> Result<(), RecordError> {
    let e = sql(path);
    let tables: Vec<String> = conn
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
        .and_then(|mut s| {
            s.query_map([], |r| r.get(0))?
                .collect::<Result<Vec<String>, _>>()
        })
        .map_err(|err| match err {
            rusqlite::Error::SqliteFailure(f, _) if f.code == rusqlite::ErrorCode::NotADatabase => {
                RecordError::Foreign {
                    path: path.to_path_buf(),
                    why: "not an SQLite database".into(),
                }
            }
            other => e(other),
        })?;
    if tables.is_empty() && create {
        conn.execute_batch(SCHEMA).map_err(&e)?;
        conn.execute(
            "INSERT INTO meta (key, value) VALUES ('schema_version', ?1), ('kind', 'a2uav-mission-record')",
            params![SCHEMA_VERSION.to_string()],
        )
        .map_err(&e)?;
        return Ok(());
    }
    if !tables.iter().any(|t| t == "meta") {
        return Err(RecordError::Foreign {
            path: path.to_path_buf(),
            why: format!("an SQLite database without a `meta` table; it holds {tables:?}"),
        });
    }
    let get = |key: &str| -> Result<Option<String>, RecordError> {
        conn.query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0))
            .optional()
            .map_err(&e)
    };
    if get("kind")?.as_deref() != Some("a2uav-mission-record") {
        return Err(RecordError::Foreign {
            path: path.to_path_buf(),
            why: "its `meta` table does not say kind = a2uav-mission-record".into(),
        });
    }
    let found = get("schema_version")?
        .and_then(|v| v.parse::<i64>().ok())
        .unwrap_or(-1);
    if found != SCHEMA_VERSION {
        return Err(RecordError::Version {
            path: path.to_path_buf(),
            found,
        });
    }
    Ok(())
}

impl MissionRecord {
    /// Opens (or creates) the record at `path` and starts a new run with
    /// this Δ and deadline mode. An existing file must be a record of this
    /// schema; nothing in it is changed otherwise.
    pub fn open(path: &Path, deadline_us: u64, mode: DeadlineMode) -> Result<Self, RecordError> {
        let e = sql(path);
        // An existing file is checked before anything is put beside it.
        if std::fs::metadata(path).is_ok_and(|m| m.len() > 0) {
            let probe =
                Connection::open_with_flags(path, OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(&e)?;
            check_schema(&probe, path, false)?;
        }
        let lock_path = PathBuf::from(format!("{}.lock", path.display()));
        let lock = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(|source| RecordError::Io {
                path: lock_path.clone(),
                source,
            })?;
        rustix::fs::flock(&lock, rustix::fs::FlockOperation::NonBlockingLockExclusive).map_err(
            |err| {
                if err == rustix::io::Errno::WOULDBLOCK {
                    RecordError::Busy {
                        path: path.to_path_buf(),
                        lock: lock_path.clone(),
                    }
                } else {
                    RecordError::Io {
                        path: lock_path.clone(),
                        source: err.into(),
                    }
                }
            },
        )?;
        let conn = Connection::open(path).map_err(&e)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(&e)?;
        check_schema(&conn, path, true)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(&e)?;
        conn.pragma_update(None, "synchronous", "NORMAL")
            .map_err(&e)?;
        conn.execute(
            "INSERT INTO runs (started_us, deadline_us, deadline_mode, version) VALUES (?1, ?2, ?3, ?4)",
            params![
                now_us() as i64,
                deadline_us as i64,
                mode_name(mode),
                env!("CARGO_PKG_VERSION")
            ],
        )
        .map_err(&e)?;
        let run = conn.last_insert_rowid();
        Ok(Self {
            conn,
            path: path.to_path_buf(),
            run,
            _lock: lock,
            failed_writes: 0,
            announce: None,
        })
    }

    /// This run serves from now on: its Δ judges the record from now on.
    pub fn serving(&mut self) {
        let r = self.conn.execute(
            "UPDATE runs SET serving_us = ?1 WHERE run = ?2",
            params![now_us() as i64, self.run],
        );
        if let Err(err) = r {
            self.failed("run", &err);
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn run(&self) -> i64 {
        self.run
    }

    pub fn failed_writes(&self) -> u64 {
        self.failed_writes
    }

    /// Replays every earlier run's tasks and refusals into `acc`; returns
    /// the number of tasks replayed.
    pub fn replay_into(&self, acc: &mut Accounting) -> Result<u64, RecordError> {
        replay(&self.conn, &self.path, acc, Some(self.run))
    }

    /// Takes the pending announcement of failed writes (the count), if any.
    pub fn take_announcement(&mut self) -> Option<u64> {
        self.announce.take()
    }

    fn failed(&mut self, what: &str, err: &rusqlite::Error) {
        self.failed_writes += 1;
        // The first failure and then every 1000th: a full disk must not flood the log.
        if self.failed_writes % 1000 == 1 {
            self.announce = Some(self.failed_writes);
            tracing::warn!(path = %self.path.display(), error = %err, failed = self.failed_writes, "cannot write the mission record ({what})");
        }
    }

    /// Appends a batch of outcomes in one transaction.
    pub fn tasks(&mut self, outcomes: &[Outcome]) {
        let run = self.run;
        let write = |conn: &mut Connection| -> rusqlite::Result<()> {
            let tx = conn.transaction()?;
            {
                let mut st = tx.prepare_cached(
                    "INSERT INTO tasks (run, origin_uav, task_id, target_id, created_us, arrival_us, completion_us, predicted, ground_truth)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                )?;
                for o in outcomes {
                    st.execute(params![
                        run,
                        o.origin_uav,
                        o.task_id as i64,
                        o.target_id,
                        o.created_us as i64,
                        o.arrival_us as i64,
                        o.completion_us as i64,
                        o.predicted,
                        o.ground_truth
                    ])?;
                }
            }
            tx.commit()
        };
        if let Err(err) = write(&mut self.conn) {
            self.failed("tasks", &err);
        }
    }

    /// A connection closed for a malformed frame (`None`) or a QUIC refusal.
    pub fn refusal(&mut self, why: Option<Refusal>) {
        let r = self.conn.execute(
            "INSERT INTO refusals (run, at_us, reason) VALUES (?1, ?2, ?3)",
            params![self.run, now_us() as i64, why.map(Refusal::as_str)],
        );
        if let Err(err) = r {
            self.failed("refusal", &err);
        }
    }

    /// One control-plane event, as emitted on stdout.
    pub fn event(&mut self, name: &str, fields: &Value) {
        if DERIVED_EVENTS.contains(&name) {
            return;
        }
        let r = self.conn.execute(
            "INSERT INTO events (run, at_us, name, fields) VALUES (?1, ?2, ?3, ?4)",
            params![self.run, now_us() as i64, name, fields.to_string()],
        );
        if let Err(err) = r {
            self.failed("event", &err);
        }
    }

    /// Records every event emitted from now on (until [`stop_recording_events`]).
    pub fn record_events(shared: &SharedRecord) {
        let r = shared.clone();
        a2uav_common::events::set_sink(Some(Arc::new(move |name: &str, fields: &Value| {
            lock(&r).event(name, fields);
        })));
    }
}

/// Stops [`MissionRecord::record_events`].
pub fn stop_recording_events() {
    a2uav_common::events::set_sink(None);
}

fn replay(
    conn: &Connection,
    path: &Path,
    acc: &mut Accounting,
    before_run: Option<i64>,
) -> Result<u64, RecordError> {
    let e = sql(path);
    let bound = before_run.unwrap_or(i64::MAX);
    let mut st = conn
        .prepare(
            "SELECT origin_uav, task_id, target_id, created_us, arrival_us, completion_us, predicted, ground_truth
             FROM tasks WHERE run < ?1 ORDER BY rowid",
        )
        .map_err(&e)?;
    let rows = st
        .query_map([bound], |r| {
            Ok(Outcome {
                origin_uav: r.get(0)?,
                task_id: r.get::<_, i64>(1)? as u64,
                target_id: r.get(2)?,
                created_us: r.get::<_, i64>(3)? as u64,
                arrival_us: r.get::<_, i64>(4)? as u64,
                completion_us: r.get::<_, i64>(5)? as u64,
                predicted: r.get(6)?,
                ground_truth: r.get(7)?,
            })
        })
        .map_err(&e)?;
    let mut n = 0;
    for o in rows {
        acc.record(&o.map_err(&e)?);
        n += 1;
    }
    let mut st = conn
        .prepare("SELECT reason FROM refusals WHERE run < ?1 ORDER BY rowid")
        .map_err(&e)?;
    let reasons = st
        .query_map([bound], |r| r.get::<_, Option<String>>(0))
        .map_err(&e)?;
    for why in reasons {
        match why.map_err(&e)? {
            None => acc.bad_connection(),
            Some(s) => match serde_json::from_value::<Refusal>(Value::String(s.clone())) {
                Ok(r) => acc.refused(r),
                Err(_) => {
                    return Err(RecordError::Foreign {
                        path: path.to_path_buf(),
                        why: format!("unknown refusal reason {s:?}"),
                    });
                }
            },
        }
    }
    Ok(n)
}

#[cfg(test)]
impl MissionRecord {
    /// Makes every later write fail, as a full disk would.
    fn break_writes(&self) {
        let _ = self.conn.pragma_update(None, "query_only", "ON");
    }
}

/// A record read back (`a2uav-edge report --db`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Recorded {
    pub runs: Vec<Run>,
    /// Judged by the newest run's Δ and deadline mode.
    pub report: Report,
    pub events: Vec<Event>,
}

/// Reads the record at `path` without changing it (a running edge may keep writing).
pub fn read(path: &Path) -> Result<Recorded, RecordError> {
    if !path.exists() {
        return Err(RecordError::Missing {
            path: path.to_path_buf(),
        });
    }
    let e = sql(path);
    let conn = Connection::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(&e)?;
    conn.busy_timeout(std::time::Duration::from_secs(5))
        .map_err(&e)?;
    check_schema(&conn, path, false)?;
    let runs: Vec<Run> = conn
        .prepare(
            "SELECT run, started_us, deadline_us, deadline_mode, version, serving_us FROM runs ORDER BY run",
        )
        .and_then(|mut s| {
            s.query_map([], |r| {
                let mode: String = r.get(3)?;
                Ok(Run {
                    run: r.get(0)?,
                    started_us: r.get::<_, i64>(1)? as u64,
                    deadline_us: r.get::<_, i64>(2)? as u64,
                    deadline_mode: if mode == "completion" {
                        DeadlineMode::Completion
                    } else {
                        DeadlineMode::Arrival
                    },
                    version: r.get(4)?,
                    serving_us: r.get::<_, Option<i64>>(5)?.map(|v| v as u64),
                })
            })?
            .collect()
        })
        .map_err(&e)?;
    // The newest run that served judges every task (a failed start does not).
    let Some(last) = runs
        .iter()
        .rev()
        .find(|r| r.serving_us.is_some())
        .or(runs.last())
    else {
        return Err(RecordError::Foreign {
            path: path.to_path_buf(),
            why: "no run recorded".into(),
        });
    };
    let mut acc = Accounting::new(last.deadline_us, last.deadline_mode);
    replay(&conn, path, &mut acc, None)?;
    let events = conn
        .prepare("SELECT run, at_us, name, fields FROM events ORDER BY seq")
        .and_then(|mut s| {
            s.query_map([], |r| {
                let fields: String = r.get(3)?;
                Ok(Event {
                    run: r.get(0)?,
                    at_us: r.get::<_, i64>(1)? as u64,
                    name: r.get(2)?,
                    fields: serde_json::from_str(&fields).unwrap_or(Value::String(fields)),
                })
            })?
            .collect()
        })
        .map_err(&e)?;
    Ok(Recorded {
        runs,
        report: acc.report(),
        events,
    })
}

impl Recorded {
    /// The report table, then the runs and how many events of each kind.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = self.report.table();
        for r in &self.runs {
            let n = self.events.iter().filter(|e| e.run == r.run).count();
            let _ = writeln!(
                s,
                "run {}: started at {} µs (Unix), Δ = {} ms, {n} events, edge {}{}",
                r.run,
                r.started_us,
                r.deadline_us / 1000,
                r.version,
                if r.serving_us.is_some() {
                    ""
                } else {
                    " (never served)"
                }
            );
        }
        let mut kinds: std::collections::BTreeMap<&str, usize> = Default::default();
        for e in &self.events {
            *kinds.entry(&e.name).or_default() += 1;
        }
        let list: Vec<String> = kinds.iter().map(|(k, n)| format!("{k} {n}")).collect();
        let _ = writeln!(s, "events: {}", list.join(", "));
        s
    }
}

#[cfg(test)]
mod tests;
