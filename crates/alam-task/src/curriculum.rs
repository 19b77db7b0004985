//! The locomotion curriculum (the paper has none), by the stage's training progress: the
//! scripted leg's reach grows, so the policy first learns to stand and walk on three legs with
//! the lifted foot near its stance, then with the foot anywhere in its reach; and Table 2's
//! balance and auxiliary terms grow to their full weight (Hwangbo et al. 2019's curriculum
//! factor), so the policy first learns to follow the command, then to do it smoothly.
//! Zero commands, the command ranges and hand-overs of the scripted leg can ramp in too (all
//! off by default).

use serde::{Deserialize, Serialize};

/// Schedule of the curriculum as a function of training progress (iterations done / total).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Curriculum {
    /// Progress at which the scripted leg's reach scale starts to grow and at which it is
    /// full (1); [0, 0]: full reach from the start (no curriculum).
    pub reach_ramp: [f32; 2],
    /// Reach scale before the ramp: each goal is this fraction of the way from the stance foot
    /// to a goal drawn in the reach sphere.
    pub reach_start: f32,
    /// Progress at which the weight scale of Table 2's balance and auxiliary terms (every
    /// term but the three tracking terms) starts to grow and at which it is full (1); [0, 0]:
    /// full weights from the start, as the paper trains.
    pub shaping_ramp: [f32; 2],
    /// That weight scale before its ramp.
    pub shaping_start: f32,
    /// That weight scale after its ramp (1: Table 2's weights, the paper's).
    pub shaping_end: f32,
    /// Progress up to which every episode walks on four legs, and from which on the share of
    /// such extra four-leg episodes falls linearly to none (only `p_all_locomotion`'s); [0, 0]:
    /// the task's mix from the start.
    pub four_leg_ramp: [f32; 2],
    /// Progress at which zero base commands (`commands.zero_probability`) start to appear and
    /// at which they reach their full share; [0, 0]: the full share from the start. Late zero
    /// commands teach standing still to a policy that already walks.
    pub zero_command_ramp: [f32; 2],
    /// Progress at which the scale of the base-command ranges (v_x, v_y, θ̇_yaw alike) starts
    /// to grow and at which it is full (1); [0, 0]: the full ranges from the start, as the
    /// paper trains. legged_gym's and walk-these-ways' command curricula: slow commands first,
    /// so a three-leg gait exists before it is asked to go fast.
    pub speed_ramp: [f32; 2],
    /// That scale before its ramp.
    pub speed_start: f32,
    /// Progress at which three-leg episodes with hand-overs of the manipulation leg
    /// (`scripted_leg.switch_seconds`) start to appear and at which every three-leg episode has
    /// them; [0, 0]: every one from the start. Late hand-overs teach a policy that already
    /// stands on three legs to take one (`experiments/stage1/hand-over-late`).
    pub hand_over_ramp: [f32; 2],
}

impl Default for Curriculum {
    fn default() -> Self {
        Self {
            reach_ramp: [0.0, 0.2],
            reach_start: 0.1,
            shaping_ramp: [0.0, 0.0],
            shaping_start: 1.0,
            shaping_end: 1.0,
            four_leg_ramp: [0.0, 0.0],
            zero_command_ramp: [0.0, 0.0],
            speed_ramp: [0.0, 0.0],
            speed_start: 1.0,
            hand_over_ramp: [0.0, 0.0],
        }
    }
}

/// What the curriculum sets at one point of training.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    /// The scripted leg's reach scale.
    pub reach: f32,
    /// The weight scale of Table 2's balance and auxiliary terms.
    pub shaping: f32,
    /// Share of episodes put on four legs before the task's own draw.
    pub four_leg: f32,
    /// Scale of `commands.zero_probability` (1: its full share).
    pub zero_command: f32,
    /// Scale of the base-command ranges (1: the configured ranges).
    pub speed: f32,
    /// Share of three-leg episodes whose manipulation leg is handed over within the episode
    /// (where `scripted_leg.switch_seconds` asks for hand-overs at all).
    pub hand_over: f32,
}

impl Schedule {
    /// No curriculum: full reach, full weights, the task's leg mix (eval, adaptation, a fresh task).
    pub const FULL: Self =
        Self { reach: 1.0, shaping: 1.0, four_leg: 0.0, zero_command: 1.0, speed: 1.0, hand_over: 1.0 };

    /// The probability that an episode walks on four legs, given the task's `p_all_locomotion`.
    pub fn p_all_locomotion(&self, p_all_locomotion: f32) -> f32 {
        self.four_leg + (1.0 - self.four_leg) * p_all_locomotion
    }
}

/// `start` up to the ramp [a, b], linear through it, `end` after it.
pub fn ramp([a, b]: [f32; 2], start: f32, end: f32, progress: f32) -> f32 {
    let t = if progress >= b {
        1.0
    } else if progress <= a {
        0.0
    } else {
        (progress - a) / (b - a)
    };
    start + (end - start) * t
}

impl Curriculum {
    /// The schedule at `progress` in [0, 1].
    pub fn at(&self, progress: f32) -> Schedule {
        Schedule {
            reach: ramp(self.reach_ramp, self.reach_start, 1.0, progress),
            shaping: ramp(self.shaping_ramp, self.shaping_start, self.shaping_end, progress),
            four_leg: 1.0 - ramp(self.four_leg_ramp, 0.0, 1.0, progress),
            zero_command: ramp(self.zero_command_ramp, 0.0, 1.0, progress),
            speed: ramp(self.speed_ramp, self.speed_start, 1.0, progress),
            hand_over: ramp(self.hand_over_ramp, 0.0, 1.0, progress),
        }
    }

    /// Checks ranges; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        for (key, [a, b], start) in [
            ("reach", self.reach_ramp, self.reach_start),
            ("shaping", self.shaping_ramp, self.shaping_start),
            ("four_leg", self.four_leg_ramp, 0.0),
            ("zero_command", self.zero_command_ramp, 0.0),
            ("speed", self.speed_ramp, self.speed_start),
            ("hand_over", self.hand_over_ramp, 0.0),
        ] {
            if !(0.0..=1.0).contains(&a) || !(0.0..=1.0).contains(&b) || a > b {
                return Err(format!("curriculum.{key}_ramp must be [a, b] with 0 ≤ a ≤ b ≤ 1, got [{a}, {b}]"));
            }
            if !(0.0..=1.0).contains(&start) {
                return Err(format!("curriculum.{key}_start must be in [0, 1], got {start}"));
            }
        }
        if !(self.shaping_end > 0.0 && self.shaping_end <= 1.0) {
            return Err(format!("curriculum.shaping_end must be in (0, 1], got {}", self.shaping_end));
        }
        Ok(())
    }
}
