//! The paper's figures of §4 as PNGs (plotters, text in the embedded DejaVu Sans).

use std::f32::consts::PI;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf32;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::EvalError;
use crate::far::FarResult;
use crate::locomotion::{LegSetResult, LocomotionResult};
use crate::radial::{ANGLES, RadialResult};
use crate::shuttle::ShuttleResult;
use crate::stand::StandResult;
use crate::tracking::TrackingResult;
use alam_robot::LEG_NAMES;

/// Width and height of every figure, px.
pub const FIGURE_SIZE: (u32, u32) = (800, 600);

static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
const FONT_NAME: &str = "sans-serif";

/// Colours of the legs FR, FL, RR, RL.
const LEG_COLORS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40)];

type Plot<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// A viridis-like colour for `v` in [0, 1].
pub fn colormap(v: f32) -> RGBColor {
    const STOPS: [(f32, f32, f32); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let x = if v.is_finite() { v.clamp(0.0, 1.0) * 4.0 } else { 0.0 };
    let i = (x.floor() as usize).min(3);
    let f = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |p: f32, q: f32| (p + (q - p) * f) as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Draws one figure into `dir/name` (written as a temporary file, then renamed).
fn figure(dir: &Path, name: &str, draw: impl FnOnce(&Plot) -> DrawResult) -> Result<PathBuf, EvalError> {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font(FONT_NAME, FontStyle::Normal, FONT);
    });
    let path = dir.join(name);
    let partial = dir.join(format!(".{name}.partial.png"));
    let fail = |e: String| EvalError::Write(path.clone(), e);
    {
        let root = BitMapBackend::new(&partial, FIGURE_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        draw(&root).map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    std::fs::rename(&partial, &path).map_err(|e| fail(e.to_string()))?;
    Ok(path)
}

/// A range around `lo..hi` with a margin, never empty.
fn padded(lo: f32, hi: f32) -> std::ops::Range<f32> {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && lo <= hi { (lo, hi) } else { (0.0, 1.0) };
    let m = ((hi - lo) * 0.08).max(1e-3);
    (lo - m)..(hi + m)
}

fn bounds(points: impl Iterator<Item = (f32, f32)>) -> (std::ops::Range<f32>, std::ops::Range<f32>) {
    let (mut x0, mut x1, mut y0, mut y1) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
    for (x, y) in points {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    (padded(x0, x1), padded(y0, y1))
}

type Chart<'c, 'a> = ChartContext<'c, BitMapBackend<'a>, Cartesian2d<RangedCoordf32, RangedCoordf32>>;

/// A chart on `root` with a title, axes over `x` × `y` and their labels.
fn axes<'c, 'a>(
    root: &'c Plot<'a>,
    title: &str,
    x: std::ops::Range<f32>,
    y: std::ops::Range<f32>,
    (x_desc, y_desc): (&str, &str),
) -> Result<Chart<'c, 'a>, Box<dyn std::error::Error>> {
    let mut chart = ChartBuilder::on(root)
        .caption(title, CAPTION)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x, y)?;
    chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw()?;
    Ok(chart)
}

/// Font and size of the figure titles.
const CAPTION: (&str, u32) = (FONT_NAME, 20);

/// Fig. 4(a): the CoM's horizontal path relative to its start, per trial.
fn stand_com(r: &StandResult, root: &Plot) -> DrawResult {
    let (xr, yr) = bounds(r.trials.iter().flat_map(|t| t.com_path.iter().map(|p| (p[0], p[1]))).chain([(0.0, 0.0)]));
    // Equal scales on both axes, so a circle looks like one.
    let half = (xr.end - xr.start).max(yr.end - yr.start) / 2.0;
    let (cx, cy) = ((xr.start + xr.end) / 2.0, (yr.start + yr.end) / 2.0);
    let mut chart = axes(
        root,
        "Standing, moving leg: CoM path from its start (Fig. 4a)",
        (cx - half * 4.0 / 3.0)..(cx + half * 4.0 / 3.0),
        (cy - half)..(cy + half),
        ("x, m", "y, m"),
    )?;
    for t in &r.trials {
        let c = LEG_COLORS[alam_robot::LEG_NAMES.iter().position(|&l| l == t.leg).unwrap_or(0)];
        chart
            .draw_series(LineSeries::new(t.com_path.iter().map(|p| (p[0], p[1])), c.stroke_width(2)))?
            .label(format!("{} leg{}", t.leg, if t.fell { " (fell)" } else { "" }))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart.draw_series([Circle::new((0.0, 0.0), 5, BLACK.filled())])?;
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    Ok(())
}

/// Bars of a histogram of `values` over `bins` equal bins.
fn histogram(root: &Plot, title: &str, x_desc: &str, values: &[f32], bins: usize) -> DrawResult {
    let hi = values.iter().cloned().fold(0.0f32, f32::max).max(1e-3);
    let width = hi / bins as f32;
    let mut counts = vec![0u32; bins];
    for &v in values {
        counts[((v / width) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f32;
    let mut chart = axes(root, title, 0.0f32..hi, 0.0f32..top * 1.1, (x_desc, "steps"))?;
    chart.draw_series(counts.iter().enumerate().map(|(b, &c)| {
        let x0 = b as f32 * width;
        Rectangle::new([(x0, 0.0), (x0 + width * 0.95, c as f32)], LEG_COLORS[0].filled())
    }))?;
    Ok(())
}

/// Fig. 5(a): goals in the plane, coloured by their tracking error.
fn tracking_goals(r: &TrackingResult, root: &Plot) -> DrawResult {
    let max = r.trials.iter().filter_map(|t| t.error_m).fold(0.0f32, f32::max).max(1e-3);
    let mut chart = axes(
        root,
        &format!("Tracking error by goal (Fig. 5a), colour 0–{:.1} cm, ×: fell", max * 100.0),
        -5.5f32..5.5,
        -5.5f32..5.5,
        ("goal x, m", "goal y, m"),
    )?;
    chart.draw_series(
        r.trials
            .iter()
            .filter_map(|t| t.error_m.map(|e| Circle::new((t.goal[0], t.goal[1]), 4, colormap(e / max).filled()))),
    )?;
    chart.draw_series(
        r.trials.iter().filter(|t| t.error_m.is_none()).map(|t| Cross::new((t.goal[0], t.goal[1]), 4, RED)),
    )?;
    Ok(())
}

/// Fig. 5(b): tracking error against goal height, with the band means.
fn tracking_height(r: &TrackingResult, root: &Plot) -> DrawResult {
    let errs: Vec<(f32, f32)> = r.trials.iter().filter_map(|t| t.error_m.map(|e| (t.goal[2], e * 100.0))).collect();
    let top = errs.iter().map(|p| p.1).fold(0.0f32, f32::max).max(0.1) * 1.1;
    let mut chart = axes(
        root,
        "Tracking error by goal height (Fig. 5b)",
        0.18f32..0.52,
        0.0f32..top,
        ("goal height, m", "error, cm"),
    )?;
    chart.draw_series(errs.iter().map(|&p| Circle::new(p, 3, LEG_COLORS[0].mix(0.5).filled())))?;
    let means: Vec<(f32, f32)> =
        r.by_height.iter().filter_map(|b| b.mean_error_m.map(|m| ((b.from_m + b.to_m) / 2.0, m * 100.0))).collect();
    chart
        .draw_series(LineSeries::new(means.iter().copied(), LEG_COLORS[3].stroke_width(3)))?
        .label("band mean")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], LEG_COLORS[3].stroke_width(3)));
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    Ok(())
}

/// The shuttle run: base x over time, each touch marked in its leg's colour.
fn shuttle_base(r: &ShuttleResult, root: &Plot) -> DrawResult {
    let Some(t0) = r.trials.first() else { return Ok(()) };
    let (xr, yr) = bounds(t0.path.iter().map(|p| (p.t, p.x)).chain(t0.goals.iter().map(|g| (0.0, g[0]))));
    let mut chart = axes(root, "Shuttle run: base x, touches by leg", xr, yr, ("time, s", "base x, m"))?;
    chart.draw_series(LineSeries::new(t0.path.iter().map(|p| (p.t, p.x)), BLACK.stroke_width(2)))?;
    for (l, &c) in LEG_COLORS.iter().enumerate() {
        let leg = alam_robot::LEG_NAMES[l];
        let pts: Vec<(f32, f32)> = t0
            .touches
            .iter()
            .enumerate()
            .filter(|(_, t)| t.leg == leg)
            .map(|(k, t)| (t.seconds, t0.goals[k][0]))
            .collect();
        chart
            .draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 8, c.filled())))?
            .label(format!("touch by {leg}"))
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 6, c.filled()));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    Ok(())
}

