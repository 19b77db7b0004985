//! Stage 1's eval (§3.2): the locomotion policy alone on nominal envs. Three-leg episodes with
//! the manipulation leg scripted as in training (evenly over FR, FL, RR, RL) and four-leg
//! episodes; base commands drawn from the training ranges and resampled as in training, a
//! share of the episodes with zero command. Measures falls, velocity tracking and, for the
//! zero-command episodes, how far the CoM drifts.

use std::collections::BTreeMap;

use alam_ppo::VecEnv;
use alam_robot::{LEG_NAMES, NUM_JOINTS};
use alam_train::envs::LocomotionEnv;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::config::LocomotionConfig;
use crate::harness::{EvalSetup, Policy};

/// The locomotion policy under test, acting on a batch of locomotion envs.
pub trait LocomotionActor {
    /// What results.json calls it.
    fn name(&self) -> String;
    /// Mean actions for the envs' current observations; `fresh[i]`: env i's episode just began.
    fn act(&mut self, env: &mut LocomotionEnv, fresh: &[bool], actions: &mut [f32]);
}

/// Zero actions: the default pose held on every locomotion leg (a reference with known answers).
pub struct StandStill;

impl LocomotionActor for StandStill {
    fn name(&self) -> String {
        "stand-still (a_loc = 0)".into()
    }
    fn act(&mut self, _: &mut LocomotionEnv, _: &[bool], actions: &mut [f32]) {
        actions.fill(0.0);
    }
}

/// One set of episodes (a leg state).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LegSetResult {
    /// Episodes.
    pub episodes: usize,
    /// Episodes that ended in a fall.
    pub falls: usize,
    /// Falls per episode.
    pub fall_rate: f32,
    /// Mean time to the fall or the episode's end, s.
    pub mean_survival_s: f32,
    /// Mean ‖v_xy^des − v_xy‖ (base frame) over the steps before any fall, after the settling time, m/s.
    pub lin_vel_error_mps: Option<f32>,
    /// Mean |θ̇_yaw^des − θ̇_yaw| over the same steps, rad/s.
    pub yaw_rate_error_radps: Option<f32>,
    /// Zero-command episodes: mean horizontal distance of the CoM from where it started, m.
    pub com_drift_m: Option<f32>,
    /// The ‖v_xy^des − v_xy‖ above by the command's heading (steps with ‖v_xy^des‖ ≥
    /// [`HEADING_MIN_SPEED`]): a policy that walks every way but one hides it in the mean.
    #[serde(default)]
    pub lin_vel_error_by_heading: HeadingErrors,
    /// Three-leg episodes by their first manipulation leg (FR, FL, RR, RL).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub by_leg: Option<BTreeMap<String, LegSetResult>>,
}

/// Commands slower than this (m/s) have no heading in [`HeadingErrors`].
pub const HEADING_MIN_SPEED: f32 = 0.3;

/// Mean ‖v_xy^des − v_xy‖ by the heading of v_xy^des in the base frame, m/s.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HeadingErrors {
    /// Within 45° of +x.
    pub forward: Option<f32>,
    /// Within 45° of −x.
    pub backward: Option<f32>,
    /// Within 45° of ±y.
    pub sideways: Option<f32>,
}

impl HeadingErrors {
    /// The headings, in index order.
    pub const NAMES: [&str; 3] = ["forward", "backward", "sideways"];

    /// The error for heading `k` of [`HeadingErrors::NAMES`].
    pub fn get(&self, k: usize) -> Option<f32> {
        [self.forward, self.backward, self.sideways][k]
    }
}

/// Heading class of a command's v_xy (index into [`HeadingErrors::NAMES`]); None below
/// [`HEADING_MIN_SPEED`].
fn heading(v: Vector2<f32>) -> Option<usize> {
    (v.norm() >= HEADING_MIN_SPEED).then(|| if v.x.abs() >= v.y.abs() { if v.x > 0.0 { 0 } else { 1 } } else { 2 })
}

