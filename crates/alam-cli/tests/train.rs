//! `alam train` end to end on `configs/smoke.toml`: stages, files, logs, resume, Ctrl-C, and
//! every bad-input path.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn alam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_alam")).args(args).output().expect("runs alam")
}

fn repo(path: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(path).display().to_string()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("alam-train-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn ok(out: &Output) {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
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

/// A clean failure after progress lines: non-zero exit, the last line the only `error:` line.
fn assert_clean_late_error(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure; stderr: {stderr}");
    let last = stderr.trim_end().lines().last().unwrap_or_default();
    assert!(last.starts_with("error:") && last.contains(needle), "last line should name {needle:?}: {stderr}");
    assert_eq!(stderr.matches("error:").count(), 1, "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// Topic → (schema name, schema encoding, message count).
type Channels = BTreeMap<String, (String, String, usize)>;
/// Topic → the JSON records logged there.
type Records = BTreeMap<String, Vec<serde_json::Value>>;

/// The channels of an MCAP file and its JSON records.
fn read_mcap(path: &Path) -> (Channels, Records) {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = Channels::new();
    let mut json = Records::new();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        let (name, enc) = msg.channel.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone())).unwrap_or_default();
        counts.entry(msg.channel.topic.clone()).or_insert((name, enc.clone(), 0)).2 += 1;
        if enc == "jsonschema" {
            json.entry(msg.channel.topic.clone()).or_default().push(serde_json::from_slice(&msg.data).unwrap());
        }
    }
    (counts, json)
}

#[test]
fn smoke_trains_all_three_stages_and_logs_them() {
    let out_dir = scratch("smoke");
    let out = alam(&["train", "--config", &repo("configs/smoke.toml"), "--out", out_dir.to_str().unwrap()]);
    ok(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("locomotion 1/"), "one line per iteration: {stderr}");
    for stage in ["locomotion", "adaptation", "manipulation"] {
        assert!(out_dir.join(stage).join("final").join("state.json").is_file(), "{stage} final checkpoint");
    }
    assert!(out_dir.join("locomotion/iter_000003").is_dir(), "periodic checkpoint");
    assert!(out_dir.join("config.toml").is_file());
    let (counts, json) = read_mcap(&out_dir.join("train.mcap"));
    let loco = &json["/train/locomotion"];
    assert_eq!(counts["/train/locomotion"].2, 6, "{counts:?}");
    assert_eq!(counts["/train/adaptation"].2, 4);
    assert_eq!(counts["/train/manipulation"].2, 4);
    // Each stage-3 checkpoint (iterations 2 and 4) gets a short tracking eval: the sample-efficiency curve.
    let evals = &json["/train/manipulation/checkpoint_eval"];
    assert_eq!(evals.iter().map(|r| r["iteration"].as_u64().unwrap()).collect::<Vec<_>>(), [2, 4], "{evals:?}");
    assert_eq!(evals[1]["env_steps"].as_u64(), Some(4 * 32 * 16), "{}", evals[1]);
    assert_eq!(evals[1]["goals"].as_u64(), Some(4));
    let falls = evals[1]["falls"].as_u64().unwrap();
    assert!(falls == 4 || evals[1]["mean_error_m"].as_f64().unwrap() > 0.0, "{}", evals[1]);
    // ... and its validation shuttle (`log.validation_shuttle_trials = 1`).
    assert_eq!(evals[1]["shuttle_trials"].as_u64(), Some(1), "{}", evals[1]);
    assert!(evals[1]["shuttle_completed"].as_u64().is_some_and(|n| n <= 1), "{}", evals[1]);
    // ... and its validation stand (`log.validation_stand_trials = 1`: FR's goal path).
    assert_eq!(evals[1]["stand_stayed_put"].as_array().map(Vec::len), Some(1), "{}", evals[1]);
    assert_eq!(evals[1]["stand_goal_distance_m"].as_array().map(Vec::len), Some(1), "{}", evals[1]);
    let out = alam(&["report", "--run", out_dir.to_str().unwrap()]);
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("stage 3, iteration 4"), "{out:?}");
    for f in ["locomotion_falls.png", "tracking_curve.png", "tracking_curve.csv"] {
        assert!(out_dir.join("report").join(f).is_file(), "{f}");
    }
    assert_eq!(counts["/train/locomotion"].1, "jsonschema");
    assert_eq!(counts["/log"].0, "foxglove.Log");
    assert_eq!(counts["/tf"].0, "foxglove.FrameTransforms");
    assert_eq!(counts["/robot/scene"].0, "foxglove.SceneUpdate");
    for k in
        ["mean_step_reward", "fall_rate", "policy_loss", "kl", "learning_rate", "action_std", "env_steps_per_second"]
    {
        assert!(loco[0].get(k).is_some(), "{k} in {}", loco[0]);
    }
    for term in ["lin_vel_xy_tracking", "gravitational_moment", "feet_area"] {
        assert!(loco[0]["terms"][term].is_number(), "{term} in {}", loco[0]);
    }

    // The trained run plays (leg selection, a fixed goal) and exports.
    let run = out_dir.to_str().unwrap();
    let mcap = out_dir.join("play.mcap");
    let out = alam(&[
        "play",
        "--run",
        run,
        "--goal",
        "0.6,0.1,0.3",
        "--seconds",
        "1",
        "--envs",
        "2",
        "--json",
        "--out",
        mcap.to_str().unwrap(),
    ]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["manipulation_leg_steps"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).sum::<u64>(), 100);
    assert!(v["min_goal_distance_m"].as_f64().unwrap() <= v["final_goal_distance_m"].as_f64().unwrap() + 1e-6);
    let (counts, _) = read_mcap(&mcap);
    assert_eq!(counts["/tf"].2, 50 * 2 + 1, "{counts:?}");
    let out = alam(&["export-weights", "--run", run]);
    ok(&out);
    for f in
        ["locomotion.onnx", "manipulation.onnx", "locomotion.safetensors", "manipulation.safetensors", "policy.json"]
    {
        assert!(out_dir.join("export").join(f).is_file(), "{f}");
    }
    // ... and evaluates: every experiment in short form, its files, its MCAPs, --compare.
    let out = alam(&["eval", "--run", run, "--config", &repo("configs/eval_smoke.toml")]);
    ok(&out);
    let eval_dir = out_dir.join("eval");
    for f in ["results.json", "results.md", "eval.toml", "stand_com.png", "tracking_goals.png", "radial_time.png"] {
        assert!(eval_dir.join(f).is_file(), "{f}");
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(eval_dir.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["tracking"]["trials"].as_array().unwrap().len(), 8);
    let command = results["command"].as_str().unwrap();
    assert!(command.contains("--config") && command.contains("eval.toml"), "{command}");
    let (counts, json) = read_mcap(&eval_dir.join("stand.mcap"));
    assert_eq!(json["/eval/stand"].len(), 2, "one record per trial");
    assert!(counts["/tf"].2 > 2 * 100, "{counts:?}");
    // The same numbers on one thread.
    let one = out_dir.join("eval1");
    let out = alam(&[
        "eval",
        "--run",
        run,
        "--config",
        &repo("configs/eval_smoke.toml"),
        "--threads",
        "1",
        "--out",
        one.to_str().unwrap(),
    ]);
    ok(&out);
    let mut again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("results.json")).unwrap()).unwrap();
    again["command"] = results["command"].clone();
    assert!(again == results, "eval results depend on the thread count");
    let out = alam(&["eval", "--compare", run, eval_dir.to_str().unwrap()]);
    ok(&out);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| tracking: mean error, cm |"), "{table}");
    let bad_cfg = write(&out_dir, "bad_eval.toml", "[radial]\ntimeout = 3\n");
    assert_clean_error(&alam(&["eval", "--run", run, "--config", &bad_cfg]), "radial");
    assert_clean_error(&alam(&["eval", "--run", run, "--episodes", "0"]), "--episodes");
    assert_clean_error(&alam(&["eval", "--run", "/nonexistent/run"]), "not a run folder");
    assert_clean_error(&alam(&["eval", "--compare", "/nonexistent/eval"]), "results.json");

    ctrl_c_stops_eval_and_play(&out_dir);

    let bad = alam(&["play", "--run", run, "--goal", "1,2"]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.starts_with("error:") && stderr.contains("--goal"), "{stderr}");
    assert_clean_error(&alam(&["export-weights", "--run", "/nonexistent/run"]), "not a run folder");

    // keep-best: refused where the run has no keep_best; with it, the checkpoint evals again
    // (the same record training logged, the deploy section unchanged) and final chosen.
    assert_clean_error(&alam(&["keep-best", "--run", run]), "manipulation.keep_best is false");
    assert_clean_error(&alam(&["keep-best", "--run", "/nonexistent/run"]), "not a run folder");
    let config = out_dir.join("config.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    let (head, stage3) = text.split_at(text.find("[manipulation]\n").unwrap());
    std::fs::write(&config, format!("{head}{}", stage3.replacen("keep_best = false", "keep_best = true", 1))).unwrap();
    let out = alam(&["keep-best", "--run", run]);
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("manipulation: keep_best: "), "{out:?}");
    let record = |dir: &str| -> serde_json::Value {
        serde_json::from_slice(
            &std::fs::read(out_dir.join("manipulation").join(dir).join("checkpoint_eval.json")).unwrap(),
        )
        .unwrap()
    };
    assert_eq!(record("iter_000002"), evals[0], "iteration 2 evaluated again as in training");
    let last = if out_dir.join("manipulation/last").is_dir() { "last" } else { "final" };
    assert_eq!(record(last), evals[1], "the last iteration evaluated again as in training");
}

