use super::*;

/// A fresh directory in the temp dir, removed on drop.
struct Dir(PathBuf);

impl Dir {
    fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("a2uav-jobs-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Sweep `f` (planner time only, no ns-3) with one fast planner.
fn opts(dir: &Path) -> SweepOptions {
    SweepOptions {
        seeds: 2,
        tasks_per_target: 10,
        planners: vec![PlannerKind::StbaH, PlannerKind::StbaL],
        opt_max_uavs: 12,
        milp: MilpOptions::default(),
        net: NetParams::default(),
        ns3: PathBuf::from("/nonexistent/ns3"),
        out: dir.to_path_buf(),
        point: (5, 2, String::new()),
        point_area_m: 500.0,
        link_bytes_per_s: 1e6,
        folds: 1,
        geometry: Geometry::Paper,
    }
}

fn q() -> QTable {
    QTable::synthetic(&[("maritime", 0.9)])
}

#[test]
fn jobs_are_named_by_their_content_and_listed_once_each() {
    let d = Dir::new("names");
    let o = opts(&d.0);
    let runs = sweeps::runs("f", &q(), &o).unwrap();
    let a = write_jobs("f", &q(), &o, &d.0).unwrap();
    assert_eq!(a.len(), runs.len());
    let names: std::collections::BTreeSet<_> = a.iter().map(|p| p.file_name()).collect();
    assert_eq!(names.len(), a.len(), "two runs share a name");
    // Writing again gives the very same files.
    let b = write_jobs("f", &q(), &o, &d.0).unwrap();
    assert_eq!(a, b);
    let listed: Vec<PathBuf> = std::fs::read_to_string(d.0.join("jobs.txt"))
        .unwrap()
        .lines()
        .map(PathBuf::from)
        .collect();
    assert_eq!(listed, a);
    // Another option is another job.
    let o2 = SweepOptions {
        link_bytes_per_s: 2e6,
        ..opts(&d.0)
    };
    let c = write_jobs("f", &q(), &o2, &d.0).unwrap();
    assert!(c.iter().all(|p| !a.contains(p)), "{c:?}");
}

#[test]
fn jobs_run_one_by_one_collect_to_the_sweeps_runs() {
    let d = Dir::new("run");
    let o = opts(&d.0);
    let jobs = write_jobs("f", &q(), &o, &d.0).unwrap();
    // Nothing run yet: collect refuses and says how to run them.
    let e = collect(&d.0).unwrap_err();
    assert!(
        e.contains(&format!("{} of {} jobs", jobs.len(), jobs.len())) && e.contains("--job"),
        "{e}"
    );
    for j in &jobs[1..] {
        run_job(j, &o.ns3).unwrap();
    }
    let e = collect(&d.0).unwrap_err();
    assert!(e.contains(&format!("1 of {} jobs", jobs.len())), "{e}");
    let out = run_job(&jobs[0], &o.ns3).unwrap();
    assert_eq!(out, result_path(&jobs[0]));
    assert!(out.to_string_lossy().ends_with(".result.json"));
    let Collected {
        sweep,
        results,
        errors,
    } = collect(&d.0).unwrap();
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(sweep, "f");
    let mut got: Vec<(String, u64, String)> = results
        .iter()
        .map(|r| (r.instance.label.clone(), r.seed, r.planner.clone()))
        .collect();
    let mut want: Vec<(String, u64, String)> = sweeps::runs("f", &q(), &o)
        .unwrap()
        .into_iter()
        .map(|(i, s, k)| (i.label, s, k.name().to_string()))
        .collect();
    got.sort();
    want.sort();
    assert_eq!(got, want);
    // A job with a result is not run again: a now broken Q table is not read.
    let q_file = d.0.join(read_job(&jobs[0]).unwrap().qtable);
    std::fs::write(&q_file, "{}").unwrap();
    assert_eq!(run_job(&jobs[0], &o.ns3).unwrap(), out);
    // Without its result it runs, fails on the broken table, and the
    // failure is recorded for --collect instead of a missing result.
    std::fs::remove_file(&out).unwrap();
    let e = run_job(&jobs[0], &o.ns3).unwrap_err();
    assert!(e.contains("does not match its name"), "{e}");
    assert!(error_path(&jobs[0]).exists());
    let c = collect(&d.0).unwrap();
    assert_eq!(c.results.len(), jobs.len() - 1);
    assert_eq!(c.errors.len(), 1);
    assert!(
        c.errors[0].contains("does not match its name"),
        "{:?}",
        c.errors
    );
}

#[test]
fn a_result_of_another_build_is_run_again_and_never_mixed_in() {
    let d = Dir::new("builds");
    let o = opts(&d.0);
    let jobs = write_jobs("f", &q(), &o, &d.0).unwrap();
    for j in &jobs {
        run_job(j, &o.ns3).unwrap();
    }
    let out = result_path(&jobs[0]);
    let mut r: JobResult = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let mine = r.code_sha256.clone();
    r.code_sha256 = "another build".into();
    std::fs::write(&out, serde_json::to_string(&r).unwrap()).unwrap();
    let e = collect(&d.0).unwrap_err();
    assert!(e.contains("2 different builds"), "{e}");
    run_job(&jobs[0], &o.ns3).unwrap();
    let again: JobResult = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(again.code_sha256, mine, "run again by this build");
    collect(&d.0).unwrap();
}

#[test]
fn a_job_directory_moved_elsewhere_still_collects() {
    let d = Dir::new("moved");
    let o = opts(&d.0);
    for j in write_jobs("f", &q(), &o, &d.0).unwrap() {
        run_job(&j, &o.ns3).unwrap();
    }
    let moved = Dir(d.0.with_extension("moved"));
    let _ = std::fs::remove_dir_all(&moved.0);
    std::fs::rename(&d.0, &moved.0).unwrap();
    let c = collect(&moved.0).unwrap();
    assert!(!c.results.is_empty());
}

#[test]
fn bad_job_files_are_refused_with_the_reason() {
    let d = Dir::new("bad");
    let o = opts(&d.0);
    let jobs = write_jobs("f", &q(), &o, &d.0).unwrap();
    let job = read_job(&jobs[0]).unwrap();
    let write = |name: &str, j: &Job| {
        let p = d.0.join(name);
        std::fs::write(&p, serde_json::to_string(j).unwrap()).unwrap();
        p
    };
    let e = run_job(&write("x.json", &job), &o.ns3).unwrap_err();
    assert!(e.contains("not a job file"), "{e}");
    let old = Job {
        schema: JOB_SCHEMA + 1,
        ..job.clone()
    };
    let e = run_job(&write("old.job.json", &old), &o.ns3).unwrap_err();
    assert!(e.contains("job schema"), "{e}");
    let other_milp = Job {
        milp: "MilpOptions { other }".into(),
        ..job.clone()
    };
    let e = run_job(&write("milp.job.json", &other_milp), &o.ns3).unwrap_err();
    assert!(e.contains("other MILP settings"), "{e}");
    let odd = Job {
        planner: "magic".into(),
        ..job.clone()
    };
    let e = run_job(&write("odd.job.json", &odd), &o.ns3).unwrap_err();
    assert!(e.contains("unknown planner \"magic\""), "{e}");
    let p = d.0.join("garbage.job.json");
    std::fs::write(&p, "{\"schema\": 1, \"surprise\": true}").unwrap();
    let e = run_job(&p, &o.ns3).unwrap_err();
    assert!(e.contains("not a valid job file"), "{e}");
    // A scored sweep needs ns-3 on the host that runs it.
    let scored = Job {
        instance: Instance {
            sweep: "point".into(),
            ..job.instance.clone()
        },
        ..job
    };
    let e = run_job(&write("scored.job.json", &scored), &o.ns3).unwrap_err();
    assert!(e.contains("ns-3 scenario program is missing"), "{e}");
}

#[test]
fn collect_needs_a_job_list_and_one_sweep() {
    let d = Dir::new("collect");
    let e = collect(&d.0).unwrap_err();
    assert!(e.contains("--write-jobs"), "{e}");
    let o = opts(&d.0);
    let jobs = write_jobs("f", &q(), &o, &d.0).unwrap();
    for j in &jobs {
        run_job(j, &o.ns3).unwrap();
    }
    // A result of another sweep in the same list.
    let mut r: JobResult =
        serde_json::from_str(&std::fs::read_to_string(result_path(&jobs[0])).unwrap()).unwrap();
    r.run.instance.sweep = "e".into();
    std::fs::write(result_path(&jobs[0]), serde_json::to_string(&r).unwrap()).unwrap();
    let e = collect(&d.0).unwrap_err();
    assert!(e.contains("several sweeps"), "{e}");
    // Every job failed: said so, with the first error, instead of an empty sweep.
    for j in &jobs {
        std::fs::remove_file(result_path(j)).unwrap();
        std::fs::write(error_path(j), "\"planner exploded\"").unwrap();
    }
    let e = collect(&d.0).unwrap_err();
    assert!(
        e.contains("every one of the") && e.contains("planner exploded"),
        "{e}"
    );
}
