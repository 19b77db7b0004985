//! The observation layouts: one declared list of terms (name, size, scale, noise) per policy
//! input, used by the envs to write observations and by training, eval and export to read
//! them. Values are written as `scale · (raw + noise · U(−1, 1))` (legged_gym's convention).

use std::fmt;

use alam_robot::{NUM_JOINTS, NUM_LEGS};
use alam_sim::{EnvRng, RobotState};
use rand::RngExt;
use serde::Serialize;

use crate::geometry::{LegStates, cof_velocity};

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
    /// What the raw value is, in a sentence: frame, reference point, units, formula and the
    /// constants it needs (`policy.json` carries it, so a deployer can write the observation).
    pub definition: &'static str,
    /// What the term becomes under the robot's left–right mirror.
    #[serde(skip)]
    pub mirror: Mirror,
}

/// The sagittal mirror of the Go1 (y → −y in the trunk frame): legs FR ↔ FL and RR ↔ RL.
pub const LEG_MIRROR: [usize; NUM_LEGS] = [1, 0, 3, 2];

/// How an observation or action block maps under the robot's left–right (sagittal) mirror,
/// as a signed permutation of its values (the symmetry of Mittal et al. 2024, rsl_rl's
/// `symmetry_cfg`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mirror {
    /// Unchanged (payload, friction).
    Invariant,
    /// A polar vector (x, y, z) in the trunk frame: y flips.
    Vector,
    /// An axial vector (angular velocity) in the trunk frame: x and z flip.
    Axial,
    /// One value per leg: the legs swap.
    PerLeg,
    /// One vector per leg: the legs swap and y flips.
    PerLegVector,
    /// Joint angles, velocities or position actions in leg order: the legs swap and the hip
    /// (ab/adduction, axis x) flips; thigh and calf turn about y and keep their sign.
    JointAngles,
    /// One magnitude per joint (motor strength): the legs swap.
    PerJoint,
    /// A base command (v_x, v_y, ω_z): v_y and ω_z flip.
    BaseCommand,
    /// The manipulation & base-command action (a_man of the manipulation leg: hip, thigh,
    /// calf; then a_cmd as a base command).
    ManipulationAction,
}

impl Mirror {
    /// `(source, sign)` per value of a block of `size` values: the mirrored block's value `i`
    /// is `sign · block[source]`.
    pub fn signed_permutation(self, size: usize) -> Vec<(usize, f32)> {
        let leg_swap = |per_leg: usize, sign: &dyn Fn(usize) -> f32| -> Vec<(usize, f32)> {
            (0..size).map(|i| (LEG_MIRROR[i / per_leg] * per_leg + i % per_leg, sign(i % per_leg))).collect()
        };
        let flip = |i: usize, flipped: &[usize]| if flipped.contains(&i) { -1.0 } else { 1.0 };
        match self {
            Mirror::Invariant => (0..size).map(|i| (i, 1.0)).collect(),
            Mirror::Vector => (0..size).map(|i| (i, flip(i, &[1]))).collect(),
            Mirror::Axial => (0..size).map(|i| (i, flip(i, &[0, 2]))).collect(),
            Mirror::BaseCommand => (0..size).map(|i| (i, flip(i, &[1, 2]))).collect(),
            Mirror::ManipulationAction => (0..size).map(|i| (i, flip(i, &[0, 4, 5]))).collect(),
            Mirror::PerLeg => leg_swap(1, &|_| 1.0),
            Mirror::PerLegVector => leg_swap(3, &|k| flip(k, &[1])),
            Mirror::JointAngles => leg_swap(3, &|k| flip(k, &[0])),
            Mirror::PerJoint => leg_swap(3, &|_| 1.0),
        }
    }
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

fn term(name: &'static str, size: usize, scale: f32, noise: f32, mirror: Mirror, definition: &'static str) -> ObsTerm {
    ObsTerm { name, size, scale: vec![scale; size], noise: vec![noise; size], definition, mirror }
}

/// ℓ's definition, in both policies' inputs.
const LEG_STATE: &str =
    "ℓ per leg in leg_order: 1 for a locomotion leg, 0 for the manipulation leg (all 1 on four legs)";

/// Proprioception (Table 1): g, θ̇_B, q − q_init, q̇, b, r_B.
fn proprioception() -> Vec<ObsTerm> {
    vec![
        term(
            "projected_gravity",
            3,
            1.0,
            0.05,
            Mirror::Vector,
            "the unit gravity direction (0, 0, −1) of the world expressed in the trunk frame (x forward, y left, z up), dimensionless",
        ),
        term(
            "base_ang_vel",
            3,
            scales::ANG_VEL,
            0.2,
            Mirror::Axial,
            "the trunk's angular velocity in the trunk frame, rad/s",
        ),
        term(
            "joint_pos",
            12,
            scales::DOF_POS,
            0.01,
            Mirror::JointAngles,
            "q − default_joint_positions, rad, in joint_names order",
        ),
        term("joint_vel", 12, scales::DOF_VEL, 1.5, Mirror::JointAngles, "q̇, rad/s, in joint_names order"),
        term(
            "foot_contact",
            4,
            1.0,
            0.0,
            Mirror::PerLeg,
            "per leg in leg_order: 1 where the ground's normal (world z) force on the foot exceeds 1 N, else 0",
        ),
        term(
            "foot_pos_base",
            12,
            1.0,
            0.005,
            Mirror::PerLegVector,
            "per leg in leg_order: the foot point (the calf's foot sphere centre, URDF foot link) minus the trunk origin, in the trunk frame, m",
        ),
    ]
}

impl ObsLayout {
    /// Locomotion policy input: proprioception, ℓ, base command c, last locomotion action.
    pub fn locomotion() -> Self {
        let mut terms = proprioception();
        terms.push(term("leg_state", 4, 1.0, 0.0, Mirror::PerLeg, LEG_STATE));
        terms.push(ObsTerm {
            name: "base_command",
            size: 3,
            scale: vec![scales::LIN_VEL, scales::LIN_VEL, scales::ANG_VEL],
            noise: vec![0.0; 3],
            definition: "c = (v_x, v_y in m/s in the trunk frame, yaw rate in rad/s): the base command in force (in the manipulation task from a_cmd: see base_command_from_action)",
            mirror: Mirror::BaseCommand,
        });
        terms.push(term("last_action", 12, 1.0, 0.0, Mirror::JointAngles, "the locomotion policy's previous output actions (12, joint_names order) with the manipulation leg's three set to 0; zeros at an episode's start"));
        Self { name: "locomotion", terms }
    }

