//! Plots of Q tables in the style of the paper's Fig. 3: accuracy vs
//! compression level per scenario (3a), bytes vs level, and one scenario
//! across several models (3b). Each is written as PNG and SVG.

use std::path::{Path, PathBuf};

use a2uav_common::qtable::QTable;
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
    let acc: Vec<Series> = table
        .scenarios
        .iter()
        .map(|(name, p)| Series {
            label: name.clone(),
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
            label: name.clone(),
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
    f: &a2uav_common::formation::Formation,
    area: [f64; 2],
    path: &Path,
) -> Result<(), String> {
    let is_svg = path.extension().is_some_and(|e| e == "svg");
    if is_svg {
        draw_formation(
            SVGBackend::new(path, (900, 900)).into_drawing_area(),
            f,
            area,
        )
    } else {
        draw_formation(
            BitMapBackend::new(path, (900, 900)).into_drawing_area(),
            f,
            area,
        )
    }
}

fn draw_formation<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    f: &a2uav_common::formation::Formation,
    area: [f64; 2],
) -> Result<(), String> {
    use a2uav_common::fleet::NextHop;
    use a2uav_common::formation::PlanRole;
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let covered = f.predictions.iter().filter(|p| p.covered).count();
    let mut chart = ChartBuilder::on(&root)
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
    for u in f.uavs.iter().filter(|u| u.role != PlanRole::Idle) {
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
        .map_err(|e| err(&e))?
        .label("target")
        .legend(|(x, y)| Cross::new((x, y), 5, RED.stroke_width(2)));
    chart
        .draw_series(
            f.uavs
                .iter()
                .filter(|u| u.role == PlanRole::Relay)
                .map(|u| Circle::new((u.x, u.y), 2, BLUE.filled())),
        )
        .map_err(|e| err(&e))?
        .label("relay")
        .legend(|(x, y)| Circle::new((x, y), 3, BLUE.filled()));
    let green = RGBColor(30, 150, 60);
    chart
        .draw_series(
            f.uavs
                .iter()
                .filter(|u| u.role == PlanRole::Watch)
                .map(|u| Circle::new((u.x, u.y), 5, green.filled())),
        )
        .map_err(|e| err(&e))?
        .label("watcher (level)")
        .legend(move |(x, y)| Circle::new((x, y), 5, green.filled()));
    chart
        .draw_series(
            f.uavs
                .iter()
                .filter(|u| u.role == PlanRole::Watch)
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
        .map_err(|e| err(&e))?
        .label("edge σ")
        .legend(|(x, y)| Rectangle::new([(x - 4, y - 4), (x + 4, y + 4)], BLACK.filled()));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// An evaluation figure: accomplished tasks (or, for sweep `f`, planner
/// time) against the sweep's x, one line per planner with 95% CI bars.
pub fn sweep_plot(
    rows: &[crate::sweeps::Row],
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
    let area = BitMapBackend::new(&png, (900, 560)).into_drawing_area();
    draw_sweep(area, rows, title, x_desc, time)?;
    let area = SVGBackend::new(&svg, (900, 560)).into_drawing_area();
    draw_sweep(area, rows, title, x_desc, time)?;
    Ok(vec![png, svg])
}

/// Planner time on a log axis (Opt runs into its limit, the others take ms).
fn draw_times<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    rows: &[crate::sweeps::Row],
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

fn draw_sweep<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    rows: &[crate::sweeps::Row],
    title: &str,
    x_desc: &str,
    time: bool,
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let xs: Vec<f64> = rows.iter().map(|r| r.x).collect();
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let pad = if hi > lo { (hi - lo) * 0.08 } else { 0.5 };
    let y = |r: &crate::sweeps::Row| if time { r.plan_ms } else { r.accomplished_pct };
    let y_max = if time {
        rows.iter().map(y).fold(1.0, f64::max) * 1.2
    } else {
        100.0
    };
    // Categorical x (sweep a): label ticks with the scenario names.
    let labels: std::collections::BTreeMap<i64, String> = rows
        .iter()
        .map(|r| ((r.x * 1000.0).round() as i64, r.label.clone()))
        .collect();
    let categorical = rows.first().is_some_and(|r| r.sweep == "a");
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((lo - pad)..(hi + pad), 0f64..y_max)
        .map_err(|e| err(&e))?;
    let fmt = |x: &f64| {
        if categorical {
            labels
                .get(&((x * 1000.0).round() as i64))
                .cloned()
                .unwrap_or_default()
        } else {
            // Short ticks: 0.05, not 0.05000000000000001.
            let t = format!("{x:.3}");
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        }
    };
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(if time {
            "planner time (ms)"
        } else {
            "accomplished tasks (%)"
        })
        .x_label_formatter(&fmt)
        .x_labels(if categorical {
            labels.len().max(2) * 2 + 1
        } else {
            10
        })
        .draw()
        .map_err(|e| err(&e))?;
    let mut planners: Vec<&str> = rows.iter().map(|r| r.planner.as_str()).collect();
    planners.dedup();
    planners.sort_unstable();
    planners.dedup();
    for (i, p) in planners.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let pts: Vec<&crate::sweeps::Row> = rows.iter().filter(|r| r.planner == *p).collect();
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|r| (r.x, y(r))),
                color.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label(p.to_string())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        if !time {
            chart
                .draw_series(pts.iter().map(|r| {
                    ErrorBar::new_vertical(
                        r.x,
                        (r.accomplished_pct - r.ci95).max(0.0),
                        r.accomplished_pct,
                        (r.accomplished_pct + r.ci95).min(100.0),
                        color.filled(),
                        6,
                    )
                }))
                .map_err(|e| err(&e))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