/// Fig. 6(a): time to touch each radial goal, as coloured annular sectors (+x up the page is
/// the robot's initial heading, to the right).
fn radial_time(r: &RadialResult, root: &Plot) -> DrawResult {
    let times = r.goal_mean_seconds();
    let max = times.iter().flatten().cloned().fold(0.0f32, f32::max).max(1e-3);
    let mut chart = axes(
        root,
        &format!("Radial reach: time to touch, 0–{max:.1} s; grey: not reached (Fig. 6a)"),
        -7.33f32..7.33,
        -5.5f32..5.5,
        ("x, m", "y, m"),
    )?;
    let step = 2.0 * PI / ANGLES as f32;
    for (g, t) in times.iter().enumerate() {
        let (ring, k) = (g / ANGLES, g % ANGLES);
        let (r0, r1) = (ring as f32 + 0.5, ring as f32 + 1.5);
        let (a0, a1) = (k as f32 * step - step / 2.0, k as f32 * step + step / 2.0);
        let arc =
            |r: f32| (0..=8).map(move |j| a0 + (a1 - a0) * j as f32 / 8.0).map(move |a| (r * a.cos(), r * a.sin()));
        let poly: Vec<(f32, f32)> = arc(r0).chain(arc(r1).collect::<Vec<_>>().into_iter().rev()).collect();
        let colour = t.map_or(RGBColor(200, 200, 200), |t| colormap(t / max));
        chart.draw_series([Polygon::new(poly, colour.filled())])?;
    }
    chart.draw_series([TriangleMarker::new((0.0, 0.0), 8, BLACK.filled())])?;
    Ok(())
}

