//! Plots of Q tables in the style of the paper's Fig. 3: accuracy vs
//! compression level per scenario (3a), bytes vs level, and one scenario
//! across several models (3b). Each is written as PNG and SVG.

use std::path::{Path, PathBuf};

use a2uav_common::planning::qtable::QTable;
use plotters::prelude::*;

type PlotResult = Result<Vec<PathBuf>, String>;

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One line of a plot: a label and (level, value) points.
struct Series {
    label: String,
    points: Vec<(f64, f64)>,
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    y_max: f64,
    series: &[Series],
    legend: SeriesLabelPosition,
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..100f64, 0f64..y_max)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("compression level (1 = best quality)")
        .y_desc(y_label)
        .draw()
        .map_err(|e| err(&e))?;
    for (i, s) in series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(legend)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

fn write_both(
    stem: &Path,
    title: &str,
    y_label: &str,
    y_max: f64,
    series: &[Series],
) -> PlotResult {
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    // Accuracy falls at high levels (the lower left stays empty), size
    // falls from the left (the upper right stays empty).
    let legend = || {
        if y_max == 100.0 {
            SeriesLabelPosition::LowerLeft
        } else {
            SeriesLabelPosition::UpperRight
        }
    };
    let area = BitMapBackend::new(&png, (900, 560)).into_drawing_area();
    draw(area, title, y_label, y_max, series, legend())?;
    let area = SVGBackend::new(&svg, (900, 560)).into_drawing_area();
    draw(area, title, y_label, y_max, series, legend())?;
    Ok(vec![png, svg])
}

/// Fig. 3a (accuracy vs level per scenario) and bytes vs level, into `dir`.
pub fn scenario_plots(table: &QTable, dir: &Path) -> PlotResult {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    // Each curve says how many images it rests on.
    let label = |name: &String, p: &a2uav_common::planning::qtable::ScenarioProfile| {
        let n = p.levels.first().map_or(0, |e| e.images);
        format!("{name} ({n} images)")
    };
    let acc: Vec<Series> = table
        .scenarios
        .iter()
        .map(|(name, p)| Series {
            label: label(name, p),
            points: p
                .levels
                .iter()
                .map(|e| (f64::from(e.level.get()), 100.0 * e.accuracy))
                .collect(),
        })
        .collect();
    let bytes: Vec<Series> = table
        .scenarios
        .iter()
        .map(|(name, p)| Series {
            label: label(name, p),
            points: p
                .levels
                .iter()
                .map(|e| (f64::from(e.level.get()), e.mean_bytes / 1000.0))
                .collect(),
        })
        .collect();
    let max_kb = bytes
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(1.0f64, f64::max);
    let mut out = write_both(
        &dir.join("accuracy_vs_level"),
        &format!("Top-1 accuracy vs compression level ({})", table.model),
        "top-1 accuracy (%)",
        100.0,
        &acc,
    )?;
    out.extend(write_both(
        &dir.join("bytes_vs_level"),
        &format!("Mean JPEG size vs compression level ({})", table.model),
        "mean size (kB)",
        max_kb * 1.05,
        &bytes,
    )?);
    Ok(out)
}

/// Fig. 3b: one scenario's accuracy vs level across several models.
pub fn model_comparison(tables: &[QTable], scenario: &str, dir: &Path) -> PlotResult {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut series = Vec::new();
    for t in tables {
        let p = t
            .profile(scenario)
            .map_err(|e| format!("model {}: {e}", t.model))?;
        series.push(Series {
            label: t.model.clone(),
            points: p
                .levels
                .iter()
                .map(|e| (f64::from(e.level.get()), 100.0 * e.accuracy))
                .collect(),
        });
    }
    write_both(
        &dir.join(format!("models_{scenario}")),
        &format!("Top-1 accuracy vs compression level: {scenario}"),
        "top-1 accuracy (%)",
        100.0,
        &series,
    )
}

/// Draws a formation: σ, targets, UAVs by role, links, watcher levels.
/// The file extension (`.png` or `.svg`) picks the format.
pub fn formation_plot(
    f: &a2uav_common::planning::formation::Formation,
    area: [f64; 2],
    path: &Path,
) -> Result<(), String> {
    let is_svg = path.extension().is_some_and(|e| e == "svg");
    if is_svg {
        draw_formation(
            SVGBackend::new(path, (900 + LEGEND_W, 900)).into_drawing_area(),
            f,
            area,
        )
    } else {
        draw_formation(
            BitMapBackend::new(path, (900 + LEGEND_W, 900)).into_drawing_area(),
            f,
            area,
        )
    }
}

