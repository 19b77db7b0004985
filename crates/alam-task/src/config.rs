//! Task settings: everything of §3 that is a number, with the paper's defaults.

use alam_sim::SimConfig;
use serde::{Deserialize, Serialize};

use crate::actions::CommandRanges;
use crate::curriculum::Curriculum;
use crate::goals::GoalSampling;
use crate::legs::LegSelection;
use crate::rewards::{self, Balance, Combine, RewardConstants, RewardWeights, TermInForce};
use crate::scripted::ScriptedLegConfig;

/// Settings of both tasks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// The simulator.
    pub sim: SimConfig,
    /// Action scale α (legged_gym: 0.25).
    pub action_scale: f32,
    /// Observation noise multiplier (1 in training, 0 in eval).
    pub obs_noise: f32,
    /// Balance reward variant: "cof" (ALaM), "cop", "vhip" (FT-net), "none" (Naive).
    pub balance: Balance,
    /// Manipulation-leg choice: "nearest" (ALaM) or { fixed = "FR" } (Pedipulate).
    pub leg_selection: LegSelection,
    /// How much nearer (m) another hip must be to take the manipulation role over.
    pub leg_hysteresis: f32,
    /// Locomotion training: probability that all four legs walk in an episode.
    pub p_all_locomotion: f32,
    /// Locomotion training: base command ranges.
    pub commands: CommandRanges,
    /// Locomotion training: a new base command every this many seconds.
    pub command_resample_seconds: f32,
    /// Locomotion task: seconds over which the base command in force moves linearly from its
    /// value to a newly drawn one (from rest at an episode's start); 0: at once, as the paper.
    pub command_ramp_seconds: f32,
    /// Manipulation task: seconds the base command c may take, at the fastest, to cross half
    /// of each command range (a slew limit on what a_cmd asks, from rest at an episode's
    /// start); 0: c follows a_cmd at once, as the paper.
    pub command_slew_seconds: f32,
    /// Manipulation task: the planar part (v_x, v_y) of a_cmd is capped at this norm before it
    /// is scaled to the command ranges, so c stays within that multiple of the ranges'
    /// inscribed ellipse and a_cmd cannot hold the box's corners (full speed back or ahead and
    /// sideways at once); 0: every a_cmd clamped to the box, as the paper.
    pub manipulation_command_limit: f32,
    /// Manipulation task: seconds a leg holds its stance after it takes the manipulation role
    /// (at an episode's start and at each change of leg) before a_man moves it, as stage 1's
    /// scripted leg does (`scripted_leg.hold_seconds`); 0: a_man moves it from the first step,
    /// as the paper.
    pub manipulation_hold_seconds: f32,
    /// Manipulation task: the reachability sphere's radius (§3.3), whose surface holds the
    /// projected goal Ĝ_B of a goal out of reach, as a fraction of the leg's straight-leg
    /// reach; 1: the paper's (the joint limits stop the foot short of it).
    pub reach_sphere_fraction: f32,
    /// Manipulation task: when the leg selection picks another leg, the leg losing the role
    /// first goes back to its stance (the default pose's joints, along a smooth path) over this
    /// many seconds, still the manipulation leg; only then does the new leg take the role.
    /// Stage 1's policy then gets every leg back on the ground, as at an episode's start (it
    /// never learned to take a leg from mid-air). 0: the role changes at once, as the paper.
    pub manipulation_return_seconds: f32,
    /// Manipulation task: the goal's horizontal distance in the observation G_B is capped at
    /// this many metres (its direction and height kept), so a goal beyond the training disc
    /// reads like one at its edge; rewards and Ĝ_B use the true goal. 0: G_B as it is, as the
    /// paper.
    pub observed_goal_max_distance: f32,
    /// Locomotion training: the scripted manipulation leg.
    pub scripted_leg: ScriptedLegConfig,
    /// Locomotion training: the scripted leg's reach by training progress.
    pub curriculum: Curriculum,
    /// Locomotion training: each env starts at a random point of its first episode (rsl_rl's
    /// `init_at_random_ep_len`), so time-outs and restarts do not come in step.
    pub random_initial_episode_length: bool,
    /// Locomotion training: the privileged encoder also sees the base's linear velocity v_B
    /// (legged_gym's teacher input); false: Table 1's v_cof, p_com,B and R only.
    pub privileged_base_velocity: bool,
    /// Manipulation training: goal sampling.
    pub goals: GoalSampling,
    /// σ's and thresholds of the reward terms.
    pub reward_constants: RewardConstants,
    /// Multiply every weighted term by the policy step (legged_gym's convention).
    pub scale_rewards_by_dt: bool,
    /// Clip the summed reward at zero from below (legged_gym's `only_positive_rewards`).
    pub only_positive_rewards: bool,
    /// Locomotion task: σ of walk-these-ways' r_pos · exp(r_neg / σ) in place of the sum (the
    /// clip is then moot: it is never negative); 0: the sum, as the paper writes it (clipped at
    /// zero where `only_positive_rewards`). The manipulation task always sums.
    pub negative_reward_sigma: f32,
    /// Reward added on the step an episode ends in a fall, after the combination (legged_gym's
    /// `termination` term), in both tasks; 0: none, as in the paper.
    pub termination_penalty: f32,
    /// Weight overrides of the locomotion terms.
    pub locomotion_rewards: RewardWeights,
    /// Weight overrides of the manipulation & base-command terms.
    pub manipulation_rewards: RewardWeights,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            sim: SimConfig::default(),
            action_scale: 0.25,
            obs_noise: 1.0,
            balance: Balance::Cof,
            leg_selection: LegSelection::Nearest,
            leg_hysteresis: 0.05,
            p_all_locomotion: 0.2,
            commands: CommandRanges::default(),
            command_resample_seconds: 10.0,
            command_ramp_seconds: 0.0,
            command_slew_seconds: 0.0,
            manipulation_command_limit: 0.0,
            manipulation_hold_seconds: 0.0,
            reach_sphere_fraction: 1.0,
            manipulation_return_seconds: 0.0,
            observed_goal_max_distance: 0.0,
            scripted_leg: ScriptedLegConfig::default(),
            curriculum: Curriculum::default(),
            random_initial_episode_length: true,
            privileged_base_velocity: false,
            goals: GoalSampling::default(),
            reward_constants: RewardConstants::default(),
            scale_rewards_by_dt: true,
            only_positive_rewards: false,
            negative_reward_sigma: 0.02,
            termination_penalty: 0.0,
            locomotion_rewards: RewardWeights::default(),
            manipulation_rewards: RewardWeights::default(),
        }
    }
}

