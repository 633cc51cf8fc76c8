use super::*;

/// A fresh path in the temp dir, removed (with its WAL files) on drop.
struct TempDb(PathBuf);

impl TempDb {
    fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("a2uav-record-{tag}-{}.db", std::process::id()));
        let me = Self(p);
        me.clean();
        me
    }

    fn clean(&self) {
        for suffix in ["", "-wal", "-shm", ".lock"] {
            let _ = std::fs::remove_file(format!("{}{suffix}", self.0.display()));
        }
    }
}

impl Drop for TempDb {
    fn drop(&mut self) {
        self.clean();
    }
}

fn outcome(uav: u32, id: u64, late: bool, pred: Option<u16>) -> Outcome {
    Outcome {
        origin_uav: uav,
        task_id: id,
        target_id: uav * 10,
        created_us: 1_000,
        arrival_us: if late { 500_000 } else { 60_000 },
        completion_us: 90_000,
        predicted: pred,
        ground_truth: Some(7),
    }
}

fn batch() -> Vec<Outcome> {
    vec![
        outcome(1, 0, false, Some(7)),
        outcome(1, 1, true, Some(7)),
        outcome(2, 0, false, Some(3)),
        outcome(2, 2, false, None),
    ]
}

const DELTA_US: u64 = 100_000;

#[test]
fn a_record_read_back_gives_the_live_report() {
    let db = TempDb::new("same");
    let mut live = Accounting::new(DELTA_US, DeadlineMode::Arrival);
    let mut r = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    let all = batch();
    let (a, b) = all.split_at(2);
    for part in [a, b] {
        r.tasks(part);
        for o in part {
            live.record(o);
        }
    }
    r.refusal(None);
    live.bad_connection();
    r.refusal(Some(Refusal::WrongOrigin));
    live.refused(Refusal::WrongOrigin);
    r.event("plan_pushed", &serde_json::json!({ "accepted": 4 }));
    r.event("report_snapshot", &serde_json::json!({ "big": true }));
    assert_eq!(r.failed_writes(), 0);
    drop(r);

    let got = read(&db.0).unwrap();
    assert_eq!(got.report, live.report());
    assert_eq!(got.report.overall.accomplished, 1);
    assert_eq!(got.report.sequences[&2].missing, 1);
    assert_eq!(got.report.refusals[&Refusal::WrongOrigin], 1);
    assert_eq!(got.report.bad_connections, 2);
    // Reports are derived from the record, so they are not recorded.
    let names: Vec<&str> = got.events.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(names, ["plan_pushed"]);
    assert_eq!(got.events[0].fields["accepted"], 4);
    assert_eq!(got.runs.len(), 1);
    assert!(
        got.table().contains("events: plan_pushed 1"),
        "{}",
        got.table()
    );
}

#[test]
fn a_restarted_edge_replays_the_earlier_runs_and_continues() {
    let db = TempDb::new("restart");
    let mut first = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    first.tasks(&batch());
    // As after `kill -9`: the connection is never closed (no checkpoint;
    // the WAL holds the data), and the dead process's lock is gone.
    let MissionRecord { conn, _lock, .. } = first;
    std::mem::forget(conn);
    drop(_lock);

    let mut second = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    assert_eq!(second.run(), 2);
    let mut acc = Accounting::new(DELTA_US, DeadlineMode::Arrival);
    assert_eq!(second.replay_into(&mut acc).unwrap(), 4);
    assert_eq!(acc.report().overall.delivered, 4);
    // The new run's own tasks are not replayed into it a second time.
    second.tasks(&[outcome(1, 2, false, Some(7))]);
    let mut again = Accounting::new(DELTA_US, DeadlineMode::Arrival);
    assert_eq!(second.replay_into(&mut again).unwrap(), 4);
    drop(second);

    let got = read(&db.0).unwrap();
    assert_eq!(got.runs.iter().map(|r| r.run).collect::<Vec<_>>(), [1, 2]);
    assert_eq!(got.report.overall.delivered, 5);
    assert_eq!(got.report.sequences[&1].highest_task_id, 2);
    assert_eq!(got.report.sequences[&1].missing, 0);
}

#[test]
fn the_newest_run_that_served_sets_the_deadline_of_a_read_back() {
    let db = TempDb::new("delta");
    let mut r = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    r.serving();
    r.tasks(&[outcome(1, 0, true, Some(7))]); // 499 ms: late at Δ = 100 ms
    drop(r);
    assert_eq!(read(&db.0).unwrap().report.overall.accomplished, 0);
    let mut r = MissionRecord::open(&db.0, 1_000_000, DeadlineMode::Arrival).unwrap();
    r.serving();
    drop(r);
    let got = read(&db.0).unwrap();
    assert_eq!(got.report.deadline_ms, 1000.0);
    assert_eq!(got.report.overall.accomplished, 1);
    // A start that never served (a bad model, a busy port) judges nothing.
    drop(MissionRecord::open(&db.0, 1_000, DeadlineMode::Arrival).unwrap());
    let got = read(&db.0).unwrap();
    assert_eq!(got.runs.len(), 3);
    assert_eq!(got.report.deadline_ms, 1000.0);
    assert!(got.table().contains("(never served)"), "{}", got.table());
}

