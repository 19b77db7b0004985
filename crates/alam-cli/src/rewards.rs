//! `alam rewards`: every reward term of both policies with the weight and constant in force,
//! where its default comes from, and how the terms combine.

use std::path::PathBuf;

use alam_task::TaskConfig;
use alam_task::rewards::{Combine, TermInForce};
use alam_train::{RunDir, TrainConfig};

/// Which config to show.
#[derive(clap::Args, Debug)]
pub struct RewardsArgs {
    /// A config file (default: the embedded default).
    #[arg(long, value_name = "FILE", conflicts_with = "run")]
    config: Option<PathBuf>,
    /// A run folder: its resolved config.
    #[arg(long, value_name = "DIR")]
    run: Option<PathBuf>,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

/// One policy's reward as the config has it.
#[derive(serde::Serialize)]
struct PolicyRewards {
    policy: &'static str,
    /// How the weighted terms combine.
    combine: String,
    /// Every weighted term is multiplied by this (the policy step, legged_gym's convention).
    scale: f32,
    /// What the curriculum does to the non-task terms.
    shaping: String,
    /// Which joints and feet the joint and foot terms count.
    joints: String,
    terms: Vec<TermInForce>,
}

/// Prints both policies' reward terms for the chosen config (table or JSON).
pub fn run(a: RewardsArgs) -> anyhow::Result<()> {
    let cfg = match (&a.config, &a.run) {
        (Some(path), _) => TrainConfig::load(path)?,
        (None, Some(dir)) => {
            let run = RunDir::new(dir.clone());
            anyhow::ensure!(run.exists(), "--run {}: not a run folder (no config.toml)", dir.display());
            run.config()?
        }
        (None, None) => TrainConfig::embedded_default(),
    };
    let t = &cfg.task;
    let policies = [
        PolicyRewards {
            policy: "locomotion (Table 2)",
            combine: describe(t.locomotion_combine()),
            scale: scale(t),
            shaping: shaping(t),
            joints: if t.reward_constants.locomotion_legs_only {
                "joint and foot terms count the locomotion legs only (reward_constants.locomotion_legs_only)".into()
            } else {
                "joint and foot terms count all four legs".into()
            },
            terms: t.locomotion_terms_in_force(),
        },
        PolicyRewards {
            policy: "manipulation & base command (Table 3)",
            combine: describe(t.manipulation_combine()),
            scale: scale(t),
            shaping: "none".into(),
            joints: if t.reward_constants.manipulation_leg_only {
                "joint_vel, joint_acc, joint_limits count the manipulation leg's joints only (reward_constants.manipulation_leg_only)".into()
            } else {
                "joint_vel, joint_acc, joint_limits count all 12 joints".into()
            },
            terms: t.manipulation_terms_in_force(),
        },
    ];
    if a.json {
        println!("{}", serde_json::to_string_pretty(&policies)?);
        return Ok(());
    }
    for p in &policies {
        println!("{}: {}; each term × {}; shaping: {}", p.policy, p.combine, p.scale, p.shaping);
        println!("  {}", p.joints);
        println!("  {:<26} {:>9} {:>9}  {:<5} {:<26} default from", "term", "weight", "default", "task", "constant");
        for term in &p.terms {
            let constant = term.constant.map_or(String::new(), |(k, v)| format!("{k} = {v}"));
            let changed = if term.weight != term.default_weight { " · changed by the config" } else { "" };
            println!(
                "  {:<26} {:>9} {:>9}  {:<5} {:<26} {}{changed}",
                term.name,
                term.weight,
                term.default_weight,
                if term.task { "yes" } else { "" },
                constant,
                term.source
            );
        }
        println!();
    }
    Ok(())
}

fn describe(c: Combine) -> String {
    match c {
        Combine::Sum => "the sum of the weighted terms".into(),
        Combine::ClipAtZero => "the sum of the weighted terms, clipped at zero".into(),
        Combine::Multiplicative { sigma } => format!("r_pos · exp(r_neg / {sigma}) of the weighted terms"),
    }
}

fn scale(t: &TaskConfig) -> f32 {
    if t.scale_rewards_by_dt { t.policy_dt() } else { 1.0 }
}

fn shaping(t: &TaskConfig) -> String {
    let c = &t.curriculum;
    if c.shaping_ramp == [0.0, 0.0] {
        if c.shaping_end == 1.0 { "none".into() } else { format!("non-task weights × {} in stage 1", c.shaping_end) }
    } else {
        format!(
            "non-task weights × {} until {} of stage 1, × {} from {} on",
            c.shaping_start, c.shaping_ramp[0], c.shaping_end, c.shaping_ramp[1]
        )
    }
}