/// Spawns `alam args`, waits for a stderr line starting with `ready` (None: 3 s), sends
/// SIGINT 1 s later; returns the exit status, stderr and the seconds from SIGINT to exit.
fn interrupt(args: &[&str], ready: Option<&str>) -> (std::process::ExitStatus, String, f64) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_alam")).args(args).stderr(Stdio::piped()).spawn().unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut seen = Vec::new();
    match ready {
        Some(ready) => {
            for line in lines.by_ref() {
                let line = line.unwrap();
                let found = line.starts_with(ready);
                seen.push(line);
                if found {
                    break;
                }
            }
            std::thread::sleep(std::time::Duration::from_secs(1));
        }
        None => std::thread::sleep(std::time::Duration::from_secs(3)),
    }
    Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    let t = std::time::Instant::now();
    seen.extend(lines.map(|l| l.unwrap()));
    let status = child.wait().unwrap();
    (status, seen.join("\n"), t.elapsed().as_secs_f64())
}

/// Ctrl-C stops a long eval within seconds with a non-zero exit: nothing written where no
/// experiment had finished, else the finished ones marked partial; `alam play` likewise keeps its log.
fn ctrl_c_stops_eval_and_play(run_dir: &Path) {
    let run = run_dir.to_str().unwrap();
    let long = std::fs::read_to_string(repo("configs/eval_smoke.toml")).unwrap().replace("goals = 8", "goals = 4000");
    let config = write(run_dir, "long_eval.toml", &long);
    let none = run_dir.join("eval_stopped");
    let args = ["eval", "--run", run, "--config", &config, "--experiment", "tracking", "--out", none.to_str().unwrap()];
    let (status, stderr, secs) = interrupt(&args, Some("tracking: running"));
    assert!(!status.success() && stderr.contains("interrupted (Ctrl-C) during tracking: nothing written"), "{stderr}");
    assert!(secs < 5.0, "stopped {secs:.1} s after SIGINT");
    assert!(!none.join("results.json").exists(), "no results.json for an eval stopped before any experiment ended");
    let part = run_dir.join("eval_partial");
    let args = [
        "eval",
        "--run",
        run,
        "--config",
        &config,
        "--experiment",
        "locomotion,tracking",
        "--out",
        part.to_str().unwrap(),
    ];
    let (status, stderr, secs) = interrupt(&args, Some("tracking: running"));
    assert!(!status.success() && stderr.contains("holds locomotion only"), "{stderr}");
    assert!(secs < 5.0, "stopped {secs:.1} s after SIGINT");
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(part.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["interrupted"], "tracking");
    assert!(results["locomotion"]["three_leg"]["episodes"].as_u64() == Some(8) && results["tracking"].is_null());
    assert!(std::fs::read_to_string(part.join("results.md")).unwrap().contains("**Partial**"));
    let scene = run_dir.join("play_stopped.mcap");
    let args = ["play", "--run", run, "--seconds", "5000", "--out", scene.to_str().unwrap()];
    let (status, stderr, secs) = interrupt(&args, None);
    assert!(!status.success() && stderr.contains("interrupted (Ctrl-C) after"), "{stderr}");
    assert!(secs < 5.0, "stopped {secs:.1} s after SIGINT");
    let (_, json) = read_mcap(&scene);
    assert_eq!(json["/summary"].len(), 1, "the log is finished with its summary");
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

#[test]
fn bad_configs_are_one_line_errors_naming_the_key() {
    let dir = scratch("bad-config");
    let out_dir = dir.join("run");
    let out = out_dir.to_str().unwrap();
    let missing = dir.join("nope.toml");
    assert_clean_error(&alam(&["train", "--config", missing.to_str().unwrap(), "--out", out]), "nope.toml");
    let malformed = write(&dir, "malformed.toml", "seed = 1\n[locomotion\nenvs = 3\n");
    assert_clean_error(&alam(&["train", "--config", &malformed, "--out", out]), "line 2");
    let unknown = write(&dir, "unknown.toml", "[locomotion.ppo]\nclipp = 0.2\n");
    let e = alam(&["train", "--config", &unknown, "--out", out]);
    assert_clean_error(&e, "locomotion.ppo");
    assert_clean_error(&e, "clipp");
    let range = write(&dir, "range.toml", "[manipulation.ppo]\ngamma = 1.5\n");
    assert_clean_error(&alam(&["train", "--config", &range, "--out", out]), "manipulation.ppo.gamma must be in (0, 1]");
    let wrong_type = write(&dir, "type.toml", "[task.sim]\ndt = \"fast\"\n");
    assert_clean_error(&alam(&["train", "--config", &wrong_type, "--out", out]), "task.sim.dt");
    assert!(!out_dir.exists(), "nothing written for a bad config");
}

#[test]
fn a_finished_run_is_not_overwritten_and_bad_checkpoints_are_clean_errors() {
    let dir = scratch("refuse");
    let out_dir = dir.join("run");
    let out = out_dir.to_str().unwrap();
    let smoke = repo("configs/smoke.toml");
    ok(&alam(&["train", "--config", &smoke, "--out", out]));
    let config_before = std::fs::read(out_dir.join("config.toml")).unwrap();
    let mcap_before = std::fs::read(out_dir.join("train.mcap")).unwrap();
    assert_clean_error(&alam(&["train", "--config", &smoke, "--out", out]), "already holds a finished run");
    assert_eq!(std::fs::read(out_dir.join("config.toml")).unwrap(), config_before, "config untouched");
    assert_eq!(std::fs::read(out_dir.join("train.mcap")).unwrap(), mcap_before, "log untouched");
    // A folder with other things in it is refused too.
    let other = write(&dir.join("other"), "notes.txt", "mine");
    let other_dir = Path::new(&other).parent().unwrap().to_str().unwrap().to_string();
    assert_clean_error(&alam(&["train", "--config", &smoke, "--out", &other_dir]), "holds no alam run");
    // --resume of a finished run does nothing and succeeds.
    ok(&alam(&["train", "--out", out, "--resume"]));
    // --resume where there is no run.
    assert_clean_error(&alam(&["train", "--out", dir.join("empty").to_str().unwrap(), "--resume"]), "holds no run");
    // A corrupt checkpoint: resuming the unfinished manipulation stage reads it.
    std::fs::remove_dir_all(out_dir.join("manipulation/final")).unwrap();
    std::fs::write(out_dir.join("manipulation/iter_000002/state.json"), "{ not json").unwrap();
    assert_clean_late_error(&alam(&["train", "--out", out, "--resume"]), "iter_000002/state.json");
    // A missing earlier stage for --stage.
    std::fs::remove_dir_all(out_dir.join("adaptation/final")).unwrap();
    let next = dir.join("next");
    let e =
        alam(&["train", "--config", &smoke, "--out", next.to_str().unwrap(), "--stage", "manipulation", "--from", out]);
    assert_clean_error(&e, "no finished adaptation stage");
    assert!(!next.exists(), "a refused start writes nothing");
    // --force starts over.
    ok(&alam(&["train", "--config", &smoke, "--out", out, "--force"]));
    assert!(out_dir.join("manipulation/final").is_dir());
    // A run of one stage on another's takes the earlier stages' final checkpoints along: it
    // is a whole run (eval reads it alone; a whole-run resume finds every stage finished).
    let next_dir = next.to_str().unwrap();
    ok(&alam(&["train", "--config", &smoke, "--out", next_dir, "--stage", "manipulation", "--from", out]));
    for stage in ["locomotion", "adaptation"] {
        let file = |run: &Path| std::fs::read(run.join(stage).join("final/state.json")).unwrap();
        assert_eq!(file(&next), file(&out_dir), "{stage}'s final checkpoint copied");
    }
    ok(&alam(&["train", "--out", next_dir, "--resume"]));
    let (eval_cfg, next_eval) = (repo("configs/eval_smoke.toml"), dir.join("next-eval"));
    ok(&alam(&[
        "eval",
        "--run",
        next_dir,
        "--config",
        &eval_cfg,
        "--experiment",
        "stand",
        "--out",
        next_eval.to_str().unwrap(),
    ]));
    ok(&alam(&["train", "--out", next_dir, "--resume", "--stage", "manipulation", "--from", out]));
    // One without them (trained before they came along) is never resumed as a whole run: that
    // would train stage 1 from scratch in its folder.
    for stage in ["locomotion", "adaptation"] {
        std::fs::remove_dir_all(next.join(stage)).unwrap();
    }
    assert_clean_error(&alam(&["train", "--out", next_dir, "--resume"]), "resume it with --stage manipulation --from");
    assert!(!next.join("locomotion").exists(), "a refused resume starts no stage");
}

/// Spawns `alam train --config config --out out_dir` and reads its stderr up to the first line
/// starting with `prefix`; returns the child and the rest of its stderr.
fn train_until(
    config: &str,
    out_dir: &Path,
    prefix: &str,
) -> (std::process::Child, std::io::Lines<BufReader<std::process::ChildStderr>>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_alam"))
        .args(["train", "--config", config, "--out", out_dir.to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    for line in lines.by_ref() {
        if line.unwrap().starts_with(prefix) {
            break;
        }
    }
    (child, lines)
}

#[test]
fn ctrl_c_saves_a_checkpoint_and_resume_finishes_the_run() {
    let dir = scratch("ctrl-c");
    let cfg =
        std::fs::read_to_string(repo("configs/smoke.toml")).unwrap().replace("iterations = 6", "iterations = 400");
    let config = write(&dir, "long.toml", &cfg);
    let out_dir = dir.join("run");
    let (mut child, lines) = train_until(&config, &out_dir, "locomotion 5/");
    Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    let rest: Vec<String> = lines.map(|l| l.unwrap()).collect();
    let status = child.wait().unwrap();
    assert!(status.success(), "exit 0 after Ctrl-C: {rest:?}");
    let last = rest.last().unwrap();
    assert!(last.contains("--resume"), "says how to resume: {rest:?}");
    let stopped: u64 = last.split("iteration ").nth(1).unwrap().split(';').next().unwrap().parse().unwrap();
    assert!(out_dir.join(format!("locomotion/iter_{stopped:06}")).is_dir(), "checkpoint at {stopped}");
    assert!(!out_dir.join("locomotion/final").exists());
    // Shorten the rest of stage 1 in the run's own config (a resumed run keeps that config).
    let resolved = std::fs::read_to_string(out_dir.join("config.toml")).unwrap();
    assert!(resolved.contains("iterations = 400"));
    let shorter = resolved.replace("iterations = 400", &format!("iterations = {}", stopped + 2));
    std::fs::write(out_dir.join("config.toml"), shorter).unwrap();
    let out = alam(&["train", "--out", out_dir.to_str().unwrap(), "--resume"]);
    ok(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&format!("locomotion {}/", stopped + 1)), "continues after {stopped}: {stderr}");
    assert!(out_dir.join("manipulation/final").is_dir());
}

/// A SIGKILLed run keeps its log: the resume finishes the killed run's `train.mcap.partial`
/// into `train.mcap` up to the checkpoint it goes on from and logs the rest into `train.2.mcap`,
/// so every iteration is in the run's logs exactly once.
#[test]
fn a_killed_run_keeps_its_log_and_every_iteration_is_logged_once() {
    let dir = scratch("sigkill");
    let cfg = std::fs::read_to_string(repo("configs/smoke.toml"))
        .unwrap()
        .replace("iterations = 6\nsave_every = 3", "iterations = 400\nsave_every = 5");
    assert!(cfg.contains("save_every = 5"));
    let config = write(&dir, "long.toml", &cfg);
    let out_dir = dir.join("run");
    let (mut child, _stderr) = train_until(&config, &out_dir, "locomotion 13/");
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(out_dir.join("train.mcap.partial").is_file() && !out_dir.join("train.mcap").exists());
    let resolved = std::fs::read_to_string(out_dir.join("config.toml")).unwrap();
    std::fs::write(out_dir.join("config.toml"), resolved.replace("iterations = 400", "iterations = 20")).unwrap();
    let out = alam(&["train", "--out", out_dir.to_str().unwrap(), "--resume"]);
    ok(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("the log of a killed run, finished as"), "{stderr}");
    assert!(!out_dir.join("train.mcap.partial").exists());
    let mut iterations = Vec::new();
    for name in ["train.mcap", "train.2.mcap"] {
        let (_, json) = read_mcap(&out_dir.join(name));
        iterations.extend(json["/train/locomotion"].iter().map(|r| r["iteration"].as_u64().unwrap()));
    }
    assert_eq!(iterations, (1..=20).collect::<Vec<u64>>(), "every iteration once, in order");
    assert!(!out_dir.join("train.3.mcap").exists());
}

/// `manipulation.keep_best` survives a kill after stage 3's final checkpoint was written: the
/// resume evaluates the final where its eval is missing and promotes the best checkpoint, as
/// the uninterrupted run would have; resuming again changes nothing.
#[test]
fn a_run_killed_before_keep_best_chose_makes_the_choice_on_resume() {
    let dir = scratch("keep-best-kill");
    let cfg = std::fs::read_to_string(repo("configs/smoke.toml"))
        .unwrap()
        .replace("[manipulation]\n", "[manipulation]\nkeep_best = true\n")
        .replace("validation_shuttle_trials = 1", "validation_shuttle_trials = 0");
    assert!(cfg.contains("keep_best = true") && cfg.contains("validation_shuttle_trials = 0"));
    let config = write(&dir, "keep-best.toml", &cfg);
    let out_dir = dir.join("run");
    ok(&alam(&["train", "--config", &config, "--out", out_dir.to_str().unwrap()]));
    let stage = out_dir.join("manipulation");
    let (fin, last, early) = (stage.join("final"), stage.join("last"), stage.join("iter_000002"));
    let eval_of = |d: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.join("checkpoint_eval.json")).unwrap()).unwrap()
    };
    // Back to the moment the last iteration (4) was saved as final, before its eval and the
    // choice, with iteration 2's eval made the best.
    if last.is_dir() {
        std::fs::remove_dir_all(&fin).unwrap();
        std::fs::rename(&last, &fin).unwrap();
    }
    std::fs::remove_file(fin.join("checkpoint_eval.json")).unwrap();
    let mut best = eval_of(&early);
    best["mean_error_m"] = 0.0.into();
    best["falls"] = 0.into();
    std::fs::write(early.join("checkpoint_eval.json"), best.to_string()).unwrap();
    for pass in ["resume", "resume again"] {
        let out = alam(&["train", "--out", out_dir.to_str().unwrap(), "--resume"]);
        ok(&out);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("keep_best: final is iteration 2"), "{pass}: {stderr}");
        assert_eq!(eval_of(&fin)["iteration"], 2, "{pass}: final is the best checkpoint");
        assert_eq!(eval_of(&last)["iteration"], 4, "{pass}: last is the last iteration, evaluated");
        assert_eq!(std::fs::read(fin.join("model.bpk")).unwrap(), std::fs::read(early.join("model.bpk")).unwrap());
    }
}

