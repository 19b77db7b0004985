//! `results.json`, `results.md` (with the command that reproduces it and the settings), the
//! figures, and the side-by-side table of several evals (`alam eval --compare`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use alam_robot::LEG_NAMES;
use alam_train::run::write_atomically;

use crate::radial::ANGLES;
use crate::{EvalError, Results};

/// The eval settings file written beside the results; the printed command reads it.
pub const CONFIG_FILE: &str = "eval.toml";
/// The results file.
pub const RESULTS_FILE: &str = "results.json";

fn write(path: PathBuf, bytes: &[u8]) -> Result<PathBuf, EvalError> {
    write_atomically(&path, bytes).map_err(|e| EvalError::Write(path.clone(), e.to_string()))?;
    Ok(path)
}

/// Writes `eval.toml`, `results.json`, `results.md`, the figures and (locomotion) every
/// episode's `locomotion_episodes.csv` into `out`; returns the files.
pub fn write_report(results: &Results, out: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let json = serde_json::to_vec_pretty(results).expect("results serialise");
    let mut files = vec![
        write(out.join(CONFIG_FILE), results.config.to_toml().as_bytes())?,
        write(out.join(RESULTS_FILE), &json)?,
        write(out.join("results.md"), markdown(results).as_bytes())?,
    ];
    if let Some(l) = &results.locomotion {
        let mut csv = format!("{}\n", crate::locomotion::EpisodeRecord::CSV_HEADER);
        for e in &l.episodes {
            csv.push_str(&e.csv_row());
            csv.push('\n');
        }
        files.push(write(out.join("locomotion_episodes.csv"), csv.as_bytes())?);
    }
    files.extend(crate::figures::write_all(results, out)?);
    Ok(files)
}

fn cm(v: Option<f32>) -> String {
    v.map_or("–".into(), |v| format!("{:.2}", v * 100.0))
}

fn num(v: Option<f32>) -> String {
    v.map_or("–".into(), |v| format!("{v:.3}"))
}

fn secs(v: Option<f32>) -> String {
    v.map_or("–".into(), |v| format!("{v:.2}"))
}

/// One headline figure per row: (metric, value, the paper's figure).
pub fn headlines(r: &Results) -> Vec<(&'static str, String, &'static str)> {
    let mut rows = Vec::new();
    if let Some(l) = &r.locomotion {
        rows.push(("locomotion: three-leg fall rate", format!("{:.3}", l.three_leg.fall_rate), "–"));
        rows.push(("locomotion: four-leg fall rate", format!("{:.3}", l.four_leg.fall_rate), "–"));
        if let Some(h) = &l.hand_over {
            rows.push(("locomotion: three-leg fall rate with hand-overs", format!("{:.3}", h.fall_rate), "–"));
        }
        rows.push(("locomotion: three-leg ‖v_xy error‖, m/s", num(l.three_leg.lin_vel_error_mps), "–"));
        rows.push(("locomotion: four-leg ‖v_xy error‖, m/s", num(l.four_leg.lin_vel_error_mps), "–"));
        let worst = l.worst_heading().map_or("–".into(), |(leg, h, e)| format!("{e:.3} ({leg} lifted, {h})"));
        rows.push(("locomotion: three-leg ‖v_xy error‖, worst leg and heading, m/s", worst, "–"));
    }
    if let Some(s) = &r.stand {
        rows.push(("stand: CoM mean distance from start, cm", cm(Some(s.com_mean_distance_m)), "lowest of 4 methods"));
        rows.push(("stand: CoM max distance from start, cm", cm(Some(s.com_max_distance_m)), "–"));
        rows.push((
            "stand: trials whose base stayed put",
            format!("{}/{}", s.stayed_put, s.trials.len()),
            "ALaM, Naive: all",
        ));
    }
    if let Some(t) = &r.tracking {
        rows.push(("tracking: mean error, cm", cm(t.mean_error_m), "2.12 (fixed leg 4.3)"));
        rows.push(("tracking: goals ending in a fall", format!("{}/{}", t.falls, t.trials.len()), "–"));
    }
    if let Some(s) = &r.shuttle {
        rows.push(("shuttle: time for all touches, s", secs(s.mean_total_seconds), "28.76 (fixed leg 42.2)"));
        rows.push(("shuttle: trials completed", format!("{}/{}", s.completed, s.trials.len()), "–"));
    }
    if let Some(s) = &r.radial {
        rows.push(("radial: mean time to touch, s", secs(s.mean_seconds), "Fig. 6"));
        rows.push(("radial: goals touched", format!("{}/{}", s.reached, s.trials.len()), "–"));
    }
    if let Some(f) = &r.far {
        rows.push(("far: success rate", format!("{:.2}", f.success_rate), "flat in distance (Fig. 7)"));
        rows.push((
            "far: success rate beyond training distance",
            format!("{:.2}", f.success_rate_beyond_training),
            "–",
        ));
    }
    rows
}

