//! Every numeric key of the eval settings (`alam eval --config`) is checked like the training
//! config's: each key of the default has a rule, each forbidden value is refused by name.

#[path = "../../alam-train/tests/support/config_rules.rs"]
mod config_rules;

use alam_eval::EvalConfig;
use config_rules::{Rule, Rule::*, check_every_key};

/// Every numeric key; `*` matches one key segment (the experiments).
const RULES: &[(&str, Rule)] = &[
    ("batch_envs", Count),
    ("scene_envs", Any),
    ("*.seed", Any),
    ("*.trials", Count),
    ("locomotion.episodes", Count),
    ("locomotion.four_leg_episodes", Any),
    ("locomotion.seconds", Positive),
    ("locomotion.settle_seconds", NonNegative),
    ("locomotion.hand_over_episodes", Any),
    ("locomotion.hand_over_seconds", RangePositive),
    ("stand.seconds", Positive),
    ("stand.stay_put_radius", Positive),
    ("stand.settle_seconds", NonNegative),
    ("stand.phase_seconds", NonNegative),
    ("tracking.goals", Count),
    ("tracking.settle_seconds", NonNegative),
    ("tracking.window_seconds", Positive),
    ("shuttle.touches", Count),
    ("shuttle.heading_spread_degrees", NonNegative),
    ("*.distance", Positive),
    ("*.height", Positive),
    ("far.height", RangePositive),
    ("*.touch_threshold", Positive),
    ("*.success_threshold", Positive),
    ("*.timeout_seconds", Positive),
];

#[test]
fn every_numeric_eval_key_has_a_rule_and_its_bad_values_are_refused_by_name() {
    let root: toml::Value = toml::from_str(&EvalConfig::default().to_toml()).unwrap();
    let checked = check_every_key(&root, RULES, |text| {
        EvalConfig::from_toml(text, "eval.toml").map(drop).map_err(|e| e.to_string())
    });
    assert!(checked > 30, "{checked} bad values checked");
}
