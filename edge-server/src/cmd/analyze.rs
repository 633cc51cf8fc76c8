//! `a2uav-edge analyze` (A²-TA) and `a2uav-edge q` (inspect and plot Q tables).

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

use super::*;

#[derive(clap::Args, Debug)]
pub(crate) struct AnalyzeArgs {
    /// Folder of ImageNet-style `nXXXXXXXX_*.JPEG` images.
    #[arg(long, env = "A2UAV_DATASET")]
    pub(crate) dataset: PathBuf,
    /// Scenarios TOML.
    #[arg(long, default_value = "config/scenarios.toml")]
    pub(crate) scenarios: PathBuf,
    /// Model TOML (default: EfficientNet-Lite0).
    #[arg(long, env = "A2UAV_MODEL")]
    pub(crate) model: Option<PathBuf>,
    /// Levels: `1..100`, `1,50,100`, `1-10,50`.
    #[arg(long, default_value = "1..100")]
    pub(crate) levels: String,
    /// Profile only this scenario (repeatable; default every scenario + `all`).
    #[arg(long = "scenario")]
    pub(crate) only: Vec<String>,
    /// Q table JSON to write.
    #[arg(long, default_value = "out/qtable.json")]
    pub(crate) out: PathBuf,
    /// Also write `scenario,level,accuracy,mean_bytes,images` rows here.
    #[arg(long)]
    pub(crate) csv: Option<PathBuf>,
    /// Write the Fig. 3 plots (PNG + SVG) into this folder.
    #[arg(long)]
    pub(crate) plots: Option<PathBuf>,
    /// Worker threads for encode/decode (default: every core).
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// Images per inference batch.
    #[arg(long, default_value_t = 16)]
    pub(crate) batch: usize,
    /// Use every k-th image only (quick looks).
    #[arg(long, default_value_t = 1)]
    pub(crate) every: usize,
    /// Per-image cache to resume from (default: OUT with `.cache.jsonl`).
    #[arg(long)]
    pub(crate) cache: Option<PathBuf>,
    /// Do not read or write the cache.
    #[arg(long)]
    pub(crate) no_cache: bool,
}

#[derive(Subcommand, Debug)]
pub(crate) enum QCommand {
    /// Print a Q table, and with --bandwidth the best level that fits.
    Show {
        table: PathBuf,
        #[arg(long)]
        scenario: Option<String>,
        /// Link rate available to one target, bytes per second.
        #[arg(long)]
        bandwidth: Option<f64>,
        /// Frames per second the target's watcher sends.
        #[arg(long, default_value_t = 24.0)]
        fps: f64,
    },
    /// Plot one table (Fig. 3a + bytes) or one scenario across tables (Fig. 3b).
    Plot {
        tables: Vec<PathBuf>,
        #[arg(long, default_value = "out/plots")]
        out: PathBuf,
        /// Scenario for the model comparison (default `all`).
        #[arg(long, default_value = "all")]
        scenario: String,
    },
}

pub(crate) fn read_table(p: &PathBuf) -> anyhow::Result<a2uav_common::planning::qtable::QTable> {
    let text =
        std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
    a2uav_common::planning::qtable::QTable::from_json(&text)
        .with_context(|| format!("{}", p.display()))
}

pub(crate) fn analyze(a: AnalyzeArgs) -> anyhow::Result<()> {
    use a2uav_edge::analyzer::{AnalyzeOptions, default_scenarios, parse_levels};
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()?;
    }
    let scenarios: a2uav_common::planning::scenario::Scenarios =
        a2uav_common::config::load_toml(&a.scenarios)?;
    let levels = parse_levels(&a.levels).map_err(|e| anyhow::anyhow!("--levels: {e}"))?;
    let model = a.model.unwrap_or_else(default_model);
    let mut clf = a2uav_edge::classifier::Classifier::load(&model, a.threads.unwrap_or(0))?;
    let cache = (!a.no_cache).then(|| {
        a.cache
            .clone()
            .unwrap_or_else(|| a.out.with_extension("cache.jsonl"))
    });
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    }
    let opts = AnalyzeOptions {
        dataset: a.dataset,
        scenarios: if a.only.is_empty() {
            default_scenarios(&scenarios)
        } else {
            a.only
        },
        levels,
        batch: a.batch,
        every: a.every,
        cache,
    };
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} A²-TA [{bar:40}] {pos}/{len} images  {per_sec}  ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let table = a2uav_edge::analyzer::analyze(&mut clf, &scenarios, &opts, &mut |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    let cells = table.images.len() * table.levels.len();
    tracing::info!(
        images = table.images.len(),
        levels = table.levels.len(),
        skipped = table.skipped.len(),
        seconds = started.elapsed().as_secs_f64(),
        "image x level per second: {:.1}",
        cells as f64 / started.elapsed().as_secs_f64()
    );
    for (path, why) in &table.skipped {
        tracing::warn!(path = %path, reason = %why, "skipped image");
    }
    std::fs::write(&a.out, table.to_json()).with_context(|| format!("{}", a.out.display()))?;
    println!("wrote {}", a.out.display());
    if let Some(csv) = &a.csv {
        std::fs::write(csv, table.to_csv()).with_context(|| format!("{}", csv.display()))?;
        println!("wrote {}", csv.display());
    }
    if let Some(dir) = &a.plots {
        for p in a2uav_edge::plots::scenario_plots(&table, dir).map_err(anyhow::Error::msg)? {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

pub(crate) fn q_command(c: QCommand) -> anyhow::Result<()> {
    match c {
        QCommand::Show {
            table,
            scenario,
            bandwidth,
            fps,
        } => {
            let t = read_table(&table)?;
            println!(
                "Q table: model {}, {} images, {} levels",
                t.model,
                t.images.len(),
                t.levels.len()
            );
            for (name, p) in &t.scenarios {
                if scenario.as_ref().is_some_and(|s| s != name) {
                    continue;
                }
                println!(
                    "\n{name} ({} images)",
                    p.levels.first().map_or(0, |e| e.images)
                );
                println!(
                    "{:>6} {:>9} {:>17} {:>11}",
                    "level", "accuracy", "95% CI", "mean bytes"
                );
                for e in &p.levels {
                    println!(
                        "{:>6} {:>8.1}% {:>7.1}%..{:>5.1}% {:>11.0}",
                        e.level,
                        100.0 * e.accuracy,
                        100.0 * e.ci95[0],
                        100.0 * e.ci95[1],
                        e.mean_bytes
                    );
                }
                if let Some(b) = bandwidth {
                    match t.best_level_within(name, b, fps)? {
                        Some(e) => println!(
                            "best level within {b:.0} B/s at {fps} fps: {} (accuracy {:.1}%, {:.0} B/frame)",
                            e.level,
                            100.0 * e.accuracy,
                            e.mean_bytes
                        ),
                        None => println!("no level fits {b:.0} B/s at {fps} fps"),
                    }
                }
            }
            Ok(())
        }
        QCommand::Plot {
            tables,
            out,
            scenario,
        } => {
            anyhow::ensure!(!tables.is_empty(), "give at least one Q table");
            let ts: Vec<_> = tables
                .iter()
                .map(read_table)
                .collect::<anyhow::Result<_>>()?;
            let written = if ts.len() == 1 {
                a2uav_edge::plots::scenario_plots(&ts[0], &out)
            } else {
                a2uav_edge::plots::model_comparison(&ts, &scenario, &out)
            }
            .map_err(anyhow::Error::msg)?;
            for p in written {
                println!("wrote {}", p.display());
            }
            Ok(())
        }
    }
}
