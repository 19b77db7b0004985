//! Every numeric key of the training config is checked: each key of the resolved default has a
//! rule below, and each value its rule forbids is refused with an error naming the key's path.

use alam_train::TrainConfig;
use toml::Value;

/// What a key accepts.
#[derive(Clone, Copy, Debug)]
enum Rule {
    /// Any value of its type (seeds, switches where 0 means off).
    Any,
    /// A finite number.
    Finite,
    /// A finite number > 0.
    Positive,
    /// A finite number ≥ 0.
    NonNegative,
    /// A finite number ≤ 0 (a penalty).
    NonPositive,
    /// In [0, 1].
    Probability,
    /// In (0, 1].
    UnitOpen,
    /// An integer ≥ 1.
    Count,
    /// [lo, hi], finite, lo ≤ hi.
    Range,
    /// [lo, hi], 0 ≤ lo ≤ hi.
    RangeNonNegative,
    /// [lo, hi], 0 < lo ≤ hi.
    RangePositive,
    /// [a, b], 0 ≤ a ≤ b ≤ 1.
    RangeProbability,
    /// Layer sizes, each ≥ 1 (may be empty).
    Sizes,
    /// Layer sizes, each ≥ 1, at least one.
    SomeSizes,
}

use Rule::*;

/// Every numeric key; `*` stands for both PPO stages, `locomotion` and `manipulation`.
const RULES: &[(&str, Rule)] = &[
    ("seed", Any),
    ("task.action_scale", Positive),
    ("task.obs_noise", NonNegative),
    ("task.leg_hysteresis", NonNegative),
    ("task.p_all_locomotion", Probability),
    ("task.command_resample_seconds", Positive),
    ("task.negative_reward_sigma", NonNegative),
    ("task.termination_penalty", NonPositive),
    ("task.sim.dt", Positive),
    ("task.sim.decimation", Count),
    ("task.sim.kp", NonNegative),
    ("task.sim.kd", NonNegative),
    ("task.sim.solver_iterations", Count),
    ("task.sim.pgs_iterations", Count),
    ("task.sim.stabilization_iterations", Any),
    ("task.sim.robots_per_world", Count),
    ("task.sim.episode_seconds", Positive),
    ("task.sim.fall_tilt", Positive),
    ("task.sim.soft_joint_limit", UnitOpen),
    ("task.sim.reset.joint_scale", RangeNonNegative),
    ("task.sim.reset.yaw", NonNegative),
    ("task.sim.reset.xy", NonNegative),
    ("task.sim.reset.drop_height", NonNegative),
    ("task.sim.randomization.payload", Range),
    ("task.sim.randomization.friction", RangeNonNegative),
    ("task.sim.randomization.motor_strength", RangeNonNegative),
    ("task.commands.lin_vel_x", Range),
    ("task.commands.lin_vel_y", Range),
    ("task.commands.yaw_rate", Range),
    ("task.scripted_leg.move_seconds", RangePositive),
    ("task.scripted_leg.reach_fraction", UnitOpen),
    ("task.scripted_leg.min_z", Finite),
    ("task.scripted_leg.hold_seconds", RangeNonNegative),
    ("task.curriculum.reach_ramp", RangeProbability),
    ("task.curriculum.reach_start", Probability),
    ("task.curriculum.shaping_ramp", RangeProbability),
    ("task.curriculum.shaping_start", Probability),
    ("task.curriculum.shaping_end", UnitOpen),
    ("task.curriculum.four_leg_ramp", RangeProbability),
    ("task.goals.max_distance", Positive),
    ("task.goals.height", Range),
    ("task.goals.resample_seconds", Positive),
    ("task.reward_constants.sigma1", Positive),
    ("task.reward_constants.sigma2", Positive),
    ("task.reward_constants.sigma_g", Positive),
    ("task.reward_constants.sigma_a", Positive),
    ("task.reward_constants.slip_lin_vel", Positive),
    ("task.reward_constants.slip_ang_vel", Positive),
    ("task.reward_constants.naive_tracking_sigma", Positive),
    ("task.reward_constants.naive_air_time", NonNegative),
    ("task.locomotion_rewards.weights.manipulation_foot_contact", Finite),
    ("*.envs", Count),
    ("*.iterations", Count),
    ("*.save_every", Count),
    ("*.ppo.steps_per_env", Count),
    ("*.ppo.epochs", Count),
    ("*.ppo.mini_batches", Count),
    ("*.ppo.clip", Positive),
    ("*.ppo.gamma", UnitOpen),
    ("*.ppo.lambda", UnitOpen),
    ("*.ppo.value_coef", NonNegative),
    ("*.ppo.entropy_coef", NonNegative),
    ("*.ppo.learning_rate", Positive),
    ("*.ppo.desired_kl", NonNegative),
    ("*.ppo.lr_bounds", RangePositive),
    ("*.ppo.max_grad_norm", Positive),
    ("*.ppo.network.actor_hidden", SomeSizes),
    ("*.ppo.network.critic_hidden", SomeSizes),
    ("*.ppo.network.encoder_hidden", Sizes),
    ("locomotion.ppo.network.latent", Count),
    ("manipulation.ppo.network.latent", Any),
    ("*.ppo.network.init_std", Positive),
    ("adaptation.envs", Count),
    ("adaptation.iterations", Count),
    ("adaptation.steps_per_iteration", Count),
    ("adaptation.save_every", Count),
    ("adaptation.module.history", Count),
    ("adaptation.module.learning_rate", Positive),
    ("adaptation.module.arch.hidden", SomeSizes),
    ("log.scene_every", Any),
    ("log.scene_envs", Count),
    ("log.scene_seconds", Positive),
];