/// The experiment's result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LocomotionResult {
    /// The policy that walked (the deployed student with its adaptation module, or the teacher
    /// with privileged observations where the run has no adaptation module yet).
    pub actor: String,
    /// Episodes with a manipulation leg.
    pub three_leg: LegSetResult,
    /// Episodes on four legs.
    pub four_leg: LegSetResult,
    /// Three-leg episodes with hand-overs of the manipulation leg (`by_leg`: the first leg).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub hand_over: Option<LegSetResult>,
    /// Every episode, in trial order (written as `locomotion_episodes.csv`).
    #[serde(skip)]
    pub episodes: Vec<EpisodeRecord>,
}

impl LocomotionResult {
    /// The three-leg ‖v_xy error‖ of the worst (lifted leg, command heading) pair.
    pub fn worst_heading(&self) -> Option<(&str, &'static str, f32)> {
        let by_leg = self.three_leg.by_leg.as_ref()?;
        by_leg
            .iter()
            .flat_map(|(leg, s)| {
                (0..3).filter_map(move |k| {
                    Some((leg.as_str(), HeadingErrors::NAMES[k], s.lin_vel_error_by_heading.get(k)?))
                })
            })
            .max_by(|a, b| a.2.total_cmp(&b.2))
    }
}

/// One episode: its setting and the last state before it ended (the one a fall came from).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeRecord {
    /// The episode's first manipulation leg (None: four legs).
    pub leg: Option<usize>,
    /// It belongs to the hand-over set (the manipulation leg handed over every
    /// `hand_over_seconds`).
    pub hand_over: bool,
    /// Hand-overs it saw before its end.
    pub hand_overs: usize,
    /// The base command was zero throughout.
    pub zero_command: bool,
    /// It ended in a fall.
    pub fell: bool,
    /// Time to the fall or the episode's end, s.
    pub seconds: f32,
    /// The base command in force at the end (v_x, v_y, θ̇_yaw).
    pub command: [f32; 3],
    /// The command before the last change (a resample): what a fall after a change came from
    /// (equal to `command` when it never changed; with `task.command_ramp_seconds` > 0 the
    /// command changes every step of a ramp, so this is the command one step before the end).
    pub previous_command: [f32; 3],
    /// The last state before the end: roll and pitch (rad), base height (m).
    pub roll_pitch_height: [f32; 3],
    /// The manipulation leg's foot in the base frame then, m (four legs: zero).
    pub manipulation_foot: [f32; 3],
    /// Share of the episode's steps with the manipulation leg's foot on the ground.
    pub manipulation_foot_contact: f32,
}

impl EpisodeRecord {
    /// The CSV header of [`EpisodeRecord::csv_row`].
    pub const CSV_HEADER: &str = "leg,hand_over,hand_overs,zero_command,fell,seconds,cmd_vx,cmd_vy,cmd_yaw,prev_vx,prev_vy,prev_yaw,roll,pitch,base_z,foot_x,foot_y,foot_z,foot_contact";

    /// One CSV row.
    pub fn csv_row(&self) -> String {
        let leg = self.leg.map_or("none", |l| LEG_NAMES[l]);
        let [vx, vy, yaw] = self.command;
        let [pvx, pvy, pyaw] = self.previous_command;
        let [roll, pitch, z] = self.roll_pitch_height;
        let [fx, fy, fz] = self.manipulation_foot;
        format!(
            "{leg},{},{},{},{},{:.2},{vx:.3},{vy:.3},{yaw:.3},{pvx:.3},{pvy:.3},{pyaw:.3},{roll:.3},{pitch:.3},{z:.3},{fx:.3},{fy:.3},{fz:.3},{:.3}",
            self.hand_over as u8,
            self.hand_overs,
            self.zero_command as u8,
            self.fell as u8,
            self.seconds,
            self.manipulation_foot_contact
        )
    }
}

/// One episode's sums.
#[derive(Clone, Debug, Default)]
struct Episode {
    leg: Option<usize>,
    hand_over: bool,
    /// The leg lifted at the last step.
    lifted: Option<usize>,
    zero_command: bool,
    fell: bool,
    steps: usize,
    tracked_steps: usize,
    lin_error: f64,
    yaw_error: f64,
    com_start: Vector2<f32>,
    com_drift: f64,
    /// The last state before the end (see [`EpisodeRecord`]).
    last: EpisodeRecord,
    /// Steps with the manipulation leg's foot on the ground.
    manipulation_foot_contacts: usize,
    /// Sums of ‖v_xy^des − v_xy‖ and step counts by [`heading`].
    heading_error: [f64; 3],
    heading_steps: [usize; 3],
}