/// The Markdown report.
pub fn markdown(r: &Results) -> String {
    let mut md = String::new();
    let w = &mut md;
    let _ = writeln!(w, "# alam eval\n");
    let _ = writeln!(w, "Reproduce every number below with:\n\n```\n{}\n```\n", r.command);
    let _ = writeln!(
        w,
        "Policy: {} · alam {} · domain parameters nominal, no observation noise, every env starting \
         in the default pose at its origin facing +x. Touches, errors and successes are measured on \
         the simulated manipulation foot.\n",
        r.policy, r.alam_version
    );
    if let Some(e) = r.interrupted {
        let _ = writeln!(
            w,
            "**Partial**: stopped (Ctrl-C) during {}; it and the experiments after it are missing.\n",
            e.name()
        );
    }
    let _ = writeln!(w, "## Summary\n\n| metric | this run | paper (ALaM) |\n|---|---|---|");
    for (m, v, p) in headlines(r) {
        let _ = writeln!(w, "| {m} | {v} | {p} |");
    }
    if let Some(l) = &r.locomotion {
        let _ = writeln!(w, "\n## Locomotion policy alone (§3.2: `locomotion.png`)\n");
        let _ = writeln!(w, "Actor: {}.\n", l.actor);
        let _ = writeln!(
            w,
            "Forward / backward / sideways: the ‖v_xy error‖ over the steps whose commanded v_xy is at least \
             {} m/s and within 45° of +x, −x or ±y.\n",
            crate::locomotion::HEADING_MIN_SPEED
        );
        let _ = writeln!(
            w,
            "| legs | episodes | fall rate | mean survival, s | ‖v_xy error‖, m/s | forward / backward / sideways, m/s | yaw-rate error, rad/s | CoM drift (zero command), cm |"
        );
        let _ = writeln!(w, "|---|---|---|---|---|---|---|---|");
        let mut row = |name: &str, s: &crate::locomotion::LegSetResult| {
            let h = &s.lin_vel_error_by_heading;
            let _ = writeln!(
                w,
                "| {name} | {} | {:.3} | {:.1} | {} | {} / {} / {} | {} | {} |",
                s.episodes,
                s.fall_rate,
                s.mean_survival_s,
                num(s.lin_vel_error_mps),
                num(h.forward),
                num(h.backward),
                num(h.sideways),
                num(s.yaw_rate_error_radps),
                cm(s.com_drift_m)
            );
        };
        // A set's row, then one per leg (named `{before}{leg}{after}`) where it is split by leg.
        let mut rows = |name: &str, (before, after): (&str, &str), s: &crate::locomotion::LegSetResult| {
            row(name, s);
            for leg in LEG_NAMES {
                if let Some(b) = s.by_leg.as_ref().and_then(|b| b.get(leg)) {
                    row(&format!("{before}{leg}{after}"), b);
                }
            }
        };
        rows("three (all)", ("three, ", " lifted"), &l.three_leg);
        rows("four", ("", ""), &l.four_leg);
        if let Some(h) = &l.hand_over {
            rows("three, hand-overs (all)", ("three, hand-overs, ", " first"), h);
        }
    }
    if let Some(s) = &r.stand {
        let _ = writeln!(w, "\n## Standing with a moving leg (§4.2, Fig. 4: `stand_com.png`, `stand_distance.png`)\n");
        let _ = writeln!(
            w,
            "| trial | leg | CoM mean, cm | CoM max, cm | base max, cm | stayed put | fell | foot–goal mean after {} s, cm | foot–goal mean, whole trial, cm |",
            s.settle_seconds
        );
        let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|");
        for (k, t) in s.trials.iter().enumerate() {
            let _ = writeln!(
                w,
                "| {k} | {} | {} | {} | {} | {} | {} | {} | {} |",
                t.leg,
                cm(Some(t.com_mean_distance_m)),
                cm(Some(t.com_max_distance_m)),
                cm(Some(t.base_max_displacement_m)),
                t.stayed_put,
                t.fell,
                cm(t.mean_goal_distance_m),
                cm(t.mean_goal_distance_whole_m)
            );
        }
    }
    if let Some(t) = &r.tracking {
        let _ = writeln!(w, "\n## Goal-tracking error (§4.3, Fig. 5: `tracking_goals.png`, `tracking_height.png`)\n");
        let _ = writeln!(
            w,
            "{} goals; mean {} cm, median {} cm, 90th percentile {} cm; {} ended in a fall.\n",
            t.trials.len(),
            cm(t.mean_error_m),
            cm(t.median_error_m),
            cm(t.p90_error_m),
            t.falls
        );
        let _ = writeln!(w, "| goal height, m | goals | mean error, cm |\n|---|---|---|");
        for b in &t.by_height {
            let _ = writeln!(w, "| {:.1}–{:.1} | {} | {} |", b.from_m, b.to_m, b.goals, cm(b.mean_error_m));
        }
        // Where the falls come from: hand-overs of the manipulation leg are a known cause.
        let falls: Vec<_> = t.trials.iter().filter_map(|t| t.fall.as_ref()).collect();
        let after_switch = falls.iter().filter(|f| f.since_leg_switch_s.is_some_and(|s| s <= 1.5)).count();
        let switches: u32 = t.trials.iter().map(|t| t.leg_switches).sum();
        let _ = writeln!(
            w,
            "\nChanges of the manipulation leg: {:.2} per goal; {after_switch} of the {} falls came within 1.5 s of one \
             (each fall's last step: `fall` in `results.json`).",
            switches as f32 / t.trials.len().max(1) as f32,
            falls.len()
        );
    }
    if let Some(s) = &r.shuttle {
        let _ = writeln!(w, "\n## Shuttle run (§4.4.1: `shuttle_base.png`)\n");
        let _ = writeln!(w, "| trial | touches | time for all, s | legs, in order | fell |\n|---|---|---|---|---|");
        for (k, t) in s.trials.iter().enumerate() {
            let legs: Vec<&str> = t.touches.iter().map(|t| t.leg.as_str()).collect();
            let _ = writeln!(
                w,
                "| {k} | {}/{} | {} | {} | {} |",
                t.touches.len(),
                t.goals.len(),
                secs(t.completion_seconds()),
                legs.join(" "),
                t.fell
            );
        }
        let by_leg: Vec<String> = LEG_NAMES.iter().zip(s.touches_by_leg).map(|(l, n)| format!("{l} {n}")).collect();
        let _ = writeln!(w, "\nTouches by leg: {}.", by_leg.join(", "));
    }
    if let Some(s) = &r.radial {
        let _ = writeln!(w, "\n## Radial reach (§4.4.2, Fig. 6: `radial_time.png`, `radial_paths.png`)\n");
        let _ = writeln!(w, "Mean time to touch, s (– : not reached within the time-out), by distance and angle:\n");
        let header: Vec<String> = (0..ANGLES).map(|k| format!("{}°", k * 30)).collect();
        let _ = writeln!(w, "| distance | {} | reached |", header.join(" | "));
        let _ = writeln!(w, "|---|{}---|", "---|".repeat(ANGLES));
        for (ring, (times, r)) in s.goal_mean_seconds().chunks(ANGLES).zip(&s.rings).enumerate() {
            let cells: Vec<String> = times.iter().map(|&t| secs(t)).collect();
            let _ = writeln!(w, "| {} m | {} | {}/{} |", ring + 1, cells.join(" | "), r.reached, r.trials);
        }
    }
    if let Some(f) = &r.far {
        let _ = writeln!(w, "\n## Far goals (§4.5, Fig. 7: `far_success.png`)\n");
        let _ = writeln!(w, "| distance, m | trials | successes | falls | success rate | mean time, s |");
        let _ = writeln!(w, "|---|---|---|---|---|---|");
        for row in &f.rows {
            let _ = writeln!(
                w,
                "| {:.1} | {} | {} | {} | {:.2} | {} |",
                row.distance_m,
                row.trials,
                row.successes,
                row.falls,
                row.success_rate,
                secs(row.mean_seconds)
            );
        }
    }
    let _ = writeln!(w, "\n## Settings (`{CONFIG_FILE}`)\n\n```toml\n{}```", r.config.to_toml());
    md
}