    /// Privileged input of the encoder μ_pr (training only): v_cof, p_com,B, R, and with
    /// `base_velocity` the base's linear velocity v_B as well (legged_gym's teacher input; not
    /// in the paper's Table 1).
    pub fn privileged(base_velocity: bool) -> Self {
        let mut terms = vec![term(
            "cof_velocity",
            3,
            scales::LIN_VEL,
            0.0,
            Mirror::Vector,
            "v_cof: the mean world velocity of the locomotion legs' foot points, in the trunk frame, m/s (training only)",
        )];
        if base_velocity {
            terms.push(term(
                "base_lin_vel",
                3,
                scales::LIN_VEL,
                0.0,
                Mirror::Vector,
                "the trunk's linear velocity in the trunk frame, m/s (training only)",
            ));
        }
        terms.extend([
            term(
                "com_base",
                3,
                1.0,
                0.0,
                Mirror::Vector,
                "the whole robot's centre of mass minus the trunk origin, in the trunk frame, m (training only)",
            ),
            term(
                "payload",
                1,
                1.0,
                0.0,
                Mirror::Invariant,
                "the extra trunk mass drawn by domain randomisation, kg (training only)",
            ),
            term(
                "friction",
                1,
                1.0,
                0.0,
                Mirror::Invariant,
                "the foot–ground friction coefficient drawn by domain randomisation (training only)",
            ),
            term(
                "motor_strength",
                12,
                1.0,
                0.0,
                Mirror::PerJoint,
                "each joint's torque multiplier drawn by domain randomisation, joint_names order (training only)",
            ),
        ]);
        Self { name: "privileged", terms }
    }

