//! `a2uav-edge evaluate`: the paper's experiments with ns-3, and the link-rate calibration.

use std::path::PathBuf;

use anyhow::Context;

use super::*;

#[derive(clap::Args, Debug)]
pub(crate) struct EvalArgs {
    /// Which figure: a (scenarios), b (deadline), c (UAVs), d (channel error),
    /// e (targets), f (planner time), g (a relay fails: no repair, local
    /// repair, full re-plan), point (one instance: --uavs, --targets),
    /// chain (the link-rate calibration: what an n-hop relay chain carries).
    #[arg(long, default_value = "point")]
    pub(crate) sweep: String,
    /// The Q table with per-image records (from `analyze`; not needed for `chain`).
    #[arg(long, env = "A2UAV_QTABLE")]
    pub(crate) qtable: Option<PathBuf>,
    /// `chain`: hop counts to measure (comma-separated).
    #[arg(long, default_value = "1,2,3,4,6", value_delimiter = ',')]
    pub(crate) chain_hops: Vec<usize>,
    /// Seeds per instance (confidence intervals are over seeds).
    #[arg(long, default_value_t = 5)]
    pub(crate) seeds: u64,
    /// Tasks per target (the paper: 500).
    #[arg(long, default_value_t = 500)]
    pub(crate) tasks: usize,
    /// Planners (repeatable; default: greedy, greedy-archive, opt, stba-h, stba-m, stba-l).
    #[arg(long = "planner", value_enum)]
    pub(crate) planners: Vec<a2uav_edge::planner::PlannerKind>,
    /// Run Opt only on instances with at most this many UAVs.
    #[arg(long, default_value_t = 12)]
    pub(crate) opt_max_uavs: usize,
    /// Opt: solver time limit in seconds.
    #[arg(long, default_value_t = 30.0)]
    pub(crate) opt_time_limit: f64,
    /// Channel error ψ (sweep d sets its own).
    #[arg(long, default_value_t = 0.0)]
    pub(crate) psi: f64,
    /// TCP per hop (the testbed) or end to end.
    #[arg(long, default_value = "per-hop", value_parser = ["per-hop", "end-to-end"])]
    pub(crate) tcp: String,
    /// The scenario program (default: $A2UAV_HOME/ns3/a2uav-scenario, built by deploy/setup.sh).
    #[arg(long)]
    pub(crate) ns3: Option<PathBuf>,
    /// CSV, plots and the run cache go here.
    #[arg(long, default_value = "out/eval")]
    pub(crate) out: PathBuf,
    /// `point`: UAVs.
    #[arg(long, default_value_t = 5)]
    pub(crate) uavs: usize,
    /// `point`: targets.
    #[arg(long, default_value_t = 2)]
    pub(crate) targets: usize,
    /// `point`: side of the square area in metres (the paper: 500).
    #[arg(long, default_value_t = 500.0)]
    pub(crate) area: f64,
    /// `point`: every target's scenario (default: round robin over the Q table's).
    #[arg(long)]
    pub(crate) scenario: Option<String>,
    /// Parallel runs (default: every core).
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// Link rate the planners assume, bytes/s (default: below what a
    /// simulated 802.11n MCS 7 chain with RTS/CTS carries at 6 hops, 1.20
    /// MB/s, and at 4 hops, 1.60 MB/s; `evaluate --sweep chain` measures it:
    /// docs/evaluation.md, "Calibrating").
    #[arg(long, default_value_t = 1.0e6)]
    pub(crate) link_bytes_per_s: f64,
    /// Turn RTS/CTS off in the simulation (hidden relays then collide).
    #[arg(long)]
    pub(crate) no_rts_cts: bool,
    /// Simulate the UAVs' uplinks without the agents' hopeless drop and
    /// socket bound: a task is dropped only once Δ has passed before its
    /// send began, and the socket buffers up to 1 MiB (the queue stays
    /// earliest deadline first; to measure what the two rules are worth,
    /// by default the simulation applies them).
    #[arg(long)]
    pub(crate) no_hopeless_drop: bool,
    /// Cross-fitting folds: seed s plans with the Q table of the images
    /// outside fold s mod K and draws its tasks from fold s mod K, so no
    /// image is both learned and scored (docs/evaluation.md). 1 = the old
    /// overlap, for comparison only.
    #[arg(long, default_value_t = 2)]
    pub(crate) folds: usize,
    /// Target placement: `paper` (uniform over the area) or `reachable`
    /// (within r_com × ⌊UAVs / targets⌋ of σ, at least r_com: each target
    /// within reach of its whole-UAV share of the fleet).
    #[arg(long, value_enum, default_value = "paper")]
    pub(crate) geometry: a2uav_edge::evaluation::sweeps::Geometry,
    /// Write the sweep's runs as job files into DIR instead of running
    /// them (for GNU parallel or a Slurm array; docs/evaluation.md).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["job", "collect"])]
    pub(crate) write_jobs: Option<PathBuf>,
    /// Run one job file from --write-jobs and write its result next to it.
    #[arg(long, value_name = "FILE", conflicts_with = "collect")]
    pub(crate) job: Option<PathBuf>,
    /// Aggregate the results of the jobs in DIR (CSV, figures and paired
    /// statistics into --out, as a local sweep).
    #[arg(long, value_name = "DIR")]
    pub(crate) collect: Option<PathBuf>,
    /// Redraw --sweep's figures from OUT/SWEEP.csv, simulating nothing
    /// (the run cache is keyed on the program, so a new build would
    /// simulate everything again to redraw a figure).
    #[arg(long, conflicts_with_all = ["write_jobs", "job", "collect"])]
    pub(crate) replot: bool,
}