fn summarize<'a>(episodes: impl Iterator<Item = &'a Episode> + Clone, dt: f32) -> LegSetResult {
    let n = episodes.clone().count();
    let falls = episodes.clone().filter(|e| e.fell).count();
    let tracked: usize = episodes.clone().map(|e| e.tracked_steps).sum();
    let per_step =
        |f: fn(&Episode) -> f64| (tracked > 0).then(|| (episodes.clone().map(f).sum::<f64>() / tracked as f64) as f32);
    let zero: Vec<&Episode> = episodes.clone().filter(|e| e.zero_command && e.steps > 0).collect();
    let drift = (!zero.is_empty())
        .then(|| (zero.iter().map(|e| e.com_drift / e.steps as f64).sum::<f64>() / zero.len() as f64) as f32);
    let by_heading = |k: usize| {
        let steps: usize = episodes.clone().map(|e| e.heading_steps[k]).sum();
        (steps > 0).then(|| (episodes.clone().map(|e| e.heading_error[k]).sum::<f64>() / steps as f64) as f32)
    };
    LegSetResult {
        episodes: n,
        falls,
        fall_rate: falls as f32 / n.max(1) as f32,
        mean_survival_s: episodes.clone().map(|e| e.steps as f32 * dt).sum::<f32>() / n.max(1) as f32,
        lin_vel_error_mps: per_step(|e| e.lin_error),
        yaw_rate_error_radps: per_step(|e| e.yaw_error),
        com_drift_m: drift,
        lin_vel_error_by_heading: HeadingErrors {
            forward: by_heading(0),
            backward: by_heading(1),
            sideways: by_heading(2),
        },
        by_leg: None,
    }
}

/// Runs the experiment with `policy`'s locomotion actor on `setup`'s nominal envs.
pub fn run(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &LocomotionConfig,
    batch: usize,
) -> Result<LocomotionResult, EvalError> {
    // Trial k < episodes: three legs, leg k mod 4; then the four-leg set. Every fourth trial
    // of each leg state has a zero command.
    let three_legs = |n: usize| (0..n).map(|k| (Some(k % 4), (k / 4) % 4 == 0));
    let mut plan: Vec<(Option<usize>, bool)> = three_legs(cfg.episodes).collect();
    plan.extend((0..cfg.four_leg_episodes).map(|k| (None, k % 4 == 0)));
    let mut actor = String::new();
    let mut episodes = run_set(setup, policy, cfg, &plan, None, batch, &mut actor)?;
    // The hand-over set, seeded after the others' batches.
    let hand_overs: Vec<(Option<usize>, bool)> = three_legs(cfg.hand_over_episodes).collect();
    if !hand_overs.is_empty() {
        let first = plan.len().div_ceil(batch.max(1));
        episodes.extend(run_set(setup, policy, cfg, &hand_overs, Some(first), batch, &mut actor)?);
    }
    let dt = setup.policy_dt();
    let three_leg = with_legs(episodes.iter().filter(|e| e.leg.is_some() && !e.hand_over), dt);
    let four_leg = summarize(episodes.iter().filter(|e| e.leg.is_none()), dt);
    let hand_over = (!hand_overs.is_empty()).then(|| with_legs(episodes.iter().filter(|e| e.hand_over), dt));
    let episodes = episodes
        .into_iter()
        .map(|e| EpisodeRecord {
            leg: e.leg,
            hand_over: e.hand_over,
            zero_command: e.zero_command,
            fell: e.fell,
            seconds: e.steps as f32 * dt,
            manipulation_foot_contact: e.manipulation_foot_contacts as f32 / e.steps.max(1) as f32,
            ..e.last
        })
        .collect();
    Ok(LocomotionResult { actor, three_leg, four_leg, hand_over, episodes })
}

/// [`summarize`] of three-leg episodes, also split by their first manipulation leg.
fn with_legs<'a>(episodes: impl Iterator<Item = &'a Episode> + Clone, dt: f32) -> LegSetResult {
    let mut set = summarize(episodes.clone(), dt);
    let by_leg = (0..4)
        .map(|l| (LEG_NAMES[l].to_string(), summarize(episodes.clone().filter(move |e| e.leg == Some(l)), dt)))
        .collect();
    set.by_leg = Some(by_leg);
    set
}