fn rule(key: &str) -> Option<Rule> {
    let stage =
        |k: &str| ["locomotion.", "manipulation."].iter().find_map(|p| k.strip_prefix(p)).map(|r| format!("*.{r}"));
    RULES
        .iter()
        .find(|(k, _)| *k == key)
        .or_else(|| RULES.iter().find(|(k, _)| Some(k.to_string()) == stage(key)))
        .map(|(_, r)| *r)
}

/// The values `rule` forbids.
fn bad_values(rule: Rule) -> Vec<Value> {
    let f = Value::Float;
    let pair = |a: f64, b: f64| Value::Array(vec![f(a), f(b)]);
    let sizes = |v: &[i64]| Value::Array(v.iter().map(|&x| Value::Integer(x)).collect());
    let unordered = [pair(1.0, -1.0), pair(f64::NAN, 1.0), pair(0.0, f64::INFINITY)];
    match rule {
        Any => vec![],
        Finite => vec![f(f64::NAN), f(f64::INFINITY)],
        Positive => vec![f(0.0), f(-1.0), f(f64::NAN), f(f64::INFINITY)],
        NonNegative => vec![f(-1.0), f(f64::NAN), f(f64::INFINITY)],
        NonPositive => vec![f(1.0), f(f64::NAN), f(f64::NEG_INFINITY)],
        Probability => vec![f(-0.1), f(1.5), f(f64::NAN)],
        UnitOpen => vec![f(0.0), f(1.5), f(f64::NAN)],
        Count => vec![Value::Integer(0)],
        Range => unordered.to_vec(),
        RangeNonNegative => [&unordered[..], &[pair(-1.0, 1.0)]].concat(),
        RangePositive => [&unordered[..], &[pair(0.0, 1.0)]].concat(),
        RangeProbability => [&unordered[..], &[pair(-0.1, 0.5), pair(0.5, 1.5)]].concat(),
        Sizes => vec![sizes(&[8, 0])],
        SomeSizes => vec![sizes(&[8, 0]), sizes(&[])],
    }
}

/// Every numeric leaf (numbers and arrays of numbers) under `v`, with its dotted path.
fn numeric_keys(v: &Value, path: &str, out: &mut Vec<String>) {
    let join = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
    match v {
        Value::Table(t) => t.iter().for_each(|(k, v)| numeric_keys(v, &join(k), out)),
        Value::Integer(_) | Value::Float(_) => out.push(path.to_string()),
        Value::Array(a) if a.iter().all(|x| matches!(x, Value::Integer(_) | Value::Float(_))) => {
            out.push(path.to_string())
        }
        _ => {}
    }
}

fn set(root: &mut Value, path: &str, value: Value) {
    let mut v = root;
    let parts: Vec<&str> = path.split('.').collect();
    for p in &parts[..parts.len() - 1] {
        v = v.get_mut(*p).unwrap_or_else(|| panic!("{path}"));
    }
    v.as_table_mut().unwrap().insert(parts[parts.len() - 1].to_string(), value);
}

#[test]
fn every_numeric_key_has_a_rule_and_its_bad_values_are_refused_by_name() {
    // The default with a weight override, so the weights table has a key to check.
    let mut cfg = TrainConfig::embedded_default();
    cfg.task.locomotion_rewards.weights.insert("manipulation_foot_contact".into(), -1.0);
    let root: Value = toml::from_str(&cfg.to_toml()).unwrap();
    let mut keys = Vec::new();
    numeric_keys(&root, "", &mut keys);
    let missing: Vec<&String> = keys.iter().filter(|k| rule(k).is_none()).collect();
    assert!(missing.is_empty(), "numeric keys without a rule here (add them with their range): {missing:?}");
    let mut accepted = Vec::new();
    let mut checked = 0;
    for key in &keys {
        for bad in bad_values(rule(key).unwrap()) {
            let mut edited = root.clone();
            set(&mut edited, key, bad.clone());
            let text = toml::to_string(&edited).unwrap();
            checked += 1;
            match TrainConfig::from_toml(&text, "test.toml") {
                Ok(_) => accepted.push(format!("{key} = {bad}")),
                Err(e) if !e.to_string().contains(key.as_str()) => {
                    accepted.push(format!("{key} = {bad}: the error does not name the key: {e}"))
                }
                Err(_) => {}
            }
        }
    }
    assert!(accepted.is_empty(), "{} of {checked} bad values went through:\n{}", accepted.len(), accepted.join("\n"));
    assert!(checked > 150, "{checked} bad values checked");
}
