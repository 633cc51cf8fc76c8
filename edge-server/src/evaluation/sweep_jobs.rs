//! A sweep's runs as independent job files, for engines that spread work
//! over cores and hosts: GNU parallel (`--sshlogin` for several hosts) or a
//! Slurm job array (`deploy/slurm/evaluate-array.sh`).
//!
//! `evaluate --sweep X … --write-jobs DIR` writes, instead of running:
//! - `q-<sha256>.json`: the Q table, once, named by its content;
//! - one `<sweep>-<planner>-s<seed>-<key>.job.json` per run (instance, seed,
//!   planner, every option that changes its result, the Q table's file),
//!   named by a hash of its own content, so writing the jobs twice gives
//!   the same files and two different runs never share a name;
//! - `jobs.txt`: the job files' absolute paths, one per line, for
//!   `parallel … :::: jobs.txt` or `sed -n "${SLURM_ARRAY_TASK_ID}p"`.
//!
//! `evaluate --job FILE` runs one job ([`run_job`]) through the same
//! [`sweeps::run_one`] as a local sweep (with its cache under `DIR/cache`)
//! and writes `FILE` with `.result.json` in place of `.job.json`,
//! atomically, stamped with the SHA-256 of the program and of the ns-3
//! scenario program that made it; a job whose result carries this host's
//! stamps is not run again (another build's is). A run that fails writes
//! `.error.json` instead. The ns-3 program is the executing host's own
//! (`--ns3`, else the default). `evaluate --collect DIR` ([`collect`])
//! reads the result of every job named in `DIR/jobs.txt` (by file name,
//! under `DIR`, so the directory may be moved or copied back from a
//! cluster), refuses while any has neither result nor error (saying how
//! many and how to run them) and while the results mix builds, and hands
//! them to the same aggregation, figures and paired statistics as a local
//! sweep, with the errors reported after.
//!
//! The job files need a file system that every host sees at the same path
//! (as on a Slurm cluster); GNU parallel's `--transferfile`/`--return` can
//! stand in for one.

use std::path::{Path, PathBuf};

use a2uav_common::planning::qtable::QTable;
use serde::{Deserialize, Serialize};

use crate::evaluation::evaluate::NetParams;
use crate::evaluation::sweeps::{self, Geometry, Instance, RunResult, SweepOptions, sha256_hex};
use crate::planner::PlannerKind;
use crate::planner::milp::MilpOptions;

/// Bumped whenever a job file's meaning changes.
pub const JOB_SCHEMA: u32 = 1;

const JOBS_LIST: &str = "jobs.txt";

/// One run, as written to its job file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    pub schema: u32,
    /// The run cache's schema and the MILP's settings of the program that
    /// wrote the job: a program that would run it differently refuses it.
    pub run_schema: u32,
    pub milp: String,
    pub instance: Instance,
    pub seed: u64,
    pub planner: String,
    /// The Q table's file, next to the job file.
    pub qtable: String,
    pub tasks_per_target: usize,
    pub opt_time_limit_s: f64,
    pub net: NetParams,
    pub link_bytes_per_s: f64,
    pub point_area_m: f64,
    pub folds: usize,
    pub geometry: Geometry,
}

fn write_atomic(path: &Path, text: &str) -> Result<(), String> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// Writes the sweep's job files into `dir`; returns their paths.
pub fn write_jobs(
    sweep: &str,
    q: &QTable,
    o: &SweepOptions,
    dir: &Path,
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let dir = dir
        .canonicalize()
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    let q_text = q.to_json();
    let q_name = format!("q-{}.json", &sha256_hex(q_text.as_bytes())[..24]);
    write_atomic(&dir.join(&q_name), &q_text)?;
    let mut paths = Vec::new();
    for (instance, seed, kind) in sweeps::runs(sweep, q, o)? {
        let job = Job {
            schema: JOB_SCHEMA,
            run_schema: sweeps::RUN_SCHEMA,
            milp: format!("{:?}", milp_for(o.milp.time_limit.as_secs_f64())),
            instance,
            seed,
            planner: kind.name().to_string(),
            qtable: q_name.clone(),
            tasks_per_target: o.tasks_per_target,
            opt_time_limit_s: o.milp.time_limit.as_secs_f64(),
            net: o.net.clone(),
            link_bytes_per_s: o.link_bytes_per_s,
            point_area_m: o.point_area_m,
            folds: o.folds,
            geometry: o.geometry,
        };
        let text = serde_json::to_string_pretty(&job).map_err(|e| e.to_string())?;
        let key = &sha256_hex(text.as_bytes())[..16];
        let path = dir.join(format!("{sweep}-{}-s{seed}-{key}.job.json", kind.name()));
        write_atomic(&path, &text)?;
        paths.push(path);
    }
    let list: String = paths.iter().map(|p| format!("{}\n", p.display())).collect();
    write_atomic(&dir.join(JOBS_LIST), &list)?;
    Ok(paths)
}

