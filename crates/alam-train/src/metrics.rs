//! Per-iteration metric records (JSON, one per iteration on `/train/<stage>`) and their
//! jsonschemas, so Foxglove's plot panel can graph any field over `iteration`.

use alam_ppo::IterationStats;
use alam_robot::LEG_NAMES;
use alam_task::curriculum::Schedule;
use serde_json::{Map, Value, json};

use crate::envs::{BalanceWindows, EpisodeStats, EpisodeWindow};

/// One kind of episode: how many ended in the iteration, and the window's fall rate and
/// mean length (s).
fn leg_record(window: &EpisodeWindow, ended: usize, policy_dt: f64) -> Value {
    json!({
        "ended": ended,
        "window": window.len(),
        "fall_rate": window.fall_rate(),
        "mean_length_s": window.mean_steps().map(|s| s * policy_dt),
    })
}

/// The three-leg episodes: [`leg_record`] of them all, and of each manipulation leg under `by_leg`.
fn three_leg_record(windows: &BalanceWindows, ep: &EpisodeStats, policy_dt: f64) -> Value {
    let ended =
        |leg: Option<usize>| ep.ended.iter().filter(|e| e.leg.is_some() && (leg.is_none() || e.leg == leg)).count();
    let mut record = leg_record(&windows.three_leg, ended(None), policy_dt);
    let by_leg: Map<String, Value> = LEG_NAMES
        .iter()
        .enumerate()
        .map(|(l, name)| (name.to_string(), leg_record(&windows.by_leg[l], ended(Some(l)), policy_dt)))
        .collect();
    record["by_leg"] = Value::Object(by_leg);
    record
}

/// One PPO iteration's record: rewards (total and per term), episodes (three-leg and four-leg
/// apart), losses, rates, speed.
#[allow(clippy::too_many_arguments)]
pub fn ppo_record(
    stage: &str,
    s: &IterationStats,
    ep: &EpisodeStats,
    windows: &BalanceWindows,
    term_names: &[&str],
    env_steps: u64,
    policy_dt: f64,
    schedule: Option<Schedule>,
) -> Value {
    let terms: Map<String, Value> =
        term_names.iter().zip(ep.term_means()).map(|(n, v)| (n.to_string(), json!(v))).collect();
    let u = &s.update;
    json!({
        "stage": stage,
        "iteration": s.iteration,
        "mean_step_reward": s.mean_step_reward,
        "mean_episode_return": s.mean_episode_return,
        "mean_episode_length": s.mean_episode_length,
        "episodes": s.episodes,
        "fall_rate": ep.fall_rate(),
        "three_leg": three_leg_record(windows, ep, policy_dt),
        "four_leg": leg_record(&windows.four_leg, ep.ended.iter().filter(|e| e.four_leg()).count(), policy_dt),
        "negative_sum_share": ep.negative_sum_share(),
        "goal_distance_m": ep.mean_goal_distance(),
        "reach_scale": schedule.map(|c| c.reach),
        "shaping_scale": schedule.map(|c| c.shaping),
        "zero_command_scale": schedule.map(|c| c.zero_command),
        "speed_scale": schedule.map(|c| c.speed),
        "terms": terms,
        "policy_loss": u.policy_loss,
        "value_loss": u.value_loss,
        "entropy": u.entropy,
        "kl": u.kl,
        "mirror_loss": u.mirror_loss,
        "learning_rate": u.learning_rate,
        "action_std": u.action_std,
        "skipped_steps": u.skipped_steps,
        "env_steps_per_second": s.steps_per_second,
        "env_steps": env_steps,
        "rollout_seconds": s.rollout_seconds - s.inference_seconds,
        "inference_seconds": s.inference_seconds,
        "update_seconds": s.update_seconds,
    })
}

fn number() -> Value {
    json!({ "type": ["number", "null"] })
}

/// The jsonschema of [`ppo_record`].
pub fn ppo_schema(stage: &str, term_names: &[&str]) -> Value {
    let fields = [
        "iteration",
        "mean_step_reward",
        "mean_episode_return",
        "mean_episode_length",
        "episodes",
        "fall_rate",
        "policy_loss",
        "value_loss",
        "entropy",
        "kl",
        "mirror_loss",
        "learning_rate",
        "action_std",
        "skipped_steps",
        "env_steps_per_second",
        "env_steps",
        "rollout_seconds",
        "inference_seconds",
        "update_seconds",
        "negative_sum_share",
        "goal_distance_m",
        "reach_scale",
        "shaping_scale",
        "zero_command_scale",
        "speed_scale",
    ];
    let mut props: Map<String, Value> = fields.iter().map(|f| (f.to_string(), number())).collect();
    props.insert("stage".into(), json!({ "type": "string" }));
    let leg: Map<String, Value> =
        ["ended", "window", "fall_rate", "mean_length_s"].iter().map(|f| (f.to_string(), number())).collect();
    let by_leg: Map<String, Value> =
        LEG_NAMES.iter().map(|n| (n.to_string(), json!({ "type": "object", "properties": leg.clone() }))).collect();
    let mut three_leg = leg.clone();
    three_leg.insert("by_leg".into(), json!({ "type": "object", "properties": by_leg }));
    props.insert("three_leg".into(), json!({ "type": "object", "properties": three_leg }));
    props.insert("four_leg".into(), json!({ "type": "object", "properties": leg }));
    let terms: Map<String, Value> = term_names.iter().map(|n| (n.to_string(), number())).collect();
    props.insert("terms".into(), json!({ "type": "object", "properties": terms }));
    json!({ "title": format!("alam.{stage}.Iteration"), "type": "object", "properties": props })
}

/// One adaptation iteration's record.
pub fn adaptation_record(iteration: u64, loss: f32, ep: &EpisodeStats, steps_per_second: f64, env_steps: u64) -> Value {
    json!({
        "stage": "adaptation",
        "iteration": iteration,
        "regression_loss": loss,
        "fall_rate": ep.fall_rate(),
        "env_steps_per_second": steps_per_second,
        "env_steps": env_steps,
    })
}

/// The jsonschema of [`adaptation_record`].
pub fn adaptation_schema() -> Value {
    let props: Map<String, Value> = ["iteration", "regression_loss", "fall_rate", "env_steps_per_second", "env_steps"]
        .iter()
        .map(|f| (f.to_string(), number()))
        .chain(std::iter::once(("stage".to_string(), json!({ "type": "string" }))))
        .collect();
    json!({ "title": "alam.adaptation.Iteration", "type": "object", "properties": props })
}

/// The jsonschema of a checkpoint eval record (`/train/{stage}/checkpoint_eval`): the iteration
/// and env-steps, plus whatever numbers the evaluation reports.
pub fn checkpoint_eval_schema(stage: &str) -> Value {
    let mut props: Map<String, Value> = ["iteration", "env_steps"].iter().map(|f| (f.to_string(), number())).collect();
    // The validation stand's per-trial fields (`log.validation_stand_trials`).
    props.insert("stand_stayed_put".into(), json!({ "type": "array", "items": { "type": "boolean" } }));
    props.insert("stand_goal_distance_m".into(), json!({ "type": "array", "items": { "type": ["number", "null"] } }));
    json!({
        "title": format!("alam.{stage}.CheckpointEval"),
        "type": "object",
        "properties": props,
        "additionalProperties": { "type": ["number", "string", "null"] },
    })
}
