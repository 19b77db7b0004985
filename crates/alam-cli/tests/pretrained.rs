//! The shipped run, `assets/pretrained` (its `MANIFEST` says what it is): it evaluates, plays
//! and exports without training, and a short tracking eval still reaches the error it reached
//! when it was shipped, so a change that breaks loading it, its config or the observation
//! layout fails here.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn alam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_alam")).args(args).output().expect("runs alam")
}

fn pretrained() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pretrained").display().to_string()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("alam-pretrained-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn ok(out: &Output) {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
}

/// Goals of the short tracking eval, and what it must reach. Measured when the run was shipped
/// (MANIFEST; AMD EPYC, AVX2, release build, the deploy section in force): mean 1.96 cm,
/// median 2.04 cm, all 16 within 5 cm (the worst 3.40 cm), no fall.
/// A goal far off can sit on a knife edge where rounding decides between touching and stopping
/// at full reach (README, simulator notes), so on another CPU's kernels one goal may fail: the
/// checks allow that one and nothing more, which a broken load or observation layout (most
/// goals missed) cannot pass.
const GOALS: &str = "16";
const MEDIAN_ERROR_AT_MOST_M: f64 = 0.03;
const WITHIN_M: f64 = 0.05;
const GOALS_WITHIN_AT_LEAST: usize = 15;

#[test]
fn the_shipped_run_tracks_its_goals_plays_and_exports() {
    let (run, dir) = (pretrained(), scratch("run"));
    assert!(Path::new(&run).join("MANIFEST").is_file(), "assets/pretrained/MANIFEST");
    let eval = dir.join("eval");
    let out = alam(&[
        "eval",
        "--run",
        &run,
        "--experiment",
        "tracking",
        "--episodes",
        GOALS,
        "--out",
        eval.to_str().unwrap(),
    ]);
    ok(&out);
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(eval.join("results.json")).unwrap()).unwrap();
    let t = &results["tracking"];
    let median = t["median_error_m"].as_f64().expect("a median error");
    let within =
        t["trials"].as_array().unwrap().iter().filter(|g| g["error_m"].as_f64().is_some_and(|e| e <= WITHIN_M));
    let within = within.count();
    eprintln!(
        "shipped run, {GOALS} goals: mean {:.2} cm, median {:.2} cm, {within} within {WITHIN_M} m, falls {}",
        100.0 * t["mean_error_m"].as_f64().unwrap_or(f64::NAN),
        100.0 * median,
        t["falls"]
    );
    assert!(median <= MEDIAN_ERROR_AT_MOST_M, "median error {median} m > {MEDIAN_ERROR_AT_MOST_M} m: {t}");
    assert!(within >= GOALS_WITHIN_AT_LEAST, "{within} of {GOALS} goals within {WITHIN_M} m: {t}");

    let out = alam(&["play", "--run", &run, "--goal", "0.6,-0.3,0.3", "--seconds", "2", "--envs", "1", "--json"]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["final_goal_distance_m"].is_number(), "{v}");

    let export = dir.join("export");
    ok(&alam(&["export-weights", "--run", &run, "--out", export.to_str().unwrap()]));
    for f in
        ["locomotion.onnx", "manipulation.onnx", "locomotion.safetensors", "manipulation.safetensors", "policy.json"]
    {
        assert!(export.join(f).is_file(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 21: the shipped run's export driven in MuJoCo by `scripts/sim2sim_mujoco.py` from the
/// export alone (a few seconds of each experiment on alam's URDF), and its results.json read
/// back by `alam eval --compare`. The script also checks the ONNX graphs against policy.json's
/// test vectors. Set `ALAM_PYTHON` to use another interpreter than `python3`.
#[test]
#[ignore = "needs python3 with scripts/requirements.txt (mujoco, onnxruntime, numpy)"]
fn the_export_runs_in_mujoco_from_policy_json_alone() {
    let (run, dir) = (pretrained(), scratch("mujoco"));
    let export = dir.join("export");
    ok(&alam(&["export-weights", "--run", &run, "--out", export.to_str().unwrap()]));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/sim2sim_mujoco.py");
    let results = dir.join("mujoco.json");
    let python = std::env::var("ALAM_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .arg(&script)
        .arg(&export)
        .args(["--out", results.to_str().unwrap(), "--experiment", "locomotion,tracking,shuttle"])
        .args(["--locomotion-episodes", "4", "--four-leg-episodes", "4", "--seconds", "4", "--tracking-goals", "4"])
        .output()
        .unwrap_or_else(|e| panic!("{python}: {e}"));
    ok(&out);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&results).unwrap()).unwrap();
    let loco = &r["locomotion"];
    assert_eq!(loco["three_leg"]["episodes"], 4, "{loco}");
    assert_eq!(loco["four_leg"]["episodes"], 4, "{loco}");
    assert_eq!(loco["three_leg"]["by_leg"].as_object().map(|m| m.len()), Some(4), "{loco}");
    // Measured when written (MuJoCo 4.2.0): no falls, ‖v_xy error‖ 0.04–0.11 m/s, tracking
    // 1.2 cm on 4 goals, 10/10 shuttle touches. A layout or frame error would fall or miss.
    for set in ["three_leg", "four_leg"] {
        assert!(loco[set]["fall_rate"].as_f64().unwrap() <= 0.25, "{set}: {loco}");
        assert!(loco[set]["lin_vel_error_mps"].as_f64().unwrap() < 0.3, "{set}: {loco}");
    }
    let t = &r["tracking"];
    assert_eq!(t["trials"].as_array().map(Vec::len), Some(4));
    assert!(t["mean_error_m"].as_f64().is_some_and(|e| e < 0.05), "{}", t["mean_error_m"]);
    assert!(r["shuttle"]["mean_touches"].as_f64().unwrap() >= 2.0, "{}", r["shuttle"]);
    let out = alam(&["eval", "--compare", results.to_str().unwrap()]);
    ok(&out);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.lines().next().unwrap().contains("mujoco"), "{table}");
    assert!(table.lines().any(|l| l.starts_with("| tracking: mean error, cm |")), "{table}");
    let _ = std::fs::remove_dir_all(&dir);
}