/// Rolls the episodes of `plan` ((leg, zero command) each) out in batches; `hand_overs`: the
/// manipulation leg is handed over every `cfg.hand_over_seconds`, the batches seeded from that
/// batch index on (None: one leg per episode, from batch 0).
fn run_set(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &LocomotionConfig,
    plan: &[(Option<usize>, bool)],
    hand_overs: Option<usize>,
    batch: usize,
    actor_name: &mut String,
) -> Result<Vec<Episode>, EvalError> {
    let dt = setup.policy_dt();
    let steps = setup.steps(cfg.seconds);
    let settle = setup.steps(cfg.settle_seconds.max(dt)) - 1;
    let switch_seconds = if hand_overs.is_some() { cfg.hand_over_seconds } else { [0.0; 2] };
    let mut episodes = Vec::with_capacity(plan.len());
    for (b, chunk) in plan.chunks(batch.max(1)).enumerate() {
        let n = chunk.len();
        let seed = cfg.seed.wrapping_add((b + hand_overs.unwrap_or(0)) as u64);
        let mut env = LocomotionEnv::new(setup.locomotion_task(n, seed, cfg.seconds, switch_seconds)?);
        let mut actor = policy.locomotion(n)?;
        *actor_name = actor.name();
        let mut batch_eps: Vec<Episode> = chunk
            .iter()
            .enumerate()
            .map(|(i, &(leg, zero))| {
                env.task.fix_episodes(i, leg, zero);
                Episode {
                    leg,
                    hand_over: hand_overs.is_some(),
                    lifted: leg,
                    zero_command: zero,
                    com_start: env.task.sim().state(i).com_world.xy(),
                    ..Default::default()
                }
            })
            .collect();
        let mut actions = vec![0.0; n * NUM_JOINTS];
        let mut fresh = vec![true; n];
        let mut transition = alam_ppo::Transition::new(n);
        let mut running = vec![true; n];
        let mut commands = vec![[0.0f32; 3]; n];
        for step in 0..steps {
            actor.act(&mut env, &fresh, &mut actions);
            // The command the policy saw this step (a resample takes effect from the next).
            for (i, c) in commands.iter_mut().enumerate() {
                *c = env.task.command(i);
            }
            env.step(&actions, &mut transition);
            setup.count_env_steps(n as u64)?;
            for i in 0..n {
                if !running[i] {
                    continue;
                }
                let e = &mut batch_eps[i];
                if transition.done[i] {
                    // The env has been reset: its state is the next episode's.
                    e.fell = !transition.timeout[i];
                    e.steps = step + 1;
                    running[i] = false;
                    continue;
                }
                let s = env.task.sim().state(i);
                let (roll, pitch) = s.roll_pitch();
                if step == 0 {
                    e.last.previous_command = commands[i];
                } else if commands[i] != e.last.command {
                    e.last.previous_command = e.last.command;
                }
                e.last.command = commands[i];
                e.last.roll_pitch_height = [roll, pitch, s.base_position.z];
                // The leg lifted now (`scripted_leg.switch_seconds` hands it over mid-episode).
                let lifted = env.task.leg_states(i).iter().position(|&l| !l);
                e.last.hand_overs += (lifted != e.lifted) as usize;
                e.lifted = lifted;
                e.last.manipulation_foot = lifted.map_or([0.0; 3], |l| s.foot_pos_base[l].into());
                e.manipulation_foot_contacts += lifted.is_some_and(|l| s.foot_contact[l]) as usize;
                e.steps = step + 1;
                e.com_drift += (s.com_world.xy() - e.com_start).norm() as f64;
                if step >= settle {
                    let c = commands[i];
                    let v_des = Vector2::new(c[0], c[1]);
                    let err = (v_des - s.base_lin_vel.xy()).norm() as f64;
                    e.lin_error += err;
                    if let Some(k) = heading(v_des) {
                        e.heading_error[k] += err;
                        e.heading_steps[k] += 1;
                    }
                    e.yaw_error += (c[2] - s.base_ang_vel.z).abs() as f64;
                    e.tracked_steps += 1;
                }
            }
            fresh.copy_from_slice(&transition.done);
            if !running.iter().any(|&r| r) {
                break;
            }
        }
        episodes.extend(batch_eps);
    }
    Ok(episodes)
}