fn draw_formation<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    f: &a2uav_common::planning::formation::Formation,
    area: [f64; 2],
) -> Result<(), String> {
    use a2uav_common::planning::vocabulary::{NextHop, Role};
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    root.fill(&WHITE).map_err(|e| err(&e))?;
    // The legend has a panel of its own: inside, it hid targets near a corner.
    let (w, _) = root.dim_in_pixel();
    let (plot, side) = root.split_horizontally(w.saturating_sub(LEGEND_W));
    let covered = f.predictions.iter().filter(|p| p.covered).count();
    let mut chart = ChartBuilder::on(&plot)
        .caption(
            format!(
                "{}: {covered}/{} targets, {:.1} accomplished tasks/s expected",
                f.planner,
                f.targets.len(),
                f.expected_accomplished_per_s
            ),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0f64..area[0], 0f64..area[1])
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(|e| err(&e))?;
    let pos_of = |hop: &Option<NextHop>| match hop {
        Some(NextHop::Uav(id)) => f.uavs.iter().find(|u| u.id == *id).map(|u| (u.x, u.y)),
        _ => Some((f.edge.x, f.edge.y)),
    };
    for u in f.uavs.iter().filter(|u| u.role != Role::Idle) {
        if let Some(p) = pos_of(&u.next_hop) {
            chart
                .draw_series(LineSeries::new(
                    [(u.x, u.y), p],
                    BLUE.mix(0.5).stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
        }
    }
    chart
        .draw_series(
            f.targets
                .iter()
                .map(|t| Cross::new((t.x, t.y), 6, RED.stroke_width(2))),
        )
        .map_err(|e| err(&e))?;
    chart
        .draw_series(
            f.uavs
                .iter()
                .filter(|u| u.role == Role::Relay)
                .map(|u| Circle::new((u.x, u.y), 2, BLUE.filled())),
        )
        .map_err(|e| err(&e))?;
    let green = RGBColor(30, 150, 60);
    chart
        .draw_series(
            f.uavs
                .iter()
                .filter(|u| u.role == Role::Watch)
                .map(|u| Circle::new((u.x, u.y), 5, green.filled())),
        )
        .map_err(|e| err(&e))?;
    chart
        .draw_series(
            f.uavs
                .iter()
                .filter(|u| u.role == Role::Watch)
                .filter_map(|u| {
                    u.level.map(|l| {
                        Text::new(
                            format!("l={l}"),
                            (u.x + 4.0, u.y + 4.0),
                            ("sans-serif", 13).into_font(),
                        )
                    })
                }),
        )
        .map_err(|e| err(&e))?;
    chart
        .draw_series([Rectangle::new(
            [(f.edge.x - 4.0, f.edge.y), (f.edge.x + 4.0, f.edge.y + 8.0)],
            BLACK.filled(),
        )])
        .map_err(|e| err(&e))?;
    draw_legend(
        &side,
        &[
            ("target".to_string(), Swatch::Cross(RED)),
            ("relay".to_string(), Swatch::Dot(BLUE, 3)),
            ("watcher (l = its level)".to_string(), Swatch::Dot(green, 5)),
            ("edge σ".to_string(), Swatch::Square(BLACK)),
        ],
    )?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Which share of accomplished tasks a sweep figure shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// Of every task the instance's targets generate, covered or not.
    AllTargets,
    /// Of the tasks of the covered targets (the paper's metric), with the
    /// paper's upper bound (the model's accuracy uncompressed, no latency).
    CoveredTargets,
}

/// The evaluation figures: accomplished tasks (both metrics: `STEM.png`
/// and `STEM-covered.png`, and SVG) against the sweep's x, one line per
/// planner with 95% CI bars clipped to [0, 100] — grouped bars for the
/// categorical sweep `a` and a single `point` — or, for sweep `f`,
/// planner time.
pub fn sweep_plot(
    rows: &[crate::evaluation::sweeps::Row],
    title: &str,
    x_desc: &str,
    stem: &Path,
) -> PlotResult {
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let time = rows.first().is_some_and(|r| r.sweep == "f");
    if time {
        let area = BitMapBackend::new(&png, (900, 560)).into_drawing_area();
        draw_times(area, rows, title, x_desc)?;
        let area = SVGBackend::new(&svg, (900, 560)).into_drawing_area();
        draw_times(area, rows, title, x_desc)?;
        return Ok(vec![png, svg]);
    }
    let name = stem.file_name().and_then(|n| n.to_str()).unwrap_or("sweep");
    let covered_stem = stem.with_file_name(format!("{name}-covered"));
    let mut out = Vec::new();
    let mut figures = vec![
        (
            Metric::AllTargets,
            stem.to_path_buf(),
            format!("{title}: of all targets' tasks"),
        ),
        (
            Metric::CoveredTargets,
            covered_stem,
            format!("{title}: of covered targets' tasks (paper)"),
        ),
    ];
    // Sweep g scores the covered targets only: one figure.
    if rows.first().is_some_and(|r| r.sweep == "g") {
        figures.truncate(1);
        figures[0].2 = title.to_string();
    }
    // The legend has a panel of its own at the right ([`LEGEND_W`]).
    let size = (900 + LEGEND_W, 560);
    for (metric, st, t) in figures {
        let (png, svg) = (st.with_extension("png"), st.with_extension("svg"));
        let area = BitMapBackend::new(&png, size).into_drawing_area();
        draw_sweep(area, rows, &t, x_desc, metric)?;
        let area = SVGBackend::new(&svg, size).into_drawing_area();
        draw_sweep(area, rows, &t, x_desc, metric)?;
        out.extend([png, svg]);
    }
    Ok(out)
}

/// Width of the legend panel beside a sweep figure, px: a legend inside
/// the plot covered bars and bounds (sweep a's last scenarios).
const LEGEND_W: u32 = 300;

/// How a legend entry is drawn.
#[derive(Clone, Copy)]
enum Swatch {
    Bar(RGBColor),
    Line(RGBColor),
    /// A cross (a formation's target).
    Cross(RGBColor),
    /// A filled dot of this radius (a formation's UAV).
    Dot(RGBColor, i32),
    /// A filled square (σ).
    Square(RGBColor),
}

/// The legend in its own panel `area`, entries top to bottom.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(String, Swatch)],
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    let (x0, y0, row) = (12, 60, 24);
    let height = row * entries.len() as i32 + 12;
    area.draw(&Rectangle::new(
        [(x0 - 6, y0 - 14), (LEGEND_W as i32 - 8, y0 - 14 + height)],
        BLACK.stroke_width(1),
    ))
    .map_err(|e| err(&e))?;
    for (i, (label, swatch)) in entries.iter().enumerate() {
        let y = y0 + row * i as i32;
        match *swatch {
            Swatch::Bar(c) => area
                .draw(&Rectangle::new([(x0, y - 5), (x0 + 14, y + 5)], c.filled()))
                .map_err(|e| err(&e))?,
            Swatch::Line(c) => area
                .draw(&PathElement::new(
                    vec![(x0, y), (x0 + 18, y)],
                    c.stroke_width(2),
                ))
                .map_err(|e| err(&e))?,
            Swatch::Cross(c) => area
                .draw(&Cross::new((x0 + 8, y), 5, c.stroke_width(2)))
                .map_err(|e| err(&e))?,
            Swatch::Dot(c, r) => area
                .draw(&Circle::new((x0 + 8, y), r, c.filled()))
                .map_err(|e| err(&e))?,
            Swatch::Square(c) => area
                .draw(&Rectangle::new(
                    [(x0 + 4, y - 4), (x0 + 12, y + 4)],
                    c.filled(),
                ))
                .map_err(|e| err(&e))?,
        }
        area.draw(&Text::new(
            label.clone(),
            (x0 + 26, y - 7),
            ("sans-serif", 14).into_font(),
        ))
        .map_err(|e| err(&e))?;
    }
    Ok(())
}

/// Planner time on a log axis (Opt runs into its limit, the others take ms).
fn draw_times<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    rows: &[crate::evaluation::sweeps::Row],
    title: &str,
    x_desc: &str,
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let hi_x = rows.iter().map(|r| r.x).fold(1.0, f64::max);
    let hi_y = rows.iter().map(|r| r.plan_ms).fold(1.0, f64::max) * 2.0;
    let lo_y = rows
        .iter()
        .map(|r| r.plan_ms)
        .filter(|v| *v > 0.0)
        .fold(hi_y, f64::min)
        / 2.0;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..hi_x * 1.05, (lo_y..hi_y).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("planner time (ms, log)")
        .draw()
        .map_err(|e| err(&e))?;
    let mut planners: Vec<&str> = rows.iter().map(|r| r.planner.as_str()).collect();
    planners.sort_unstable();
    planners.dedup();
    for (i, p) in planners.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.planner == *p)
            .map(|r| (r.x, r.plan_ms))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(p.to_string())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        chart
            .draw_series(
                pts.iter()
                    .map(|&(x, y)| Circle::new((x, y), 3, color.filled())),
            )
            .map_err(|e| err(&e))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// A bar of the sweep figure (categorical x): planner index, x extent,
