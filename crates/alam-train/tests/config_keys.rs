//! Every numeric key of the training config is checked: each key of the resolved default has a
//! rule below, and each value its rule forbids is refused with an error naming the key's path.

mod support;

use alam_train::TrainConfig;
use support::config_rules::{Rule, Rule::*, check_every_key};

/// Every numeric key; `*` matches one key segment (here the PPO stages, `locomotion` and `manipulation`).
const RULES: &[(&str, Rule)] = &[
    ("seed", Any),
    ("task.action_scale", Positive),
    ("task.obs_noise", NonNegative),
    ("task.leg_hysteresis", NonNegative),
    ("task.p_all_locomotion", Probability),
    ("task.command_resample_seconds", Positive),
    ("task.command_ramp_seconds", NonNegative),
    ("task.command_slew_seconds", NonNegative),
    ("task.manipulation_hold_seconds", NonNegative),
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
    ("task.commands.zero_probability", Probability),
    ("task.scripted_leg.move_seconds", RangePositive),
    ("task.scripted_leg.reach_fraction", UnitOpen),
    ("task.scripted_leg.min_z", Finite),
    ("task.scripted_leg.hold_seconds", RangeNonNegative),
    ("task.scripted_leg.switch_seconds", RangePositive),
    ("task.curriculum.reach_ramp", RangeProbability),
    ("task.curriculum.reach_start", Probability),
    ("task.curriculum.shaping_ramp", RangeProbability),
    ("task.curriculum.shaping_start", Probability),
    ("task.curriculum.shaping_end", UnitOpen),
    ("task.curriculum.four_leg_ramp", RangeProbability),
    ("task.curriculum.zero_command_ramp", RangeProbability),
    ("task.curriculum.speed_ramp", RangeProbability),
    ("task.curriculum.speed_start", Probability),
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
    ("task.reward_constants.base_height_target", NonNegative),
    ("task.locomotion_rewards.weights.*", Finite),
    ("task.manipulation_rewards.weights.*", Finite),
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
    ("*.ppo.symmetry.mirror_loss", NonNegative),
    ("*.std_anneal.ramp", RangeProbability),
    ("*.std_anneal.final_std", Positive),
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
    ("log.tracking_curve_goals", Any),
];

#[test]
fn every_numeric_key_has_a_rule_and_its_bad_values_are_refused_by_name() {
    // The default with a weight override, so the weights table has a key to check.
    let mut cfg = TrainConfig::embedded_default();
    cfg.task.locomotion_rewards.weights.insert("manipulation_foot_contact".into(), -1.0);
    let root: toml::Value = toml::from_str(&cfg.to_toml()).unwrap();
    let checked = check_every_key(&root, RULES, |text| {
        TrainConfig::from_toml(text, "test.toml").map(drop).map_err(|e| e.to_string())
    });
    assert!(checked > 150, "{checked} bad values checked");
}