impl EvalArgs {
    /// The simulated network the flags describe.
    fn net_params(&self) -> a2uav_edge::evaluation::evaluate::NetParams {
        a2uav_edge::evaluation::evaluate::NetParams {
            psi: self.psi,
            tcp: self.tcp.clone(),
            rts_cts: !self.no_rts_cts,
            hopeless_drop: !self.no_hopeless_drop,
            notsent_lowat_bytes: if self.no_hopeless_drop {
                0
            } else {
                a2uav_edge::evaluation::evaluate::NOTSENT_LOWAT
            },
            ..Default::default()
        }
    }

    /// Opt's settings (the command line sets the time limit).
    fn milp_options(&self) -> a2uav_edge::planner::milp::MilpOptions {
        a2uav_edge::planner::milp::MilpOptions {
            time_limit: std::time::Duration::from_secs_f64(self.opt_time_limit),
            ..Default::default()
        }
    }
}

/// `evaluate --sweep chain`: the link-rate calibration table.
pub(crate) fn chain_command(a: &EvalArgs) -> anyhow::Result<()> {
    let ns3 = a
        .ns3
        .clone()
        .unwrap_or_else(a2uav_edge::evaluation::evaluate::default_ns3_binary);
    anyhow::ensure!(
        ns3.exists(),
        "{}: the ns-3 scenario program is missing; run deploy/setup.sh (or pass --ns3)",
        ns3.display()
    );
    anyhow::ensure!(
        !a.chain_hops.is_empty() && a.chain_hops.iter().all(|&h| (1..=20).contains(&h)),
        "--chain-hops: expected hop counts in 1..=20, got {:?}",
        a.chain_hops
    );
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}", a.out.display()))?;
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{spinner} chains [{bar:40}] {pos}/{len}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let points = a2uav_edge::evaluation::calibrate::run_chains(
        &ns3,
        &a.out.join("cache"),
        &a.chain_hops,
        16.0,
        &|done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )
    .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    let csv = a.out.join("chain.csv");
    std::fs::write(&csv, a2uav_edge::evaluation::calibrate::to_csv(&points))
        .with_context(|| format!("{}", csv.display()))?;
    println!("wrote {}", csv.display());
    println!(
        "goodput of one {} kB stream offered at {} MB/s over an n-hop chain ({} m hops):",
        a2uav_edge::evaluation::calibrate::TASK_BYTES / 1000,
        f64::from(a2uav_edge::evaluation::calibrate::TASK_BYTES)
            * a2uav_edge::evaluation::calibrate::FPS
            / 1e6,
        a2uav_edge::evaluation::calibrate::SPACING_M
    );
    print!(
        "{}",
        a2uav_edge::evaluation::calibrate::to_markdown(&points)
    );
    Ok(())
}

