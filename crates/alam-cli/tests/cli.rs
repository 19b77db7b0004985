//! The `alam` binary end to end: outputs, files and error paths.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn alam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_alam")).args(args).output().expect("runs alam")
}

fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures").join(name).display().to_string()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("alam-cli-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A clean failure: non-zero exit, one `error:` line naming `needle`, no panic.
fn assert_clean_error(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, got success; stderr: {stderr}");
    assert!(stderr.starts_with("error:"), "stderr: {stderr}");
    assert!(stderr.contains(needle), "stderr should name {needle:?}: {stderr}");
    assert!(!stderr.contains("panicked") && !stderr.contains("backtrace"), "stderr: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
}

#[test]
fn play_zero_policy_stands_and_prints_a_json_summary() {
    let out = alam(&["play", "--policy", "zero", "--seconds", "2", "--envs", "2", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["falls"], 0);
    assert_eq!(v["envs"], 2);
    let h = v["trunk_height_mean"].as_f64().unwrap();
    assert!((0.26..0.34).contains(&h), "{v}");
    assert!(v["mean_feet_in_contact"].as_f64().unwrap() > 3.5, "{v}");
    assert!(v["max_joint_drift_m"].as_f64().unwrap() < 1e-2, "{v}");
}

#[test]
fn play_writes_an_mcap_scene_that_reads_back() {
    let dir = scratch("mcap");
    let path = dir.join("run.mcap");
    let out = alam(&["play", "--seconds", "0.5", "--envs", "2", "--out", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!dir.join("run.mcap.partial").exists(), "the partial file was renamed");
    let bytes = std::fs::read(&path).unwrap();
    let mut counts = std::collections::BTreeMap::<String, (String, usize)>::new();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        let schema = msg.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        counts.entry(msg.channel.topic.clone()).or_insert((schema, 0)).1 += 1;
    }
    // 0.5 s at 50 Hz = 25 policy steps × 2 envs of link frames, plus the env origins.
    assert_eq!(counts["/tf"], ("foxglove.FrameTransforms".to_string(), 25 * 2 + 1));
    assert_eq!(counts["/robot/scene"], ("foxglove.SceneUpdate".to_string(), 1));
    assert_eq!(counts["/summary"], ("summary".to_string(), 1));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn play_with_an_unwritable_out_path_is_a_clean_error() {
    let dir = scratch("badout");
    let path = dir.join("missing-dir").join("run.mcap");
    let out = alam(&["play", "--seconds", "0.1", "--out", path.to_str().unwrap()]);
    assert_clean_error(&out, "--out");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_malformed_urdf_is_a_clean_error() {
    let path = fixture("malformed.urdf");
    let out = alam(&["--urdf", &path, "play", "--seconds", "0.1"]);
    assert_clean_error(&out, "malformed URDF");
    assert_clean_error(&out, "malformed.urdf");
}

#[test]
fn a_urdf_missing_a_joint_names_it() {
    let out = alam(&["--urdf", &fixture("missing_calf_joint.urdf"), "play", "--seconds", "0.1"]);
    assert_clean_error(&out, "RL_calf_joint");
}

#[test]
fn a_missing_urdf_file_is_a_clean_error() {
    let out = alam(&["--urdf", "/nonexistent/go1.urdf", "play"]);
    assert_clean_error(&out, "/nonexistent/go1.urdf");
}

#[test]
fn bad_flags_are_clean_errors() {
    assert_clean_error(&alam(&["bench", "sim", "--envs", "0"]), "--envs");
    assert_clean_error(&alam(&["play", "--seconds=-1"]), "--seconds");
    assert_clean_error(&alam(&["bench", "sim", "--threads", "0"]), "--threads");
}

#[test]
fn bench_sim_prints_one_json_object() {
    let out =
        alam(&["bench", "sim", "--envs", "4", "--seconds", "0.1", "--repeats", "1", "--threads", "1,2", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert!(rows[0]["physics_steps_per_s"].as_f64().unwrap() > 0.0);
    assert!(v["scaling"].as_f64().is_some());
}

#[test]
fn obs_layout_prints_every_policy_input() {
    let out = alam(&["obs-layout"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("locomotion (65 values)") && text.contains("privileged (20 values)"), "{text}");
    assert!(text.contains("projected_goal_base"), "{text}");
    let out = alam(&["obs-layout", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v[0]["name"], "locomotion");
    let sizes: u64 = v[0]["terms"].as_array().unwrap().iter().map(|t| t["size"].as_u64().unwrap()).sum();
    assert_eq!(sizes, 65);
}

#[test]
fn rewards_shows_every_term_in_force_with_its_source() {
    let out = alam(&["rewards", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let term = |p: usize, name: &str| {
        v[p]["terms"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == name)
            .cloned()
            .unwrap_or_else(|| panic!("{name}"))
    };
    // The embedded default sets the one term of ours; the paper's keep Table 2's weights.
    let contact = term(0, "manipulation_foot_contact");
    assert_eq!((contact["weight"].as_f64(), contact["default_weight"].as_f64()), (Some(-1.0), Some(0.0)), "{contact}");
    let moment = term(0, "gravitational_moment");
    assert_eq!(moment["weight"], moment["default_weight"]);
    assert_eq!(moment["constant"], serde_json::json!(["sigma_g", 10.0]));
    assert_eq!(term(1, "joint_acc")["source"], "Table 2's −8e-4 (Table 3 prints −1)");
    assert_eq!(v[1]["terms"].as_array().unwrap().len(), 13, "Table 3's eleven terms, goal_progress, base_yaw_rate");
    assert_eq!(term(1, "goal_progress")["source"], "ours (not in the paper)");
    let yaw = term(1, "base_yaw_rate");
    assert_eq!((yaw["weight"].as_f64(), yaw["source"].as_str()), (Some(0.0), Some("ours (not in the paper)")), "{yaw}");
    assert!(v[1]["joints"].as_str().unwrap().contains("manipulation leg's joints only"), "{}", v[1]["joints"]);
    let naive = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/naive.toml");
    let text =
        String::from_utf8_lossy(&alam(&["rewards", "--config", &naive.display().to_string()]).stdout).to_string();
    assert!(text.contains("tracking_lin_vel") && text.contains("legged_gym"), "{text}");
    assert_clean_error(&alam(&["rewards", "--run", "/nonexistent-run"]), "--run");
}

#[test]
fn bench_learner_reports_update_speed_and_its_split() {
    let out = alam(&["bench", "learner", "--mini-batch", "256", "--repeats", "1", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let u = &v["updates"][0];
    assert_eq!(u["mini_batch"], 256);
    assert!(u["samples_per_second"].as_f64().unwrap() > 0.0);
    let shares: f64 =
        ["forward_share", "backward_share", "optimizer_share"].iter().map(|k| u[k].as_f64().unwrap()).sum();
    assert!((shares - 1.0).abs() < 1e-6, "{u}");
    assert!(v["inference_ms"].as_f64().unwrap() > 0.0);
}