/// height (%).
#[derive(Clone, Debug, PartialEq)]
struct Bar {
    planner: usize,
    x0: f64,
    x1: f64,
    top: f64,
}

/// A 95 % interval whisker, clipped to [0, 100] %.
#[derive(Clone, Debug, PartialEq)]
struct Whisker {
    planner: usize,
    x: f64,
    lo: f64,
    mean: f64,
    hi: f64,
}

/// The paper's upper bound over one bar (or one line's point).
#[derive(Clone, Debug, PartialEq)]
struct Tick {
    planner: usize,
    x0: f64,
    x1: f64,
    y: f64,
}

/// What a sweep figure draws, computed apart from the drawing so that a
/// test can check it.
#[derive(Debug, Default)]
struct Marks {
    bars: Vec<Bar>,
    whiskers: Vec<Whisker>,
    ticks: Vec<Tick>,
}

/// The marks of one metric's figure: per planner (index into `planners`)
/// a bar per category (categorical sweeps: planner i's bar in the i-th
/// slot of its group, groups 0.8 wide) or a line point, each with its
/// whisker, and for the paper's metric a tick at each bar's own upper
/// bound (planners cover different targets, so a mean over planners could
/// sit below a bar). Rows with no value (NaN) draw nothing.
fn sweep_marks(
    rows: &[crate::evaluation::sweeps::Row],
    metric: Metric,
    planners: &[&str],
    xpos: &dyn Fn(&crate::evaluation::sweeps::Row) -> f64,
    categorical: bool,
    (lo, hi): (f64, f64),
) -> Marks {
    let value = |r: &crate::evaluation::sweeps::Row| match metric {
        Metric::AllTargets => (r.accomplished_pct, r.ci95),
        Metric::CoveredTargets => (r.covered_pct, r.covered_ci95),
    };
    let width = 0.8 / planners.len().max(1) as f64;
    // The centre of planner i's bar in its group.
    let bar_x =
        |i: usize, r: &crate::evaluation::sweeps::Row| xpos(r) - 0.4 + width * (i as f64 + 0.5);
    let mut marks = Marks::default();
    for (i, p) in planners.iter().enumerate() {
        for r in rows
            .iter()
            .filter(|r| r.planner == *p && value(r).0.is_finite())
        {
            let (m, h) = value(r);
            let h = if h.is_finite() { h } else { 0.0 };
            let x = if categorical { bar_x(i, r) } else { r.x };
            if categorical {
                marks.bars.push(Bar {
                    planner: i,
                    x0: x - width * 0.45,
                    x1: x + width * 0.45,
                    top: m,
                });
            }
            marks.whiskers.push(Whisker {
                planner: i,
                x,
                lo: (m - h).max(0.0),
                mean: m,
                hi: (m + h).min(100.0),
            });
            if metric == Metric::CoveredTargets
                && r.upper_bound_pct.is_finite()
                && r.covered_seeds > 0
            {
                let w = if categorical {
                    width * 0.45
                } else {
                    (hi - lo).max(1.0) * 0.01
                };
                marks.ticks.push(Tick {
                    planner: i,
                    x0: x - w,
                    x1: x + w,
                    y: r.upper_bound_pct.min(100.0),
                });
            }
        }
    }
    marks
}