impl TaskConfig {
    /// Checks ranges; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        self.sim.validate()?;
        let pos =
            |k: &str, v: f32| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("{k} must be > 0, got {v}")) };
        let non_negative = |k: &str, v: f32| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(format!("{k} must be a number ≥ 0, got {v}")) }
        };
        let range = |k: &str, [lo, hi]: [f32; 2]| {
            if lo.is_finite() && hi.is_finite() && lo <= hi {
                Ok(())
            } else {
                Err(format!("{k} must be [lo, hi] with lo ≤ hi, finite, got [{lo}, {hi}]"))
            }
        };
        pos("action_scale", self.action_scale)?;
        pos("command_resample_seconds", self.command_resample_seconds)?;
        non_negative("command_ramp_seconds", self.command_ramp_seconds)?;
        non_negative("command_slew_seconds", self.command_slew_seconds)?;
        non_negative("manipulation_command_limit", self.manipulation_command_limit)?;
        non_negative("manipulation_hold_seconds", self.manipulation_hold_seconds)?;
        if !(self.reach_sphere_fraction > 0.0 && self.reach_sphere_fraction <= 1.0) {
            return Err(format!("reach_sphere_fraction must be in (0, 1], got {}", self.reach_sphere_fraction));
        }
        non_negative("manipulation_return_seconds", self.manipulation_return_seconds)?;
        non_negative("observed_goal_max_distance", self.observed_goal_max_distance)?;
        pos("goals.max_distance", self.goals.max_distance)?;
        pos("goals.resample_seconds", self.goals.resample_seconds)?;
        range("goals.height", self.goals.height)?;
        pos("goals.touch_distance", self.goals.touch_distance)?;
        pos("goals.moving_max_distance", self.goals.moving_max_distance)?;
        non_negative("goals.moving_amplitude", self.goals.moving_amplitude)?;
        range("goals.moving_frequency", self.goals.moving_frequency)?;
        pos("goals.far_max_distance", self.goals.far_max_distance)?;
        if self.goals.far > 0.0 && self.goals.far_max_distance <= self.goals.max_distance {
            return Err(format!(
                "goals.far_max_distance must be > goals.max_distance ({}) where goals.far > 0, got {}",
                self.goals.max_distance, self.goals.far_max_distance
            ));
        }
        let c = &self.commands;
        for (k, r) in [("lin_vel_x", c.lin_vel_x), ("lin_vel_y", c.lin_vel_y), ("yaw_rate", c.yaw_rate)] {
            range(&format!("commands.{k}"), r)?;
        }
        non_negative("obs_noise", self.obs_noise)?;
        for (k, p) in [
            ("p_all_locomotion", self.p_all_locomotion),
            ("commands.zero_probability", c.zero_probability),
            ("goals.touch_and_go", self.goals.touch_and_go),
            ("goals.moving", self.goals.moving),
            ("goals.moving_stand", self.goals.moving_stand),
            ("goals.far", self.goals.far),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{k} must be in [0, 1], got {p}"));
            }
        }
        non_negative("leg_hysteresis", self.leg_hysteresis)?;
        self.scripted_leg.validate()?;
        self.curriculum.validate()?;
        non_negative("negative_reward_sigma", self.negative_reward_sigma)?;
        if !(self.termination_penalty.is_finite() && self.termination_penalty <= 0.0) {
            return Err(format!("termination_penalty must be ≤ 0 (a penalty), got {}", self.termination_penalty));
        }
        for (name, v) in self.reward_constants.numbers() {
            let key = format!("reward_constants.{name}");
            if name == "naive_air_time" || name == "base_height_target" {
                non_negative(&key, v)?
            } else {
                pos(&key, v)?
            }
        }
        for (table, w) in
            [("locomotion_rewards", &self.locomotion_rewards), ("manipulation_rewards", &self.manipulation_rewards)]
        {
            if let Some((term, v)) = w.weights.iter().find(|(_, v)| !v.is_finite()) {
                return Err(format!("{table}.weights.{term} must be a finite number, got {v}"));
            }
        }
        for (table, w, terms) in [
            ("locomotion_rewards", &self.locomotion_rewards, self.locomotion_terms_in_force()),
            ("manipulation_rewards", &self.manipulation_rewards, self.manipulation_terms_in_force()),
        ] {
            if let Some(name) = w.weights.keys().find(|n| !terms.iter().any(|t| t.name == n.as_str())) {
                let known: Vec<_> = terms.iter().map(|t| t.name).collect();
                return Err(format!("{table}.weights.{name}: no such reward term here; known: {}", known.join(", ")));
            }
        }
        Ok(())
    }

    /// Every locomotion term (for this balance variant) with its weight and constant in force.
    pub fn locomotion_terms_in_force(&self) -> Vec<TermInForce> {
        rewards::in_force(
            rewards::locomotion_terms(self.balance),
            &self.locomotion_rewards.weights,
            &self.reward_constants,
        )
    }

    /// Every manipulation & base-command term with its weight and constant in force.
    pub fn manipulation_terms_in_force(&self) -> Vec<TermInForce> {
        rewards::in_force(rewards::manipulation_terms(), &self.manipulation_rewards.weights, &self.reward_constants)
    }

    /// Writes every term's weight in force into the weight tables, so that a run's resolved
    /// config names them all (and keeps them should a default change); overrides of unknown
    /// names are left as they are ([`Self::validate`] refuses them).
    pub fn resolve_reward_weights(&mut self) {
        for t in self.locomotion_terms_in_force() {
            self.locomotion_rewards.weights.insert(t.name.to_string(), t.weight);
        }
        for t in self.manipulation_terms_in_force() {
            self.manipulation_rewards.weights.insert(t.name.to_string(), t.weight);
        }
    }

    /// The same task to watch a policy in (scenes, play, eval): no observation noise, every
    /// episode starting at zero.
    pub fn watched(&self) -> Self {
        Self { obs_noise: 0.0, random_initial_episode_length: false, ..self.clone() }
    }

    /// [`Self::watched`] with the domain parameters at their nominal values and every env
    /// starting in the default pose at its origin (the evals of §4.1, the export's test vectors).
    pub fn nominal(&self) -> Self {
        let mut cfg = self.watched();
        cfg.sim.randomization = alam_sim::RandomizationConfig::none();
        cfg.sim.reset = alam_sim::ResetConfig::none();
        cfg
    }

    /// How the locomotion task's weighted reward terms combine.
    pub fn locomotion_combine(&self) -> Combine {
        if self.negative_reward_sigma > 0.0 {
            Combine::Multiplicative { sigma: self.negative_reward_sigma }
        } else {
            self.manipulation_combine()
        }
    }

    /// How the manipulation task's weighted reward terms combine (the sum, or its clip).
    pub fn manipulation_combine(&self) -> Combine {
        if self.only_positive_rewards { Combine::ClipAtZero } else { Combine::Sum }
    }

    /// Policy step, s.
    pub fn policy_dt(&self) -> f32 {
        self.sim.dt * self.sim.decimation as f32
    }
}
