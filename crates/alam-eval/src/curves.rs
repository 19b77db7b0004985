//! Training curves from a run's `train.mcap` files (`alam report`): stage 1's fall rate on three
//! legs and on four against env-steps, as a PNG, and the points as CSV.

use std::path::{Path, PathBuf};

use crate::EvalError;
use alam_train::RunDir;

/// One logged locomotion iteration: env-steps, and the windowed fall rates of three-leg and
/// four-leg episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FallPoint {
    /// Iteration.
    pub iteration: u64,
    /// Env-steps trained so far.
    pub env_steps: u64,
    /// Three-leg episodes' fall rate over the log's window (None: none ended yet).
    pub three_leg: Option<f64>,
    /// Four-leg episodes' fall rate over the window.
    pub four_leg: Option<f64>,
}

/// Stage 1's fall-rate points of every log of `run`, by iteration (a resumed run's repeats of
/// an iteration keep the latest).
pub fn locomotion_falls(run: &RunDir) -> Result<Vec<FallPoint>, EvalError> {
    let mut points: Vec<FallPoint> = Vec::new();
    for file in run.log_files() {
        let records = alam_log::read_json_records(&file, "/train/locomotion")
            .map_err(|e| EvalError::Read(file.clone(), e.to_string()))?;
        for r in records {
            let rate = |kind: &str| r[kind]["fall_rate"].as_f64();
            let p = FallPoint {
                iteration: r["iteration"].as_u64().unwrap_or(0),
                env_steps: r["env_steps"].as_u64().unwrap_or(0),
                three_leg: rate("three_leg"),
                four_leg: rate("four_leg"),
            };
            points.retain(|q| q.iteration != p.iteration);
            points.push(p);
        }
    }
    points.sort_by_key(|p| p.iteration);
    if points.is_empty() {
        return Err(EvalError::Setup(format!(
            "{}: no /train/locomotion records in its train.mcap files",
            run.path.display()
        )));
    }
    Ok(points)
}

/// Writes `locomotion_falls.png` and `locomotion_falls.csv` into `out`; returns the files.
pub fn write_report(points: &[FallPoint], out: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.4}"));
    let mut csv = String::from("iteration,env_steps,three_leg_fall_rate,four_leg_fall_rate\n");
    for p in points {
        csv.push_str(&format!("{},{},{},{}\n", p.iteration, p.env_steps, opt(p.three_leg), opt(p.four_leg)));
    }
    let csv_path = out.join("locomotion_falls.csv");
    alam_train::run::write_atomically(&csv_path, csv.as_bytes())
        .map_err(|e| EvalError::Write(csv_path.clone(), e.to_string()))?;
    let png = crate::figures::fall_curve(points, out)?;
    Ok(vec![png, csv_path])
}