/// Reads a results file, the results of an eval folder, or those of a run folder's default
/// eval folder `eval/`.
pub fn read_results(dir: &Path) -> Result<Results, EvalError> {
    let direct = dir.join(RESULTS_FILE);
    let path = if dir.is_file() {
        dir.to_path_buf()
    } else if direct.is_file() {
        direct
    } else {
        dir.join("eval").join(RESULTS_FILE)
    };
    let text = std::fs::read_to_string(&path)
        .map_err(|e| EvalError::Read(path.clone(), format!("{e} (run `alam eval --run RUN` first)")))?;
    serde_json::from_str(&text).map_err(|e| EvalError::Read(path.clone(), format!("not an alam results file: {e}")))
}

/// One Markdown table of the headline figures of several evals (eval or run folders, or
/// results files such as `scripts/sim2sim_mujoco.py`'s), a column each, headed by where it
/// came from and the simulator that measured it.
pub fn compare(dirs: &[PathBuf]) -> Result<String, EvalError> {
    let all: Vec<Results> = dirs.iter().map(|d| read_results(d)).collect::<Result<_, _>>()?;
    let mut metrics: Vec<&'static str> = Vec::new();
    let tables: Vec<Vec<(&'static str, String, &'static str)>> = all.iter().map(headlines).collect();
    let mut paper = std::collections::HashMap::new();
    for t in &tables {
        for (m, _, p) in t {
            if !metrics.contains(m) {
                metrics.push(m);
                paper.insert(*m, *p);
            }
        }
    }
    let mut md = String::new();
    let names: Vec<String> = dirs
        .iter()
        .zip(&all)
        .map(|(d, r)| format!("`{}` ({})", d.display(), r.simulator.as_deref().unwrap_or("rapier")))
        .collect();
    let _ = writeln!(md, "| metric | {} | paper (ALaM) |", names.join(" | "));
    let _ = writeln!(md, "|---|{}---|", "---|".repeat(dirs.len()));
    for m in metrics {
        let cells: Vec<String> = tables
            .iter()
            .map(|t| t.iter().find(|(k, _, _)| *k == m).map_or("–".to_string(), |(_, v, _)| v.clone()))
            .collect();
        let _ = writeln!(md, "| {m} | {} | {} |", cells.join(" | "), paper[m]);
    }
    Ok(md)
}