/// The MILP settings a job runs with (the command line sets only the time limit).
fn milp_for(time_limit_s: f64) -> MilpOptions {
    MilpOptions {
        time_limit: std::time::Duration::from_secs_f64(time_limit_s),
        ..Default::default()
    }
}

/// A job's result with the builds that made it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    pub code_sha256: String,
    pub ns3_sha256: String,
    pub run: RunResult,
}

fn stamps(ns3: &Path) -> (String, String) {
    (
        sweeps::file_sha256(&std::env::current_exe().unwrap_or_default()),
        sweeps::ns3_sha256(ns3),
    )
}

/// Where a job's error goes when its run failed.
pub fn error_path(job: &Path) -> PathBuf {
    let r = result_path(job);
    let name = r
        .file_name()
        .map(|n| n.to_string_lossy().replace(".result.json", ".error.json"))
        .unwrap_or_default();
    r.with_file_name(name)
}

/// Where a job's result goes.
pub fn result_path(job: &Path) -> PathBuf {
    let name = job
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let stem = name.strip_suffix(".job.json").unwrap_or(&name);
    job.with_file_name(format!("{stem}.result.json"))
}

fn read_job(path: &Path) -> Result<Job, String> {
    if !path.to_string_lossy().ends_with(".job.json") {
        return Err(format!(
            "{}: not a job file (expected a name ending in .job.json, from --write-jobs)",
            path.display()
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let job: Job = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a valid job file: {e}", path.display()))?;
    if job.schema != JOB_SCHEMA || job.run_schema != sweeps::RUN_SCHEMA {
        return Err(format!(
            "{}: job schema {}/{}, this program runs {JOB_SCHEMA}/{}; write the jobs again",
            path.display(),
            job.schema,
            job.run_schema,
            sweeps::RUN_SCHEMA
        ));
    }
    let here = format!("{:?}", milp_for(job.opt_time_limit_s));
    if job.milp != here {
        return Err(format!(
            "{}: written for other MILP settings ({}) than this program's ({here}); write the jobs again",
            path.display(),
            job.milp
        ));
    }
    Ok(job)
}

/// Runs one job file with the ns-3 program `ns3`; returns its result's path.
pub fn run_job(path: &Path, ns3: &Path) -> Result<PathBuf, String> {
    let out = result_path(path);
    let (code, ns3_sha) = stamps(ns3);
    if let Ok(text) = std::fs::read_to_string(&out) {
        if serde_json::from_str::<JobResult>(&text)
            .is_ok_and(|r| r.code_sha256 == code && r.ns3_sha256 == ns3_sha)
        {
            return Ok(out);
        }
    }
    let job = read_job(path)?;
    let _ = std::fs::remove_file(error_path(path));
    match run_read_job(path, &job, ns3) {
        Ok(run) => {
            let r = JobResult {
                code_sha256: code,
                ns3_sha256: ns3_sha,
                run,
            };
            write_atomic(&out, &serde_json::to_string(&r).map_err(|e| e.to_string())?)?;
            Ok(out)
        }
        Err(e) => {
            // Recorded, so `--collect` can report it instead of waiting for it.
            let _ = write_atomic(
                &error_path(path),
                &serde_json::to_string(&e).unwrap_or_default(),
            );
            Err(e)
        }
    }
}

fn run_read_job(path: &Path, job: &Job, ns3: &Path) -> Result<RunResult, String> {
    let kind = <PlannerKind as clap::ValueEnum>::from_str(&job.planner, false).map_err(|_| {
        format!(
            "{}: `planner`: unknown planner {:?}",
            path.display(),
            job.planner
        )
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let q_path = dir.join(&job.qtable);
    let q_text =
        std::fs::read_to_string(&q_path).map_err(|e| format!("{}: {e}", q_path.display()))?;
    if !job.qtable.contains(&sha256_hex(q_text.as_bytes())[..24]) {
        return Err(format!(
            "{}: its content does not match its name (changed after --write-jobs?)",
            q_path.display()
        ));
    }
    let q = QTable::from_json(&q_text).map_err(|e| format!("{}: {e}", q_path.display()))?;
    if job.instance.sweep != "f" && !ns3.exists() {
        return Err(format!(
            "{}: the ns-3 scenario program is missing on this host; run deploy/setup.sh (or pass --ns3)",
            ns3.display()
        ));
    }
    let o = SweepOptions {
        seeds: job.seed,
        tasks_per_target: job.tasks_per_target,
        planners: vec![kind],
        opt_max_uavs: usize::MAX,
        milp: milp_for(job.opt_time_limit_s),
        net: job.net.clone(),
        ns3: ns3.to_path_buf(),
        out: dir.to_path_buf(),
        point: (job.instance.uavs, job.instance.targets, String::new()),
        point_area_m: job.point_area_m,
        link_bytes_per_s: job.link_bytes_per_s,
        folds: job.folds,
        geometry: job.geometry,
    };
    sweeps::run_one(&job.instance, job.seed, kind, &q, &o)
}

/// What `--collect` found: the sweep, its results, and the runs that failed.
#[derive(Clone, Debug)]
pub struct Collected {
    pub sweep: String,
    pub results: Vec<RunResult>,
    pub errors: Vec<String>,
}

/// Every job's result in `dir` (in `jobs.txt`'s order; see the module doc).
pub fn collect(dir: &Path) -> Result<Collected, String> {
    let list = dir.join(JOBS_LIST);
    let text = std::fs::read_to_string(&list).map_err(|e| {
        format!(
            "{}: {e} (write the jobs first: evaluate --sweep X --write-jobs {})",
            list.display(),
            dir.display()
        )
    })?;
    // By file name under `dir`: the list's absolute paths may be another host's.
    let jobs: Vec<PathBuf> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| Path::new(l.trim()).file_name().map(|n| dir.join(n)))
        .collect();
    if jobs.is_empty() {
        return Err(format!("{}: no jobs listed", list.display()));
    }
    let mut results: Vec<JobResult> = Vec::new();
    let mut errors = Vec::new();
    let mut missing = 0;
    for j in &jobs {
        let (rp, ep) = (result_path(j), error_path(j));
        if let Ok(t) = std::fs::read_to_string(&rp) {
            results.push(
                serde_json::from_str::<JobResult>(&t)
                    .map_err(|e| format!("{}: not a job result: {e}", rp.display()))?,
            );
        } else if let Ok(t) = std::fs::read_to_string(&ep) {
            let e: String = serde_json::from_str(&t).unwrap_or(t);
            errors.push(format!("{}: {e}", j.display()));
        } else {
            missing += 1;
        }
    }
    if missing > 0 {
        return Err(format!(
            "{missing} of {} jobs in {} have no result yet; run them first, e.g. \
             parallel a2uav-edge evaluate --job {{}} :::: {}",
            jobs.len(),
            dir.display(),
            list.display()
        ));
    }
    if results.is_empty() {
        return Err(format!(
            "every one of the {} jobs in {} failed; the first: {}",
            jobs.len(),
            dir.display(),
            errors.first().map_or("", String::as_str)
        ));
    }
    let builds: std::collections::BTreeSet<(&str, &str)> = results
        .iter()
        .map(|r| (r.code_sha256.as_str(), r.ns3_sha256.as_str()))
        .collect();
    if builds.len() > 1 {
        return Err(format!(
            "{}: the results come from {} different builds of a2uav-edge or the ns-3 program; \
             run every job with one build (delete the results and run them again)",
            dir.display(),
            builds.len()
        ));
    }
    let sweeps: std::collections::BTreeSet<&str> = results
        .iter()
        .map(|r| r.run.instance.sweep.as_str())
        .collect();
    if sweeps.len() > 1 {
        return Err(format!(
            "{}: jobs of several sweeps ({sweeps:?}); write each sweep's jobs to its own directory",
            dir.display()
        ));
    }
    let sweep = results
        .first()
        .map(|r| r.run.instance.sweep.clone())
        .unwrap_or_default();
    Ok(Collected {
        sweep,
        results: results.into_iter().map(|r| r.run).collect(),
        errors,
    })
}

#[cfg(test)]
mod tests;