fn draw_sweep<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    rows: &[crate::evaluation::sweeps::Row],
    title: &str,
    x_desc: &str,
    metric: Metric,
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (w, _) = root.dim_in_pixel();
    let (plot, side) = root.split_horizontally(w.saturating_sub(LEGEND_W));
    let mut legend: Vec<(String, Swatch)> = Vec::new();
    let mut planners: Vec<&str> = rows.iter().map(|r| r.planner.as_str()).collect();
    planners.sort_unstable();
    planners.dedup();
    // Scenarios (sweep a) and a single instance are categories: bars.
    let categorical = rows
        .first()
        .is_some_and(|r| r.sweep == "a" || r.sweep == "point" || r.sweep == "g");
    // x positions: the sweep's x, or the category's index for sweep a.
    let mut cats: Vec<(i64, String)> = rows
        .iter()
        .map(|r| ((r.x * 1000.0).round() as i64, r.label.clone()))
        .collect();
    cats.sort();
    cats.dedup();
    let cat_of = |r: &crate::evaluation::sweeps::Row| {
        cats.iter()
            .position(|c| c.0 == (r.x * 1000.0).round() as i64)
            .unwrap_or(0) as f64
    };
    let xpos = |r: &crate::evaluation::sweeps::Row| if categorical { cat_of(r) } else { r.x };
    let (lo, hi) = rows
        .iter()
        .map(xpos)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    let pad = if categorical {
        0.6
    } else if hi > lo {
        (hi - lo) * 0.08
    } else {
        0.5
    };
    let mut chart = ChartBuilder::on(&plot)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((lo - pad)..(hi + pad), 0f64..100.0)
        .map_err(|e| err(&e))?;
    let fmt = |x: &f64| {
        if categorical {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                cats.get(i as usize)
                    .map(|c| c.1.clone())
                    .unwrap_or_default()
            } else {
                String::new()
            }
        } else {
            // Short ticks: 0.05, not 0.05000000000000001.
            let t = format!("{x:.3}");
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        }
    };
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("accomplished tasks (%)")
        .x_label_formatter(&fmt)
        .x_labels(if categorical { cats.len() * 4 + 1 } else { 10 })
        .draw()
        .map_err(|e| err(&e))?;
    let marks = sweep_marks(rows, metric, &planners, &xpos, categorical, (lo, hi));
    for (i, p) in planners.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        if categorical {
            chart
                .draw_series(
                    marks
                        .bars
                        .iter()
                        .filter(|b| b.planner == i)
                        .map(|b| Rectangle::new([(b.x0, 0.0), (b.x1, b.top)], color.filled())),
                )
                .map_err(|e| err(&e))?;
            legend.push((p.to_string(), Swatch::Bar(color)));
        } else {
            chart
                .draw_series(LineSeries::new(
                    marks
                        .whiskers
                        .iter()
                        .filter(|w| w.planner == i)
                        .map(|w| (w.x, w.mean)),
                    color.stroke_width(2),
                ))
                .map_err(|e| err(&e))?;
            legend.push((p.to_string(), Swatch::Line(color)));
        }
        let style = if categorical {
            BLACK.stroke_width(1)
        } else {
            color.stroke_width(1)
        };
        chart
            .draw_series(
                marks
                    .whiskers
                    .iter()
                    .filter(|w| w.planner == i)
                    .map(|w| ErrorBar::new_vertical(w.x, w.lo, w.mean, w.hi, style, 6)),
            )
            .map_err(|e| err(&e))?;
    }
    if metric == Metric::CoveredTargets {
        chart
            .draw_series(
                marks.ticks.iter().map(|t| {
                    PathElement::new(vec![(t.x0, t.y), (t.x1, t.y)], BLACK.stroke_width(2))
                }),
            )
            .map_err(|e| err(&e))?;
        legend.push((
            "upper bound per planner (its covered tasks)".to_string(),
            Swatch::Line(BLACK),
        ));
    }
    draw_legend(&side, &legend)?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::sweeps::Row;

    fn row(label: &str, x: f64, planner: &str, pct: f64) -> Row {
        Row {
            sweep: "a".into(),
            x,
            label: label.into(),
            planner: planner.into(),
            delta_s: 0.1,
            psi: 0.0,
            uavs: 20,
            targets: 4,
            seeds: 4,
            accomplished_pct: pct / 2.0,
            ci95: 5.0,
            covered_pct: pct,
            covered_ci95: 8.0,
            covered_seeds: 4,
            upper_bound_pct: 97.0,
            plan_ms: 1.0,
            geometry: None,
        }
    }

    /// Both metrics' figures, with the legend in a panel beside the plot
    /// (a legend inside it covered the bars and bounds near 100 %).
    #[test]
    fn a_sweep_figure_has_its_legend_beside_the_plot() {
        let dir = std::env::temp_dir().join(format!("a2uav-plots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut rows = Vec::new();
        for (i, s) in ["maritime-wide", "wildlife-wide"].iter().enumerate() {
            for (p, v) in [("greedy", 95.0), ("stba-m", 90.0)] {
                rows.push(row(s, i as f64, p, v));
            }
        }
        let out = sweep_plot(&rows, "sweep a", "scenario", &dir.join("a")).unwrap();
        let names: Vec<String> = out
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["a.png", "a.svg", "a-covered.png", "a-covered.svg"]);
        let png = image::open(dir.join("a-covered.png")).unwrap();
        assert_eq!((png.width(), png.height()), (900 + LEGEND_W, 560));
        // Every entry is in the legend.
        let svg = std::fs::read_to_string(dir.join("a-covered.svg")).unwrap();
        for label in [
            "greedy",
            "stba-m",
            "upper bound per planner (its covered tasks)",
        ] {
            // As a text element of its own (plotters writes its text on a
            // line between the tags).
            assert!(
                svg.contains(&format!(">\n{label}\n</text>")),
                "{label} missing from the legend"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Grouped bars, one slot per planner; whiskers clipped at 0 and
    /// 100 %; each bar's own bound tick over it; a NaN row draws nothing.
    #[test]
    fn bars_group_by_planner_whiskers_clip_and_each_bar_has_its_bound() {
        let mut rows = vec![
            row("maritime-wide", 0.0, "greedy", 96.0),
            row("maritime-wide", 0.0, "stba-m", 4.0),
            row("wildlife-wide", 1.0, "greedy", 50.0),
            row("wildlife-wide", 1.0, "stba-m", f64::NAN),
        ];
        // covered: 96 ± 8 and 4 ± 8; bounds 97 and 60.
        rows[1].upper_bound_pct = 60.0;
        rows[0].upper_bound_pct = 101.0; // clipped to the axis
        let planners = ["greedy", "stba-m"];
        let xpos = |r: &Row| r.x;
        let marks = |metric, categorical| {
            sweep_marks(&rows, metric, &planners, &xpos, categorical, (0.0, 1.0))
        };
        let m = marks(Metric::CoveredTargets, true);
        // Three bars: the NaN row has none. Width 0.8 / 2 planners.
        assert_eq!(m.bars.len(), 3);
        let greedy0 = &m.bars[0];
        let stba0 = &m.bars[2];
        assert_eq!((greedy0.planner, stba0.planner), (0, 1));
        assert!((greedy0.x0 - (-0.4 + 0.2 - 0.18)).abs() < 1e-12);
        assert!((stba0.x0 - (0.2 - 0.18)).abs() < 1e-12 && stba0.x0 > greedy0.x1);
        assert_eq!((greedy0.top, stba0.top), (96.0, 4.0));
        // Whiskers clip: 96 + 8 and 4 − 8.
        assert_eq!((m.whiskers[0].lo, m.whiskers[0].hi), (88.0, 100.0));
        assert_eq!((m.whiskers[2].lo, m.whiskers[2].hi), (0.0, 12.0));
        // Each bar's own bound, over the bar itself.
        assert_eq!(m.ticks.len(), 3);
        assert_eq!(m.ticks[0].y, 100.0);
        let t = m.ticks.iter().find(|t| t.planner == 1).unwrap();
        assert_eq!((t.y, t.x0, t.x1), (60.0, stba0.x0, stba0.x1));
        // The coverage-aware metric has no bound ticks and its own values.
        let all = marks(Metric::AllTargets, true);
        assert!(all.ticks.is_empty());
        assert_eq!(all.bars[0].top, 48.0);
        assert_eq!((all.whiskers[0].lo, all.whiskers[0].hi), (43.0, 53.0));
        // Lines (numeric x) draw no bars, only points with whiskers.
        let lines = marks(Metric::AllTargets, false);
        assert!(lines.bars.is_empty());
        assert_eq!(lines.whiskers[0].x, 0.0);
    }

    #[test]
    fn a_formation_is_drawn_with_its_legend_beside_the_area() {
        let q = crate::planner::tests::test_q();
        let m = a2uav_common::planning::mission::Mission::random(
            1,
            20,
            3,
            &["maritime".to_string(), "tools".to_string()],
        );
        let f = crate::planner::plan(crate::planner::PlannerKind::Greedy, &m, &q).unwrap();
        let dir = std::env::temp_dir().join(format!("a2uav-formation-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        formation_plot(&f, m.area, &dir.join("f.png")).unwrap();
        formation_plot(&f, m.area, &dir.join("f.svg")).unwrap();
        let png = image::open(dir.join("f.png")).unwrap();
        assert_eq!((png.width(), png.height()), (900 + LEGEND_W, 900));
        let svg = std::fs::read_to_string(dir.join("f.svg")).unwrap();
        for label in ["target", "relay", "watcher (l = its level)", "edge σ"] {
            // A text element of its own: the caption says "targets" too.
            assert!(
                svg.contains(&format!(">\n{label}\n</text>")),
                "{label} missing from the legend"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