pub(crate) fn evaluate_command(a: EvalArgs) -> anyhow::Result<()> {
    use a2uav_edge::evaluation::sweeps::{SweepOptions, run_sweep};
    use a2uav_edge::planner::PlannerKind;
    if a.replot {
        anyhow::ensure!(
            !matches!(a.sweep.as_str(), "g" | "chain"),
            "--replot redraws sweeps a-f and point from their CSV; sweep {} draws its figure from its runs (run it again)",
            a.sweep
        );
        let csv = a.out.join(format!("{}.csv", a.sweep));
        let text = std::fs::read_to_string(&csv).with_context(|| {
            format!(
                "{}: no CSV of sweep {} to redraw; run the sweep first",
                csv.display(),
                a.sweep
            )
        })?;
        let rows = a2uav_edge::evaluation::sweeps::from_csv(&text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", csv.display()))?;
        return figures(&a.out, &a.sweep, &rows);
    }
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()?;
    }
    anyhow::ensure!(
        a.seeds > 0 && a.tasks > 0,
        "--seeds and --tasks: expected at least 1"
    );
    anyhow::ensure!((0.0..1.0).contains(&a.psi), "--psi: expected 0 <= ψ < 1");
    anyhow::ensure!(a.link_bytes_per_s > 0.0, "--link-bytes-per-s: expected > 0");
    anyhow::ensure!(a.area >= 10.0, "--area: expected at least 10 m");
    anyhow::ensure!(a.folds >= 1, "--folds: expected at least 1");
    let ns3 = a
        .ns3
        .clone()
        .unwrap_or_else(a2uav_edge::evaluation::evaluate::default_ns3_binary);
    if let Some(job) = &a.job {
        let out =
            a2uav_edge::evaluation::sweep_jobs::run_job(job, &ns3).map_err(anyhow::Error::msg)?;
        println!("wrote {}", out.display());
        return Ok(());
    }
    if let Some(dir) = &a.collect {
        let c = a2uav_edge::evaluation::sweep_jobs::collect(dir).map_err(anyhow::Error::msg)?;
        println!(
            "collected {} runs of sweep {} from {} ({} failed)",
            c.results.len(),
            c.sweep,
            dir.display(),
            c.errors.len()
        );
        std::fs::create_dir_all(&a.out).with_context(|| format!("{}", a.out.display()))?;
        // The pool sizes, written beside the jobs, go beside the results.
        let folds = format!("{}-folds.json", c.sweep);
        if dir.join(&folds).exists() {
            std::fs::copy(dir.join(&folds), a.out.join(&folds))
                .with_context(|| format!("{}", a.out.join(&folds).display()))?;
        }
        return publish(&a.out, &c.sweep, &c.results, &c.errors);
    }
    if a.sweep == "chain" {
        anyhow::ensure!(
            a.write_jobs.is_none(),
            "--write-jobs: the chain calibration runs here only"
        );
        return chain_command(&a);
    }
    let qtable = a
        .qtable
        .clone()
        .ok_or_else(|| anyhow::anyhow!("--qtable: the Q table from `analyze` is required"))?;
    let q = read_table(&qtable)?;
    anyhow::ensure!(
        !q.images.is_empty(),
        "{}: no per-image records (write it with `a2uav-edge analyze`)",
        qtable.display()
    );
    // Every fold must leave each scenario images to learn from and to score.
    let sizes = a2uav_edge::evaluation::holdout::fold_sizes(&q, a.folds)
        .map_err(|e| anyhow::anyhow!("--folds {}: {}: {e}", a.folds, qtable.display()))?;
    if a.folds == 1 {
        eprintln!("warning: --folds 1 plans and scores on the same images (overlap)");
    } else if a.seeds % a.folds as u64 != 0 {
        eprintln!(
            "warning: --seeds {} is not a multiple of --folds {}: the folds are not used equally often",
            a.seeds, a.folds
        );
    }
    println!("images per scenario and fold (train / test):");
    for (s, v) in &sizes.scenarios {
        let cells: Vec<String> = v.iter().map(|(tr, te)| format!("{tr}/{te}")).collect();
        println!("  {s:<20} {}", cells.join("  "));
    }
    // Beside the results, or beside the jobs (`--collect` copies it over).
    let folds_dir = a.write_jobs.as_ref().unwrap_or(&a.out);
    std::fs::create_dir_all(folds_dir).with_context(|| format!("{}", folds_dir.display()))?;
    std::fs::write(
        folds_dir.join(format!("{}-folds.json", a.sweep)),
        serde_json::to_string_pretty(&sizes)?,
    )?;
    anyhow::ensure!(
        a.write_jobs.is_some() || a.sweep == "f" || ns3.exists(),
        "{}: the ns-3 scenario program is missing; run deploy/setup.sh (or pass --ns3)",
        ns3.display()
    );
    if a.sweep == "g" {
        anyhow::ensure!(
            a.write_jobs.is_none(),
            "--write-jobs: sweep g runs here only (its runs are paired per seed)"
        );
        return failure_command(&a, &q, ns3);
    }
    let o = SweepOptions {
        seeds: a.seeds,
        tasks_per_target: a.tasks,
        planners: if a.planners.is_empty() {
            vec![
                PlannerKind::Greedy,
                PlannerKind::GreedyArchive,
                PlannerKind::Opt,
                PlannerKind::StbaH,
                PlannerKind::StbaM,
                PlannerKind::StbaL,
            ]
        } else {
            a.planners.clone()
        },
        opt_max_uavs: a.opt_max_uavs,
        milp: a.milp_options(),
        net: a.net_params(),
        ns3,
        out: a.out.clone(),
        point: (a.uavs, a.targets, a.scenario.clone().unwrap_or_default()),
        link_bytes_per_s: a.link_bytes_per_s,
        point_area_m: a.area,
        folds: a.folds,
        geometry: a.geometry,
    };
    if let Some(dir) = &a.write_jobs {
        let jobs = a2uav_edge::evaluation::sweep_jobs::write_jobs(&a.sweep, &q, &o, dir)
            .map_err(anyhow::Error::msg)?;
        let list = dir.canonicalize()?.join("jobs.txt");
        println!("wrote {} jobs, listed in {}", jobs.len(), list.display());
        println!(
            "run them, e.g. (add --sshlogin HOSTS to spread them over hosts sharing this directory):"
        );
        println!(
            "  parallel --joblog {0}.log a2uav-edge evaluate --job {{}} :::: {0}",
            list.display()
        );
        println!(
            "  or on Slurm: sbatch --array=1-{} deploy/slurm/evaluate-array.sh {}",
            jobs.len(),
            list.display()
        );
        println!(
            "then: a2uav-edge evaluate --collect {} --out {}",
            dir.display(),
            a.out.display()
        );
        return Ok(());
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}", a.out.display()))?;
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} sweep [{bar:40}] {pos}/{len} runs  ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let (results, errors) = run_sweep(&a.sweep, &q, &o, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    publish(&a.out, &a.sweep, &results, &errors)
}