    /// Manipulation & base-command policy input: proprioception, G_B, Ĝ_B, ℓ, r̂_B, last action.
    pub fn manipulation() -> Self {
        let mut terms = proprioception();
        terms.push(term("goal_base", 3, 1.0, 0.0, Mirror::Vector, "G_B: the goal minus the trunk origin, in the trunk frame, m; its horizontal part capped at observed_goal_max_distance_m where that is > 0 (direction and height kept)"));
        terms.push(term("projected_goal_base", 3, 1.0, 0.0, Mirror::Vector, "Ĝ_B: the true G_B (uncapped) projected onto the manipulation leg's reach sphere, the point of the sphere about its hip (hip_positions_base) of radius reach_sphere_radius_m nearest G_B, or G_B itself inside it, trunk frame, m"));
        terms.push(term("leg_state", 4, 1.0, 0.0, Mirror::PerLeg, LEG_STATE));
        terms.push(term(
            "manipulation_foot_base",
            3,
            1.0,
            0.005,
            Mirror::Vector,
            "r̂_B: the manipulation leg's foot point (as foot_pos_base) in the trunk frame, m",
        ));
        terms.push(term("last_action", 6, 1.0, 0.0, Mirror::ManipulationAction, "the manipulation policy's previous output (a_man: 3 joint offsets of the manipulation leg, then a_cmd: 3), unmasked; zeros at an episode's start"));
        Self { name: "manipulation", terms }
    }

    /// Total number of values.
    pub fn size(&self) -> usize {
        self.terms.iter().map(|t| t.size).sum()
    }

    /// The layout's left–right mirror as a signed permutation: the mirrored observation's
    /// value `i` is `sign[i] · obs[source[i]]` (of the raw or scaled values alike: the scales
    /// are per term, and a term maps into itself).
    pub fn mirror(&self) -> (Vec<usize>, Vec<f32>) {
        let (mut source, mut sign) = (Vec::with_capacity(self.size()), Vec::with_capacity(self.size()));
        let mut off = 0;
        for t in &self.terms {
            for (k, s) in t.mirror.signed_permutation(t.size) {
                source.push(off + k);
                sign.push(s);
            }
            off += t.size;
        }
        (source, sign)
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

/// A draw of U(−1, 1), the observation noise's shape.
pub(crate) fn uniform_pm1(rng: &mut EnvRng) -> f32 {
    rng.random_range(-1.0..1.0)
}

/// Writes the proprioceptive blocks (Table 1) through `w`.
pub(crate) fn write_proprioception(w: &mut ObsWriter, s: &RobotState, q_init: &[f32; NUM_JOINTS], rng: &mut EnvRng) {
    let mut u = || uniform_pm1(rng);
    w.put("projected_gravity", s.projected_gravity.as_slice(), &mut u);
    w.put("base_ang_vel", s.base_ang_vel.as_slice(), &mut u);
    let q: [f32; NUM_JOINTS] = std::array::from_fn(|j| s.q[j] - q_init[j]);
    w.put("joint_pos", &q, &mut u);
    w.put("joint_vel", &s.qd, &mut u);
    let b: [f32; NUM_LEGS] = std::array::from_fn(|l| if s.foot_contact[l] { 1.0 } else { 0.0 });
    w.put("foot_contact", &b, &mut u);
    let r: [f32; 12] = std::array::from_fn(|k| s.foot_pos_base[k / 3][k % 3]);
    w.put("foot_pos_base", &r, &mut u);
}

/// ℓ as the observation writes it (1: a locomotion leg).
pub(crate) fn leg_state_values(legs: &LegStates) -> [f32; NUM_LEGS] {
    std::array::from_fn(|l| if legs[l] { 1.0 } else { 0.0 })
}

/// Writes the privileged blocks: v_cof, p_com,B, R.
pub(crate) fn write_privileged(out: &mut [f32], layout: &ObsLayout, s: &RobotState, legs: &LegStates, r: [f32; 14]) {
    let mut w = ObsWriter::new(layout, out, 0.0);
    let mut none = || 0.0;
    w.put("cof_velocity", cof_velocity(&s.foot_vel_world, &s.base_orientation, legs).as_slice(), &mut none);
    if layout.find("base_lin_vel").is_some() {
        w.put("base_lin_vel", s.base_lin_vel.as_slice(), &mut none);
    }
    w.put("com_base", s.com_base.as_slice(), &mut none);
    w.put("payload", &r[0..1], &mut none);
    w.put("friction", &r[1..2], &mut none);
    w.put("motor_strength", &r[2..14], &mut none);
    w.finish();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mirrored(layout: &ObsLayout, x: &[f32]) -> Vec<f32> {
        let (source, sign) = layout.mirror();
        source.iter().zip(&sign).map(|(&j, s)| s * x[j]).collect()
    }

    /// An observation whose value i is i + 1, and its mirror.
    fn numbered_and_mirrored(layout: &ObsLayout) -> (Vec<f32>, Vec<f32>) {
        let x: Vec<f32> = (0..layout.size()).map(|i| i as f32 + 1.0).collect();
        let m = mirrored(layout, &x);
        (x, m)
    }

    fn block<'a>(layout: &ObsLayout, x: &'a [f32], name: &str) -> &'a [f32] {
        let (off, t) = layout.find(name).unwrap();
        &x[off..off + t.size]
    }