/// Fig. 6(c): base paths to the 5 m goals, each point coloured by the manipulation leg, with
/// a heading tick.
fn radial_paths(r: &RadialResult, root: &Plot) -> DrawResult {
    let mut chart = axes(
        root,
        "Radial reach: paths to the 5 m goals, colour = manipulation leg (Fig. 6c)",
        -7.33f32..7.33,
        -5.5f32..5.5,
        ("x, m", "y, m"),
    )?;
    for t in r.trials.iter().filter(|t| !t.path.is_empty()) {
        chart.draw_series(LineSeries::new(t.path.iter().map(|p| (p.x, p.y)), BLACK.mix(0.3)))?;
        chart.draw_series(t.path.iter().step_by(4).map(|p| {
            let (dx, dy) = (0.18 * p.yaw.cos(), 0.18 * p.yaw.sin());
            PathElement::new(vec![(p.x, p.y), (p.x + dx, p.y + dy)], LEG_COLORS[p.leg as usize % 4].stroke_width(2))
        }))?;
        let g = t.goals[0];
        chart.draw_series([Cross::new((g[0], g[1]), 5, RED)])?;
    }
    for (l, &c) in LEG_COLORS.iter().enumerate() {
        chart
            .draw_series(std::iter::empty::<Circle<(f32, f32), i32>>())?
            .label(alam_robot::LEG_NAMES[l])
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    Ok(())
}

/// Fig. 7: success rate against goal distance.
fn far_success(r: &FarResult, root: &Plot) -> DrawResult {
    let mut chart = axes(
        root,
        "Far goals: success rate (foot within threshold) by distance (Fig. 7)",
        0.0f32..10.5,
        0.0f32..1.05,
        ("goal distance, m", "success rate"),
    )?;
    let pts: Vec<(f32, f32)> = r.rows.iter().map(|row| (row.distance_m, row.success_rate)).collect();
    chart.draw_series(LineSeries::new(pts.iter().copied(), LEG_COLORS[2].stroke_width(3)))?;
    chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, LEG_COLORS[2].filled())))?;
    Ok(())
}