#[test]
fn a_second_edge_on_the_same_record_is_refused() {
    let db = TempDb::new("busy");
    let first = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    let e = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap_err();
    assert!(matches!(e, RecordError::Busy { .. }), "{e}");
    assert!(e.to_string().contains("another edge is recording"), "{e}");
    // Reading while it records is fine; the refused open added no run.
    assert_eq!(read(&db.0).unwrap().runs.len(), 1);
    drop(first);
    let again = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    assert_eq!(again.run(), 2);
}

#[test]
fn a_failing_write_is_counted_and_the_edge_goes_on() {
    let db = TempDb::new("full");
    let mut r = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    r.tasks(&batch()[..1]);
    r.break_writes();
    r.tasks(&batch()[1..]);
    r.refusal(None);
    r.event("plan", &serde_json::json!({}));
    assert_eq!(r.failed_writes(), 3);
    // The first failure is announced once (by the serving loop, unlocked).
    assert_eq!(r.take_announcement(), Some(1));
    assert_eq!(r.take_announcement(), None);
    drop(r);
    let got = read(&db.0).unwrap();
    assert_eq!(
        got.report.overall.delivered, 1,
        "the batch before the failure is there"
    );
    assert_eq!(got.report.bad_connections, 0);
}

#[test]
fn events_emitted_while_recording_land_in_the_record() {
    let db = TempDb::new("sink");
    let r = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap();
    let shared = Arc::new(Mutex::new(r));
    MissionRecord::record_events(&shared);
    a2uav_common::events::emit("record_sink_test", serde_json::json!({ "uav": 3 }));
    stop_recording_events();
    a2uav_common::events::emit("record_sink_test", serde_json::json!({ "uav": 4 }));
    drop(shared);
    let got = read(&db.0).unwrap();
    let mine: Vec<&Event> = got
        .events
        .iter()
        .filter(|e| e.name == "record_sink_test")
        .collect();
    assert_eq!(mine.len(), 1, "{mine:?}");
    assert_eq!(mine[0].fields["uav"], 3);
}

#[test]
fn a_file_that_is_not_a_database_is_refused_and_left_alone() {
    let db = TempDb::new("garbage");
    let text = "this is a mission TOML, not a record\n".repeat(200);
    std::fs::write(&db.0, &text).unwrap();
    let e = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap_err();
    assert!(
        matches!(&e, RecordError::Foreign { why, .. } if why == "not an SQLite database"),
        "{e}"
    );
    assert!(e.to_string().contains(&db.0.display().to_string()), "{e}");
    assert!(matches!(read(&db.0), Err(RecordError::Foreign { .. })));
    assert_eq!(std::fs::read_to_string(&db.0).unwrap(), text);
    assert!(
        !std::path::Path::new(&format!("{}.lock", db.0.display())).exists(),
        "nothing put beside it"
    );
}

#[test]
fn another_programs_database_is_refused_and_left_alone() {
    let db = TempDb::new("foreign");
    let c = Connection::open(&db.0).unwrap();
    c.execute_batch("CREATE TABLE photos (id INTEGER); INSERT INTO photos VALUES (1);")
        .unwrap();
    drop(c);
    let e = MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap_err();
    assert!(
        matches!(&e, RecordError::Foreign { why, .. } if why.contains("without a `meta` table") && why.contains("photos")),
        "{e}"
    );
    let c = Connection::open(&db.0).unwrap();
    let tables: i64 = c
        .query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))
        .unwrap();
    assert_eq!(tables, 1, "nothing was added");
    // A `meta` table of someone else's is not ours either.
    c.execute_batch("CREATE TABLE meta (key TEXT, value TEXT);")
        .unwrap();
    drop(c);
    let e = read(&db.0).unwrap_err();
    assert!(e.to_string().contains("kind = a2uav-mission-record"), "{e}");
}

#[test]
fn a_record_of_another_schema_version_is_refused() {
    let db = TempDb::new("version");
    drop(MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap());
    let c = Connection::open(&db.0).unwrap();
    c.execute(
        "UPDATE meta SET value = '99' WHERE key = 'schema_version'",
        [],
    )
    .unwrap();
    drop(c);
    for e in [
        MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap_err(),
        read(&db.0).unwrap_err(),
    ] {
        assert!(matches!(e, RecordError::Version { found: 99, .. }), "{e}");
    }
    // The refused open started no run.
    let c = Connection::open(&db.0).unwrap();
    let runs: i64 = c
        .query_row("SELECT count(*) FROM runs", [], |r| r.get(0))
        .unwrap();
    assert_eq!(runs, 1);
}

#[test]
fn reading_a_missing_record_says_so_and_creates_nothing() {
    let db = TempDb::new("missing");
    assert!(matches!(read(&db.0), Err(RecordError::Missing { .. })));
    assert!(!db.0.exists());
}

#[test]
fn an_unknown_refusal_reason_in_the_record_is_an_error_not_a_guess() {
    let db = TempDb::new("reason");
    drop(MissionRecord::open(&db.0, DELTA_US, DeadlineMode::Arrival).unwrap());
    let c = Connection::open(&db.0).unwrap();
    c.execute(
        "INSERT INTO refusals (run, at_us, reason) VALUES (1, 0, 'gremlins')",
        [],
    )
    .unwrap();
    drop(c);
    let e = read(&db.0).unwrap_err();
    assert!(e.to_string().contains("gremlins"), "{e}");
}