/// Stage 1 learns on the Go1: over 60 iterations of 256 envs the mean step reward and the
/// episode length at least double (measured: 4.4× and 6.1×; 23 s in release). The summed reward clipped at zero, no curriculum and episodes starting at zero
/// keep the figures comparable across changes of the default.
#[test]
fn locomotion_reward_rises_over_sixty_iterations() {
    let dir = scratch("learns");
    let config = write(
        &dir,
        "learn.toml",
        "seed = 2\n[task]\nonly_positive_rewards = true\nnegative_reward_sigma = 0.0\n\
         random_initial_episode_length = false\ncurriculum = { reach_ramp = [0.0, 0.0] }\n[locomotion]\nenvs = 256\niterations = 60\nsave_every = 1000\n\
         [locomotion.ppo.network]\nactor_hidden = [64, 64]\ncritic_hidden = [64, 64]\ninit_std = 0.5\n[log]\nscene_every = 0\n",
    );
    let out_dir = dir.join("run");
    let out = alam(&["train", "--config", &config, "--out", out_dir.to_str().unwrap(), "--stage", "locomotion"]);
    ok(&out);
    let (_, json) = read_mcap(&out_dir.join("train.mcap"));
    let loco = &json["/train/locomotion"];
    let mean = |r: &[serde_json::Value], k: &str| r.iter().filter_map(|v| v[k].as_f64()).sum::<f64>() / r.len() as f64;
    let (first, last) = (&loco[..5], &loco[loco.len() - 5..]);
    let (r0, r1) = (mean(first, "mean_step_reward"), mean(last, "mean_step_reward"));
    let (l0, l1) = (mean(first, "mean_episode_length"), mean(last, "mean_episode_length"));
    eprintln!("mean step reward {r0:.3e} → {r1:.3e}; episode length {l0:.0} → {l1:.0}");
    assert!(r1 > 2.0 * r0, "reward {r0} → {r1}");
    assert!(l1 > 2.0 * l0, "episode length {l0} → {l1}");
}