/// Stage 1's eval: fall rate and velocity tracking error per leg state (FR, FL, RR, RL lifted; four legs).
fn locomotion_bars(r: &LocomotionResult, root: &Plot) -> DrawResult {
    let mut sets: Vec<(String, &LegSetResult)> = LEG_NAMES
        .iter()
        .filter_map(|&l| r.three_leg.by_leg.as_ref().and_then(|b| b.get(l)).map(|s| (format!("{l} lifted"), s)))
        .collect();
    sets.push(("four legs".into(), &r.four_leg));
    let (top, bottom) = root.split_vertically(FIGURE_SIZE.1 / 2);
    let n = sets.len() as f32;
    let labels: Vec<String> = sets.iter().map(|(l, _)| l.clone()).collect();
    let draw = |area: &Plot, title: &str, y_desc: &str, values: Vec<f32>| -> DrawResult {
        let hi = values.iter().cloned().fold(0.0f32, f32::max).max(if y_desc == "fall rate" { 1.0 } else { 0.1 });
        let mut chart = ChartBuilder::on(area)
            .caption(title, CAPTION)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0f32..n, 0.0f32..hi * 1.1)?;
        chart
            .configure_mesh()
            .x_labels(sets.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let k = x.floor() as usize;
                if (x - k as f32 - 0.5).abs() < 0.26 {
                    labels.get(k).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc(y_desc)
            .draw()?;
        chart.draw_series(values.iter().enumerate().map(|(k, &v)| {
            let c = LEG_COLORS.get(k).copied().unwrap_or(RGBColor(120, 120, 120));
            Rectangle::new([(k as f32 + 0.15, 0.0), (k as f32 + 0.85, v)], c.filled())
        }))?;
        Ok(())
    };
    draw(
        &top,
        "Locomotion policy: fall rate per leg state",
        "fall rate",
        sets.iter().map(|(_, s)| s.fall_rate).collect(),
    )?;
    draw(
        &bottom,
        "Locomotion policy: mean ‖v_xy^des − v_xy‖ per leg state",
        "m/s",
        sets.iter().map(|(_, s)| s.lin_vel_error_mps.unwrap_or(0.0)).collect(),
    )
}

/// Stage 1's training curve: the windowed fall rate of three-leg and four-leg episodes
/// against env-steps (`alam report`), written as `dir/locomotion_falls.png`.
pub fn fall_curve(points: &[crate::curves::FallPoint], dir: &Path) -> Result<PathBuf, EvalError> {
    figure(dir, "locomotion_falls.png", |root| {
        let x_max = points.iter().map(|p| p.env_steps as f32 / 1e6).fold(0.0f32, f32::max).max(1e-3);
        let mut chart = axes(
            root,
            "Stage 1: fall rate of recent episodes by leg state",
            0.0f32..x_max * 1.02,
            0.0f32..1.05,
            ("env-steps, millions", "fall rate (last 256 episodes)"),
        )?;
        let series = [("three legs", LEG_COLORS[3], true), ("four legs", LEG_COLORS[0], false)];
        for (label, c, three) in series {
            let pts = points.iter().filter_map(|p| {
                let v = if three { p.three_leg } else { p.four_leg };
                v.map(|v| (p.env_steps as f32 / 1e6, v as f32))
            });
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
        Ok(())
    })
}

/// Stage 3's sample efficiency: the tracking error of its checkpoints (mean and median, log
/// scale) against env-steps (`alam report`), written as `dir/tracking_curve.png`.
pub fn tracking_curve(points: &[crate::curves::TrackingPoint], dir: &Path) -> Result<PathBuf, EvalError> {
    figure(dir, "tracking_curve.png", |root| {
        let x_max = points.iter().map(|p| p.env_steps as f32 / 1e6).fold(0.0f32, f32::max).max(1e-3);
        let cm = |v: Option<f64>| v.map(|v| (100.0 * v as f32).max(0.1));
        let all = points.iter().flat_map(|p| [cm(p.mean_error_m), cm(p.median_error_m)]).flatten();
        let (lo, hi) = all.fold((f32::INFINITY, 0.0f32), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (lo, hi) = if lo <= hi { (lo * 0.7, hi * 1.4) } else { (0.1, 100.0) };
        let goals = points.last().map_or(0, |p| p.goals);
        let mut chart = ChartBuilder::on(root)
            .caption(format!("Stage 3: goal-tracking error of its checkpoints ({goals} goals)"), CAPTION)
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0f32..x_max * 1.02, (lo..hi).log_scale())?;
        chart.configure_mesh().x_desc("env-steps, millions").y_desc("foot–goal error, cm").draw()?;
        let series = [("mean", LEG_COLORS[0], true), ("median", LEG_COLORS[1], false)];
        for (label, c, is_mean) in series {
            let pts: Vec<(f32, f32)> = points
                .iter()
                .filter_map(|p| {
                    cm(if is_mean { p.mean_error_m } else { p.median_error_m }).map(|v| (p.env_steps as f32 / 1e6, v))
                })
                .collect();
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
        Ok(())
    })
}

/// Writes every figure of the experiments in `results` into `dir`; returns the files.
pub fn write_all(results: &crate::Results, dir: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let mut files = Vec::new();
    if let Some(r) = &results.locomotion {
        files.push(figure(dir, "locomotion.png", |p| locomotion_bars(r, p))?);
    }
    if let Some(r) = &results.stand {
        files.push(figure(dir, "stand_com.png", |p| stand_com(r, p))?);
        let d: Vec<f32> = r.trials.iter().flat_map(|t| t.com_path.iter().map(|p| p[0].hypot(p[1]))).collect();
        let title = "Standing: CoM distance from its start (Fig. 4b)";
        files.push(figure(dir, "stand_distance.png", |p| histogram(p, title, "distance, m", &d, 30))?);
    }
    if let Some(r) = &results.tracking {
        files.push(figure(dir, "tracking_goals.png", |p| tracking_goals(r, p))?);
        files.push(figure(dir, "tracking_height.png", |p| tracking_height(r, p))?);
    }
    if let Some(r) = &results.shuttle {
        files.push(figure(dir, "shuttle_base.png", |p| shuttle_base(r, p))?);
    }
    if let Some(r) = &results.radial {
        files.push(figure(dir, "radial_time.png", |p| radial_time(r, p))?);
        files.push(figure(dir, "radial_paths.png", |p| radial_paths(r, p))?);
    }
    if let Some(r) = &results.far {
        files.push(figure(dir, "far_success.png", |p| far_success(r, p))?);
    }
    Ok(files)
}
