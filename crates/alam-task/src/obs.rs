//! The observation layouts: one declared list of terms (name, size, scale, noise) per policy
//! input, used by the envs to write observations and by training, eval and export to read
//! them. Values are written as `scale · (raw + noise · U(−1, 1))` (legged_gym's convention).

use std::fmt;

use serde::Serialize;

/// One named block of an observation vector.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObsTerm {
    /// Name (paper symbol in the doc of [`ObsLayout`]'s constructors).
    pub name: &'static str,
    /// Number of values.
    pub size: usize,
    /// Multiplier applied to the raw value, per element.
    pub scale: Vec<f32>,
    /// Half-width of the uniform noise added to the raw value during training, per element.
    pub noise: Vec<f32>,
}

/// An ordered list of terms; the observation is their concatenation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObsLayout {
    /// Which policy input this is.
    pub name: &'static str,
    /// The terms in order.
    pub terms: Vec<ObsTerm>,
}

/// legged_gym's observation scales.
pub mod scales {
    /// Base linear velocity.
    pub const LIN_VEL: f32 = 2.0;
    /// Base angular velocity.
    pub const ANG_VEL: f32 = 0.25;
    /// Joint positions (relative to q_init).
    pub const DOF_POS: f32 = 1.0;
    /// Joint velocities.
    pub const DOF_VEL: f32 = 0.05;
}

fn term(name: &'static str, size: usize, scale: f32, noise: f32) -> ObsTerm {
    ObsTerm { name, size, scale: vec![scale; size], noise: vec![noise; size] }
}

/// Proprioception (Table 1): g, θ̇_B, q − q_init, q̇, b, r_B.
fn proprioception() -> Vec<ObsTerm> {
    vec![
        term("projected_gravity", 3, 1.0, 0.05),
        term("base_ang_vel", 3, scales::ANG_VEL, 0.2),
        term("joint_pos", 12, scales::DOF_POS, 0.01),
        term("joint_vel", 12, scales::DOF_VEL, 1.5),
        term("foot_contact", 4, 1.0, 0.0),
        term("foot_pos_base", 12, 1.0, 0.005),
    ]
}

impl ObsLayout {
    /// Locomotion policy input: proprioception, ℓ, base command c, last locomotion action.
    pub fn locomotion() -> Self {
        let mut terms = proprioception();
        terms.push(term("leg_state", 4, 1.0, 0.0));
        terms.push(ObsTerm {
            name: "base_command",
            size: 3,
            scale: vec![scales::LIN_VEL, scales::LIN_VEL, scales::ANG_VEL],
            noise: vec![0.0; 3],
        });
        terms.push(term("last_action", 12, 1.0, 0.0));
        Self { name: "locomotion", terms }
    }

    /// Privileged input of the encoder μ_pr (training only): v_cof, p_com,B, R, and with
    /// `base_velocity` the base's linear velocity v_B as well (legged_gym's teacher input; not
    /// in the paper's Table 1).
    pub fn privileged(base_velocity: bool) -> Self {
        let mut terms = vec![term("cof_velocity", 3, scales::LIN_VEL, 0.0)];
        if base_velocity {
            terms.push(term("base_lin_vel", 3, scales::LIN_VEL, 0.0));
        }
        terms.extend([
            term("com_base", 3, 1.0, 0.0),
            term("payload", 1, 1.0, 0.0),
            term("friction", 1, 1.0, 0.0),
            term("motor_strength", 12, 1.0, 0.0),
        ]);
        Self { name: "privileged", terms }
    }

    /// Manipulation & base-command policy input: proprioception, G_B, Ĝ_B, ℓ, r̂_B, last action.
    pub fn manipulation() -> Self {
        let mut terms = proprioception();
        terms.push(term("goal_base", 3, 1.0, 0.0));
        terms.push(term("projected_goal_base", 3, 1.0, 0.0));
        terms.push(term("leg_state", 4, 1.0, 0.0));
        terms.push(term("manipulation_foot_base", 3, 1.0, 0.005));
        terms.push(term("last_action", 6, 1.0, 0.0));
        Self { name: "manipulation", terms }
    }

    /// Total number of values.
    pub fn size(&self) -> usize {
        self.terms.iter().map(|t| t.size).sum()
    }

    /// Offset and term of the block called `name`.
    pub fn find(&self, name: &str) -> Option<(usize, &ObsTerm)> {
        let mut off = 0;
        for t in &self.terms {
            if t.name == name {
                return Some((off, t));
            }
            off += t.size;
        }
        None
    }
}

impl fmt::Display for ObsLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} ({} values)", self.name, self.size())?;
        writeln!(f, "  {:>6}  {:<24} {:>4}  {:<22} noise", "offset", "term", "size", "scale")?;
        let mut off = 0;
        for t in &self.terms {
            let uniform = |v: &[f32]| if v.iter().all(|x| *x == v[0]) { format!("{}", v[0]) } else { format!("{v:?}") };
            writeln!(f, "  {off:>6}  {:<24} {:>4}  {:<22} {}", t.name, t.size, uniform(&t.scale), uniform(&t.noise))?;
            off += t.size;
        }
        Ok(())
    }
}

/// Writes raw blocks through a layout: checks each block's name and size in order.
pub struct ObsWriter<'a> {
    layout: &'a ObsLayout,
    out: &'a mut [f32],
    term: usize,
    offset: usize,
    /// Noise amplitude multiplier (0 disables noise); draws come from `noise_source`.
    noise_level: f32,
}

impl<'a> ObsWriter<'a> {
    /// Starts writing `out` (exactly `layout.size()` long).
    pub fn new(layout: &'a ObsLayout, out: &'a mut [f32], noise_level: f32) -> Self {
        assert_eq!(out.len(), layout.size(), "{} observation length", layout.name);
        Self { layout, out, term: 0, offset: 0, noise_level }
    }

    /// Writes the next block; `name` must be the layout's next term. `uniform` yields U(−1, 1).
    pub fn put(&mut self, name: &str, raw: &[f32], uniform: &mut impl FnMut() -> f32) {
        let t = &self.layout.terms[self.term];
        assert_eq!(t.name, name, "{}: term {} is `{}`", self.layout.name, self.term, t.name);
        assert_eq!(raw.len(), t.size, "{}: `{name}` has {} values", self.layout.name, t.size);
        for (k, &x) in raw.iter().enumerate() {
            let noise = if self.noise_level > 0.0 && t.noise[k] > 0.0 {
                self.noise_level * t.noise[k] * uniform()
            } else {
                0.0
            };
            self.out[self.offset + k] = t.scale[k] * (x + noise);
        }
        self.offset += t.size;
        self.term += 1;
    }

    /// Checks that every term was written.
    pub fn finish(self) {
        assert_eq!(self.term, self.layout.terms.len(), "{}: not every term was written", self.layout.name);
    }
}
