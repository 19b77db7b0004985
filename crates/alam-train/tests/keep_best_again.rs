//! `keep_best_again`: fresh checkpoint evals replace the old records and pick `final` again,
//! with a promoted final first put back as the last iteration.

use std::path::Path;

use alam_train::run::CHECKPOINT_EVAL;
use alam_train::{RunDir, Stage, TrainConfig, keep_best_again};
use serde_json::{Value, json};

/// A checkpoint folder whose model file says `tag`, with an eval record of `iteration`.
fn checkpoint(dir: &Path, tag: &str, iteration: u64) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("model.bpk"), tag).unwrap();
    let record = json!({ "iteration": iteration, "mean_error_m": 0.02, "falls": 0, "goals": 200 });
    std::fs::write(dir.join(CHECKPOINT_EVAL), record.to_string()).unwrap();
}

fn model_tag(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("model.bpk")).unwrap()
}

#[test]
fn fresh_checkpoint_evals_choose_final_again_and_undo_the_old_promotion() {
    let run = RunDir::new(std::env::temp_dir().join(format!("alam-keep-best-again-{}", std::process::id())));
    let _ = std::fs::remove_dir_all(&run.path);
    let mut cfg = TrainConfig::embedded_default();
    cfg.manipulation.iterations = 150;
    run.prepare_fresh(&cfg, false).unwrap();
    let stage = Stage::Manipulation;
    for s in [Stage::Locomotion, Stage::Adaptation] {
        checkpoint(&run.final_checkpoint(s), s.name(), 0);
    }
    // As training left it: 50 was best and promoted, the last iteration (150) is in last/.
    checkpoint(&run.checkpoint(stage, 50), "50", 50);
    checkpoint(&run.checkpoint(stage, 100), "100", 100);
    checkpoint(&run.final_checkpoint(stage), "50", 50);
    checkpoint(&run.last_checkpoint(stage), "150", 150);

    // Under the new settings the last iteration tracks best and 50 falls.
    let error = |iteration: u64| match iteration {
        50 => (0.015, 9),
        100 => (0.025, 0),
        _ => (0.012, 0),
    };
    let mut seen = Vec::new();
    let mut evaluate = |saved: &alam_train::SavedCheckpoint| -> Option<Value> {
        seen.push((saved.iteration, model_tag(saved.dir), saved.env_steps));
        let (e, falls) = error(saved.iteration);
        Some(json!({ "mean_error_m": e, "falls": falls, "goals": 200 }))
    };
    keep_best_again(&run, &mut evaluate, &mut |_| {}).unwrap();
    let batch = cfg.manipulation.batch();
    assert_eq!(
        seen,
        vec![(50, "50".into(), 50 * batch), (100, "100".into(), 100 * batch), (150, "150".into(), 150 * batch)],
        "every checkpoint once, final as the last iteration"
    );
    let fin = run.final_checkpoint(stage);
    assert_eq!(model_tag(&fin), "150");
    assert!(!run.last_checkpoint(stage).exists(), "the last iteration is final: no last/");
    assert_eq!(RunDir::checkpoint_eval(&fin).unwrap()["mean_error_m"], 0.012);
    assert_eq!(RunDir::checkpoint_eval(&run.checkpoint(stage, 50)).unwrap()["falls"], 9, "records replaced");

    // Again with 100 best: it is promoted, the last iteration goes back to last/.
    let mut evaluate = |saved: &alam_train::SavedCheckpoint| -> Option<Value> {
        let e = if saved.iteration == 100 { 0.01 } else { 0.02 };
        Some(json!({ "mean_error_m": e, "falls": 0, "goals": 200 }))
    };
    keep_best_again(&run, &mut evaluate, &mut |_| {}).unwrap();
    assert_eq!((model_tag(&fin), model_tag(&run.last_checkpoint(stage))), ("100".into(), "150".into()));

    // A failed eval is an error naming the checkpoint, and leaves the run as it was.
    let err = keep_best_again(&run, &mut |_| None, &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("checkpoint eval failed"), "{err}");
    assert_eq!((model_tag(&fin), model_tag(&run.last_checkpoint(stage))), ("100".into(), "150".into()));
    assert_eq!(RunDir::checkpoint_eval(&fin).unwrap()["mean_error_m"], 0.01);
    std::fs::remove_dir_all(&run.path).unwrap();
}

#[test]
fn a_run_without_keep_best_is_refused_by_name() {
    let run = RunDir::new(std::env::temp_dir().join(format!("alam-keep-best-off-{}", std::process::id())));
    let _ = std::fs::remove_dir_all(&run.path);
    let mut cfg = TrainConfig::embedded_default();
    cfg.manipulation.keep_best = false;
    run.prepare_fresh(&cfg, false).unwrap();
    let err = keep_best_again(&run, &mut |_| None, &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("manipulation.keep_best is false"), "{err}");
    std::fs::remove_dir_all(&run.path).unwrap();
}