/// `alam train` as on a CPU without AMX-BF16, whatever this one has.
fn alam_without_amx(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_alam")).env("ALAM_AMX", "off").args(args).output().expect("runs alam")
}

#[test]
fn without_amx_bf16_is_refused_and_auto_trains_exactly_as_f32() {
    let dir = scratch("no-amx");
    let smoke = std::fs::read_to_string(repo("configs/smoke.toml")).unwrap();
    assert_eq!(smoke.matches("matmul = \"auto\"").count(), 2, "smoke.toml sets both PPO stages to auto");
    let bf16 = write(&dir, "bf16.toml", &smoke.replace("matmul = \"auto\"", "matmul = \"bf16\""));
    // Nor do stage 3's checkpoint evals change what it trains: the f32 run has none.
    assert!(
        ["tracking_curve_goals = 4", "validation_shuttle_trials = 1", "validation_stand_trials = 1"]
            .iter()
            .all(|k| smoke.contains(k))
    );
    let f32 = smoke
        .replace("matmul = \"auto\"", "matmul = \"f32\"")
        .replace("tracking_curve_goals = 4", "tracking_curve_goals = 0")
        .replace("validation_shuttle_trials = 1", "validation_shuttle_trials = 0")
        .replace("validation_stand_trials = 1", "validation_stand_trials = 0");
    let f32 = write(&dir, "f32.toml", &f32);
    let refused = dir.join("refused");
    assert_clean_error(
        &alam_without_amx(&["train", "--config", &bf16, "--out", refused.to_str().unwrap()]),
        "locomotion.ppo.matmul = \"bf16\" needs a CPU with AMX-BF16",
    );
    assert!(!refused.exists(), "nothing written for a config this machine cannot run");
    // `auto` without AMX is f32: the same weights, bit for bit, as a config asking for f32.
    let (auto, plain) = (dir.join("auto"), dir.join("f32"));
    ok(&alam_without_amx(&["train", "--config", &repo("configs/smoke.toml"), "--out", auto.to_str().unwrap()]));
    ok(&alam(&["train", "--config", &f32, "--out", plain.to_str().unwrap()]));
    // The exported weights (the checkpoints' parameter ids are random): the locomotion policy
    // with its adaptation module, and the manipulation policy.
    let export = |run: &Path| {
        ok(&alam(&["export-weights", "--run", run.to_str().unwrap(), "--format", "safetensors"]));
        let read = |name: &str| std::fs::read(run.join("export").join(name)).unwrap();
        [read("locomotion.safetensors"), read("manipulation.safetensors")]
    };
    assert!(
        export(&auto) == export(&plain),
        "auto without AMX (with checkpoint evals) trained other weights than f32 (without)"
    );
}