    #[test]
    fn every_term_of_every_layout_says_what_it_is() {
        let layouts = [ObsLayout::locomotion(), ObsLayout::manipulation(), ObsLayout::privileged(true)];
        for t in layouts.iter().flat_map(|l| &l.terms) {
            assert!(t.definition.len() > 30, "{}: a definition of a sentence, got {:?}", t.name, t.definition);
            let vector = !t.name.starts_with("joint")
                && (t.name.ends_with("_base") || t.name.contains("vel") || t.name.contains("gravity"));
            assert!(!vector || t.definition.contains("frame"), "{}: a vector's definition names its frame", t.name);
        }
    }

    #[test]
    fn every_layouts_mirror_is_a_signed_involution_within_each_term() {
        for layout in [ObsLayout::locomotion(), ObsLayout::privileged(true), ObsLayout::manipulation()] {
            let (source, sign) = layout.mirror();
            assert_eq!(source.len(), layout.size());
            let mut off = 0;
            for t in &layout.terms {
                for i in off..off + t.size {
                    assert!((off..off + t.size).contains(&source[i]), "{}: {} maps out of itself", layout.name, t.name);
                    assert_eq!(source[source[i]], i, "{}: {} is not an involution", layout.name, t.name);
                    assert!(sign[i].abs() == 1.0 && sign[source[i]] == sign[i], "{}: {}", layout.name, t.name);
                }
                off += t.size;
            }
        }
    }

    #[test]
    fn the_locomotion_mirror_swaps_left_and_right_and_flips_lateral_values() {
        let layout = ObsLayout::locomotion();
        let (x, m) = numbered_and_mirrored(&layout);
        let (b, bm) = (|n| block(&layout, &x, n), |n| block(&layout, &m, n));
        let [gx, gy, gz] = b("projected_gravity").try_into().unwrap();
        assert_eq!(bm("projected_gravity"), [gx, -gy, gz]);
        let [wx, wy, wz] = b("base_ang_vel").try_into().unwrap();
        assert_eq!(bm("base_ang_vel"), [-wx, wy, -wz], "roll and yaw rates flip, pitch rate stays");
        let [vx, vy, yaw] = b("base_command").try_into().unwrap();
        assert_eq!(bm("base_command"), [vx, -vy, -yaw]);
        for name in ["joint_pos", "joint_vel", "last_action"] {
            let (q, qm) = (b(name), bm(name));
            // FR (0..3) ↔ FL (3..6), RR (6..9) ↔ RL (9..12); hip ab/adduction flips.
            assert_eq!(&qm[0..3], &[-q[3], q[4], q[5]], "{name}: FR gets FL's");
            assert_eq!(&qm[9..12], &[-q[6], q[7], q[8]], "{name}: RL gets RR's");
        }
        let (r, rm) = (b("foot_pos_base"), bm("foot_pos_base"));
        assert_eq!(&rm[3..6], &[r[0], -r[1], r[2]], "FL's foot is FR's, mirrored");
        for name in ["leg_state", "foot_contact"] {
            let (l, lm) = (b(name), bm(name));
            assert_eq!(lm, [l[1], l[0], l[3], l[2]], "{name}");
        }
    }

    #[test]
    fn the_manipulation_mirror_flips_the_goal_and_the_lateral_commands() {
        let layout = ObsLayout::manipulation();
        let (x, m) = numbered_and_mirrored(&layout);
        let (b, bm) = (|n| block(&layout, &x, n), |n| block(&layout, &m, n));
        for name in ["goal_base", "projected_goal_base", "manipulation_foot_base"] {
            let [gx, gy, gz] = b(name).try_into().unwrap();
            assert_eq!(bm(name), [gx, -gy, gz], "{name}");
        }
        let l = b("leg_state");
        assert_eq!(bm("leg_state"), [l[1], l[0], l[3], l[2]]);
        // a_man (hip, thigh, calf of the manipulation leg), then a_cmd (v_x, v_y, ω_z).
        let a = b("last_action");
        assert_eq!(bm("last_action"), [-a[0], a[1], a[2], a[3], -a[4], -a[5]]);
        let q = b("joint_pos");
        assert_eq!(&bm("joint_pos")[3..6], &[-q[0], q[1], q[2]], "FL gets FR's");
    }
}