/// A sweep's figures from its rows, titled per sweep; the x axis states
/// the image pools the tasks were scored on (`SWEEP-folds.json`).
fn figures(
    out: &std::path::Path,
    sweep: &str,
    rows: &[a2uav_edge::evaluation::sweeps::Row],
) -> anyhow::Result<()> {
    let (title, x) = match sweep {
        "a" => ("Accomplished tasks per scenario (Δ = 0.1 s)", "scenario"),
        "b" => ("Urban: accomplished tasks vs deadline", "Δ (s)"),
        "c" => ("6 targets: accomplished tasks vs fleet size", "UAVs"),
        "d" => (
            "20 UAVs, 4 targets: accomplished tasks vs channel error",
            "ψ",
        ),
        "e" => ("50 UAVs: accomplished tasks vs targets", "targets"),
        "f" => ("Planner compute time", "UAVs = targets"),
        _ => ("Accomplished tasks (Δ = 0.1 s)", "instance"),
    };
    // Every figure that scores tasks states the pools it scored them on.
    let folds = out.join(format!("{sweep}-folds.json"));
    let x = match std::fs::read_to_string(&folds)
        .ok()
        .and_then(|t| serde_json::from_str::<a2uav_edge::evaluation::holdout::FoldSizes>(&t).ok())
    {
        Some(f) if sweep != "f" => format!("{x}   ({})", f.caption()),
        _ => x.to_string(),
    };
    // And where its targets were (`--geometry`), when the CSV says.
    let title = match rows.first().and_then(|r| r.geometry) {
        Some(g) => format!("{title} ({} geometry)", g.name()),
        None => title.to_string(),
    };
    if !rows.is_empty() {
        for p in a2uav_edge::plots::sweep_plot(rows, &title, &x, &out.join(sweep))
            .map_err(anyhow::Error::msg)?
        {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// A sweep's CSV, figures, table and paired statistics, from its runs.
fn publish(
    out: &std::path::Path,
    sweep: &str,
    results: &[a2uav_edge::evaluation::sweeps::RunResult],
    errors: &[String],
) -> anyhow::Result<()> {
    use a2uav_edge::evaluation::sweeps::{aggregate, to_csv};
    let rows = aggregate(results);
    let csv = out.join(format!("{sweep}.csv"));
    std::fs::write(&csv, to_csv(&rows)).with_context(|| format!("{}", csv.display()))?;
    println!("wrote {}", csv.display());
    figures(out, sweep, &rows)?;
    println!(
        "{:<14} {:<18} {:>7} {:>10} {:>7} {:>12} {:>7} {:>6} {:>10}",
        "planner", "x", "Δ (s)", "all %", "± 95%", "covered %", "± 95%", "bound", "plan ms"
    );
    for r in &rows {
        println!(
            "{:<14} {:<18} {:>7} {:>10.1} {:>7.1} {:>12.1} {:>7.1} {:>6.1} {:>10.2}",
            r.planner,
            r.label,
            r.delta_s,
            r.accomplished_pct,
            r.ci95,
            r.covered_pct,
            r.covered_ci95,
            r.upper_bound_pct,
            r.plan_ms
        );
    }
    println!(
        "all %: of every target's tasks; covered %: of the covered targets' tasks \
         (the paper's metric), bound: the model uncompressed with no latency"
    );
    let paired = a2uav_edge::evaluation::paired::greedy_vs_best_stba(results);
    if !paired.is_empty() {
        let p = out.join(format!("{sweep}-paired.csv"));
        std::fs::write(&p, a2uav_edge::evaluation::paired::to_csv(&paired))
            .with_context(|| format!("{}", p.display()))?;
        println!("wrote {}", p.display());
        println!(
            "Greedy − best STBA (greedy: Algorithm 1 as printed; greedy-archive: its \
             water-filling variant), paired over the same seeds (percentage points; \
             all: every target's tasks, covered: the paper's metric, over the seeds \
             on which both covered a target):"
        );
        for r in &paired {
            println!(
                "  {:<14} {:<7} {:<18} Δ = {} s  vs {:<7} {:+6.1} ± {:4.1}  (n = {} seeds) {}",
                r.planner,
                r.metric,
                r.label,
                r.delta_s,
                r.baseline,
                r.mean_diff_pts,
                r.ci95_pts,
                r.seeds,
                if r.significant {
                    "significant"
                } else {
                    "not significant: the interval holds 0"
                }
            );
        }
    }
    for e in errors {
        eprintln!("a2uav-edge: run failed: {e}");
    }
    anyhow::ensure!(
        errors.is_empty(),
        "{} of {} runs failed",
        errors.len(),
        errors.len() + results.len()
    );
    Ok(())
}

/// `evaluate --sweep g`: a relay fails; no repair vs local repair vs full re-plan.
fn failure_command(
    a: &EvalArgs,
    q: &a2uav_common::planning::qtable::QTable,
    ns3: PathBuf,
) -> anyhow::Result<()> {
    use a2uav_edge::evaluation::failure_sweep::{self as g, Response};
    use rayon::prelude::*;
    g::check_tasks(a.tasks, a2uav_common::planning::mission::defaults::FPS)
        .map_err(anyhow::Error::msg)?;
    anyhow::ensure!(
        a.tcp == "per-hop",
        "--tcp {}: sweep g needs per-hop (the agents' transport: a relay holds whole tasks)",
        a.tcp
    );
    let o = g::FailureOptions {
        tasks_per_target: a.tasks,
        net: a.net_params(),
        link_bytes_per_s: a.link_bytes_per_s,
        folds: a.folds,
        geometry: a.geometry,
        milp: a.milp_options(),
        ns3,
        out: a.out.clone(),
    };
    let jobs: Vec<(u64, Response)> = (1..=a.seeds)
        .flat_map(|s| Response::ALL.map(|r| (s, r)))
        .collect();
    let bar = indicatif::ProgressBar::new(jobs.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} sweep g [{bar:40}] {pos}/{len} runs  ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let results: Vec<Result<g::FailureRun, String>> = jobs
        .par_iter()
        .map(|&(seed, r)| {
            let out = g::run_one(seed, r, q, &o);
            bar.inc(1);
            out
        })
        .collect();
    bar.finish_and_clear();
    let (mut runs, mut errors) = (Vec::new(), Vec::new());
    for r in results {
        match r {
            Ok(r) => runs.push(r),
            Err(e) => errors.push(e),
        }
    }
    let csv = a.out.join("g.csv");
    std::fs::write(&csv, g::to_csv(&runs)).with_context(|| format!("{}", csv.display()))?;
    println!("wrote {}", csv.display());
    let mut why: std::collections::BTreeMap<String, usize> = Default::default();
    for r in &runs {
        if let Some(w) = &r.skipped {
            *why.entry(format!("{}: {w}", r.response.name()))
                .or_default() += 1;
        }
    }
    for (w, n) in &why {
        println!("skipped runs: {w} ({n} seeds)");
    }
    let (sums, seeds) = g::summarize(&runs);
    println!(
        "relay fails at {} s; loss detected after {} s, pushed {} s later, UAVs fly at {} m/s; \
         scored at Δ = {} s over the {} seeds every response scored: {:?}",
        g::FAIL_AT_S,
        g::DETECT_S,
        g::PUSH_S,
        g::SPEED_M_S,
        g::DELTA_S,
        seeds.len(),
        seeds
    );
    println!(
        "{:<8} {:>14} {:>14} {:>14} {:>16} {:>14} {:>8} {:>12} {:>8}",
        "response",
        "all %",
        "before %",
        "after %",
        "orphaned after %",
        "recover s",
        "never",
        "in place s",
        "moved"
    );
    let pm = |(m, h): (f64, f64)| {
        if m.is_nan() {
            "-".to_string()
        } else {
            format!("{m:.1} ± {h:.1}")
        }
    };
    for s in &sums {
        println!(
            "{:<8} {:>14} {:>14} {:>14} {:>16} {:>14} {:>8} {:>12} {:>8}",
            s.response.name(),
            pm(s.all_pct),
            pm(s.before_pct),
            pm(s.after_pct),
            pm(s.orphaned_after_pct),
            pm(s.recover_s),
            s.never_recovered,
            pm(s.applied_at_s),
            pm(s.moved_uavs)
        );
    }
    let mut paired_csv = String::from("metric,a,b,seeds,a_minus_b_pts,ci95_pts,significant\n");
    println!("paired over the same seeds (percentage points):");
    for (name, metric) in [
        (
            "after_pct",
            (|r: &g::FailureRun| r.after_pct) as fn(&g::FailureRun) -> f64,
        ),
        ("orphaned_after_pct", |r: &g::FailureRun| {
            r.orphaned_after_pct
        }),
        ("all_pct", |r: &g::FailureRun| r.all_pct),
    ] {
        for (x, y) in [
            (Response::Local, Response::None),
            (Response::Full, Response::None),
            (Response::Local, Response::Full),
        ] {
            let (d, h, n) = g::paired(&runs, &seeds, x, y, metric);
            let sig = n > 1 && (d - h > 0.0 || d + h < 0.0);
            println!(
                "  {name:<20} {:>5} − {:<5} {d:+6.1} ± {h:4.1}  (n = {n}) {}",
                x.name(),
                y.name(),
                if sig {
                    "significant"
                } else {
                    "not significant: the interval holds 0"
                }
            );
            paired_csv += &format!("{name},{},{},{n},{d:.3},{h:.3},{sig}\n", x.name(), y.name());
        }
    }
    let p = a.out.join("g-paired.csv");
    std::fs::write(&p, paired_csv).with_context(|| format!("{}", p.display()))?;
    println!("wrote {}", p.display());
    let rows: Vec<a2uav_edge::evaluation::sweeps::Row> = sums
        .iter()
        .flat_map(|s| {
            [
                (0.0, "before the failure", s.before_pct),
                (1.0, "after 15 s", s.after_pct),
                (2.0, "orphaned targets, after 15 s", s.orphaned_after_pct),
            ]
            .map(|(x, label, (m, h))| a2uav_edge::evaluation::sweeps::Row {
                sweep: "g".into(),
                x,
                label: label.into(),
                planner: s.response.name().into(),
                delta_s: g::DELTA_S,
                psi: a.psi,
                uavs: g::UAVS,
                targets: g::TARGETS,
                seeds: s.seeds,
                accomplished_pct: m,
                ci95: h,
                covered_pct: m,
                covered_ci95: h,
                covered_seeds: s.seeds,
                upper_bound_pct: f64::NAN,
                plan_ms: 0.0,
                geometry: Some(a.geometry),
            })
        })
        .collect();
    if !seeds.is_empty() {
        for p in a2uav_edge::plots::sweep_plot(
            &rows,
            "A relay fails at 5 s: accomplished tasks of the covered targets",
            "window",
            &a.out.join("g"),
        )
        .map_err(anyhow::Error::msg)?
        {
            println!("wrote {}", p.display());
        }
    }
    for e in &errors {
        eprintln!("a2uav-edge: run failed: {e}");
    }
    anyhow::ensure!(
        errors.is_empty(),
        "{} of {} runs failed",
        errors.len(),
        jobs.len()
    );
    Ok(())
}
