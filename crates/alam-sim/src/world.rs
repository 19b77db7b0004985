//! A rapier world holding the ground and a few Go1s, each one env, stepped under explicit PD
//! torques.
//!
//! Joints are rapier impulse joints (measured ~6× faster than reduced-coordinate multibodies
//! at equal iterations for this robot); the PD torque τ = κP·(q_target − q) − κD·q̇ is applied
//! every physics step as an equal and opposite torque pair about the joint's world axis.
//!
//! Several robots share one world so that rapier's solver can batch their joint constraints
//! into SIMD lanes (it only vectorises a constraint colour with enough joints in it). Robots
//! never touch each other (collision groups) and stand on a grid of origins; every position
//! in the read-out is relative to the robot's own origin, so an env cannot tell it has company.

use alam_robot::{LegKinematics, NUM_JOINTS, NUM_LEGS, RobotModel, Shape, leg_joints};
use nalgebra::{Isometry3, Quaternion, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{RandomizationConfig, SimConfig};
use crate::ground::{GroundDispatcher, HALF_THICKNESS as GROUND_HALF_THICKNESS, ground_shape};
use crate::state::RobotState;

/// The 14 randomised parameters R of Table 1: payload, friction and 12 motor strengths.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DomainParams {
    /// Extra trunk mass, kg.
    pub payload: f32,
    /// Foot–ground friction coefficient.
    pub friction: f32,
    /// Per-joint factor on the PD torque.
    pub motor_strength: [f32; NUM_JOINTS],
}

impl DomainParams {
    /// Nominal parameters (evaluation, §3.1.1): no payload, friction 0.8, full strength.
    pub fn nominal() -> Self {
        Self { payload: 0.0, friction: crate::config::NOMINAL_FRICTION, motor_strength: [1.0; NUM_JOINTS] }
    }

    /// Draws parameters uniformly from the configured ranges.
    pub fn sample(cfg: &RandomizationConfig, rng: &mut impl Rng) -> Self {
        let mut u = |r: [f32; 2]| uniform(rng, r[0], r[1]);
        let payload = u(cfg.payload);
        let friction = u(cfg.friction);
        let mut motor_strength = [1.0; NUM_JOINTS];
        for s in &mut motor_strength {
            *s = u(cfg.motor_strength);
        }
        Self { payload, friction, motor_strength }
    }

    /// The privileged vector R: [payload, friction, strength × 12].
    pub fn as_vector(&self) -> [f32; 14] {
        let mut r = [0.0; 14];
        r[0] = self.payload;
        r[1] = self.friction;
        r[2..].copy_from_slice(&self.motor_strength);
        r
    }
}

/// Collider slots within a robot, stored in each collider's user data beside the robot index.
const SLOT_TRUNK: u128 = 0;
const SLOT_THIGH: u128 = 1;
const SLOT_CALF: u128 = 5;
const SLOT_FOOT: u128 = 9;
const SLOTS: u128 = 16;

/// Number of rigid bodies per robot: trunk plus hip, thigh and calf per leg.
pub const NUM_BODIES: usize = 1 + NUM_JOINTS;

/// A foot counts as in contact above this normal force, N (legged_gym's threshold).
pub const CONTACT_FORCE_THRESHOLD: f32 = 1.0;

/// Distance between neighbouring robot origins in a shared world, m.
const ROBOT_SPACING: f32 = 4.0;

/// What every robot of a world shares: the model's joints, limits and geometry.
struct Layout {
    /// Parent body index of joint j (body `1 + j` is its child).
    parent: [usize; NUM_JOINTS],
    /// Joint axis in the child frame.
    axis: [Vector; NUM_JOINTS],
    /// Rotation of the child frame in the parent frame at q = 0.
    frame_rot: [Rotation; NUM_JOINTS],
    /// Joint origin (the child frame's origin) in the parent frame.
    anchor: [Vector; NUM_JOINTS],
    effort: [f32; NUM_JOINTS],
    lower: [f32; NUM_JOINTS],
    upper: [f32; NUM_JOINTS],
    soft_lower: [f32; NUM_JOINTS],
    soft_upper: [f32; NUM_JOINTS],
    foot_offset: [Vector; NUM_LEGS],
    foot_radius: f32,
    kinematics: [LegKinematics; NUM_LEGS],
    trunk_inertial: alam_robot::Inertial,
    /// Mass of each body (trunk without payload), kg.
    body_mass: [f32; NUM_BODIES],
    /// Centre of mass of each body in its frame, m.
    body_com: [Vector; NUM_BODIES],
}

/// One robot's handles and controller state.
#[derive(Clone, Serialize, Deserialize)]
struct Robot {
    /// Trunk first, then per leg hip, thigh, calf.
    bodies: [RigidBodyHandle; NUM_BODIES],
    colliders: Vec<ColliderHandle>,
    /// This robot's origin in the shared world.
    origin: Vector,
    params: DomainParams,
    q_target: [f32; NUM_JOINTS],
    torques: [f32; NUM_JOINTS],
    /// Last joint reading, to unwrap angles past ±π (the thigh's range reaches 4.5 rad).
    q_last: [f32; NUM_JOINTS],
    /// rapier quarantined one of this robot's bodies (non-finite state) since the last reset.
    faulted: bool,
}

/// Everything of a [`Go1World`] that changes as it runs: rapier's state (bodies, contacts and
/// their warm-start impulses, islands, broad phase) and each robot's controller.
#[derive(Serialize, Deserialize)]
pub struct WorldSnapshot {
    world: PhysicsWorld,
    robots: Vec<Robot>,
    kp: f32,
    kd: f32,
}

/// A rapier world with the ground plane and `num_robots` Go1s (one env each).
pub struct Go1World {
    world: PhysicsWorld,
    ground: ColliderHandle,
    layout: Layout,
    robots: Vec<Robot>,
    kp: f32,
    kd: f32,
}

pub(crate) fn to_glam(v: &Vector3<f32>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

pub(crate) fn to_na(v: Vector) -> Vector3<f32> {
    Vector3::new(v.x, v.y, v.z)
}

fn quat_to_na(q: Rotation) -> UnitQuaternion<f32> {
    UnitQuaternion::new_unchecked(Quaternion::new(q.w, q.x, q.y, q.z))
}

fn quat_to_glam(q: &UnitQuaternion<f32>) -> Rotation {
    Rotation::from_xyzw(q.i, q.j, q.k, q.w)
}

fn iso_to_pose(iso: &Isometry3<f32>) -> Pose {
    Pose::from_parts(to_glam(&iso.translation.vector), quat_to_glam(&iso.rotation))
}

fn shape_to_collider(shape: &Shape) -> ColliderBuilder {
    match shape {
        Shape::Cuboid { half_extents: h } => ColliderBuilder::cuboid(h.x, h.y, h.z),
        Shape::Sphere { radius } => ColliderBuilder::ball(*radius),
        Shape::Capsule { radius, half_length } => ColliderBuilder::capsule_z(*half_length, *radius),
    }
}

/// Mass properties of a body with `extra_mass` added at its CoM (inertia scaled with the mass).
fn mass_properties(i: &alam_robot::Inertial, extra_mass: f32) -> MassProperties {
    let m = i.inertia;
    let scale = (i.mass + extra_mass) / i.mass;
    let mat = Matrix::from_cols_array(&[
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
        m[(0, 2)],
        m[(1, 2)],
        m[(2, 2)],
    ]) * scale;
    MassProperties::with_inertia_matrix(to_glam(&i.com), i.mass + extra_mass, mat)
}

/// Wraps an angle difference into (−π, π].
fn wrap_pi(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    a - TAU * ((a + PI) / TAU).floor()
}

impl Layout {
    fn new(model: &RobotModel, cfg: &SimConfig) -> Self {
        let mut l = Layout {
            parent: [0; NUM_JOINTS],
            axis: [Vector::X; NUM_JOINTS],
            frame_rot: [Rotation::IDENTITY; NUM_JOINTS],
            anchor: [Vector::ZERO; NUM_JOINTS],
            effort: [0.0; NUM_JOINTS],
            lower: [0.0; NUM_JOINTS],
            upper: [0.0; NUM_JOINTS],
            soft_lower: [0.0; NUM_JOINTS],
            soft_upper: [0.0; NUM_JOINTS],
            foot_offset: [Vector::ZERO; NUM_LEGS],
            foot_radius: model.legs[0].foot_radius,
            kinematics: std::array::from_fn(|leg| LegKinematics::new(model, leg)),
            trunk_inertial: model.trunk.inertial.clone(),
            body_mass: [0.0; NUM_BODIES],
            body_com: [Vector::ZERO; NUM_BODIES],
        };
        let bodies = std::iter::once(&model.trunk).chain(model.legs.iter().flat_map(|leg| leg.bodies.iter()));
        for (i, b) in bodies.enumerate() {
            l.body_mass[i] = b.inertial.mass;
            l.body_com[i] = to_glam(&b.inertial.com);
        }
        for j in 0..NUM_JOINTS {
            let spec = model.joint(j);
            l.parent[j] = if j % 3 == 0 { 0 } else { j }; // the trunk, or the previous link's body
            l.axis[j] = to_glam(&spec.axis);
            l.frame_rot[j] = quat_to_glam(&spec.origin.rotation);
            l.anchor[j] = to_glam(&spec.origin.translation.vector);
            l.effort[j] = spec.effort;
            l.lower[j] = spec.lower;
            l.upper[j] = spec.upper;
            let mid = 0.5 * (spec.lower + spec.upper);
            let half = 0.5 * (spec.upper - spec.lower) * cfg.soft_joint_limit;
            l.soft_lower[j] = mid - half;
            l.soft_upper[j] = mid + half;
        }
        for leg in 0..NUM_LEGS {
            l.foot_offset[leg] = to_glam(&model.legs[leg].foot_offset);
        }
        l
    }
}

impl Go1World {
    /// Builds a world with the ground plane and `num_robots` robots standing in the default pose.
    pub fn new(model: &RobotModel, cfg: &SimConfig, num_robots: usize) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        let ip = &mut world.integration_parameters;
        ip.dt = cfg.dt;
        ip.num_solver_iterations = cfg.solver_iterations;
        ip.num_internal_pgs_iterations = cfg.pgs_iterations;
        ip.num_internal_stabilization_iterations = cfg.stabilization_iterations;
        ip.warmstart_joints = cfg.warmstart_joints;
        ip.max_ccd_substeps = 0;

        // Robot colliders touch only the ground (group 2); the ground touches the robots (group 1).
        let robot_groups = InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);
        let ground_groups = InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
        // A wide box whose contacts are the half-space's of its top face (see `ground`).
        world.narrow_phase = NarrowPhase::with_query_dispatcher(GroundDispatcher);
        let ground = world.colliders.insert(
            ColliderBuilder::new(ground_shape())
                .translation(Vector::new(0.0, 0.0, -GROUND_HALF_THICKNESS))
                .collision_groups(ground_groups)
                .friction(crate::config::NOMINAL_FRICTION),
        );
        let layout = Layout::new(model, cfg);
        let side = (num_robots as f32).sqrt().ceil() as usize;
        let mut robots = Vec::with_capacity(num_robots);
        for r in 0..num_robots {
            let origin = Vector::new((r % side) as f32 * ROBOT_SPACING, (r / side) as f32 * ROBOT_SPACING, 0.0);
            robots.push(Self::add_robot(&mut world, model, &layout, r, origin, robot_groups));
        }
        let mut w = Self { world, ground, layout, robots, kp: cfg.kp, kd: cfg.kd };
        let q0 = alam_robot::default_joint_pose();
        let h = w.standing_height(&q0, 0.0);
        for r in 0..num_robots {
            w.set_pose(r, &Isometry3::translation(0.0, 0.0, h), &q0);
        }
        w
    }

    fn add_robot(
        world: &mut PhysicsWorld,
        model: &RobotModel,
        layout: &Layout,
        index: usize,
        origin: Vector,
        groups: InteractionGroups,
    ) -> Robot {
        let mut colliders = Vec::new();
        let mut add_body = |world: &mut PhysicsWorld, body: &alam_robot::LinkBody, slot: Option<u128>, leg: usize| {
            let rb = RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .user_data(index as u128)
                .additional_mass_properties(mass_properties(&body.inertial, 0.0))
                .build();
            let handle = world.bodies.insert(rb);
            for c in &body.collisions {
                // The foot sphere rides on the calf body with its own slot.
                let slot = match (&c.shape, slot) {
                    (Shape::Sphere { .. }, Some(s)) if s >= SLOT_CALF => Some(SLOT_FOOT + leg as u128),
                    (_, s) => s,
                };
                let Some(slot) = slot else { continue };
                let col = shape_to_collider(&c.shape)
                    .position(iso_to_pose(&c.origin))
                    .density(0.0)
                    .collision_groups(groups)
                    .friction(crate::config::NOMINAL_FRICTION)
                    .user_data(index as u128 * SLOTS + slot)
                    .build();
                let PhysicsWorld { colliders: set, bodies, .. } = world;
                colliders.push(set.insert_with_parent(col, handle, bodies));
            }
            handle
        };
        let trunk = add_body(world, &model.trunk, Some(SLOT_TRUNK), 0);
        let mut bodies = [trunk; NUM_BODIES];
        for (leg, l) in model.legs.iter().enumerate() {
            for k in 0..3 {
                let j = 3 * leg + k;
                // Hips carry no collision shape: they sit inside the trunk's box.
                let slot = [None, Some(SLOT_THIGH + leg as u128), Some(SLOT_CALF + leg as u128)][k];
                bodies[1 + j] = add_body(world, &l.bodies[k], slot, leg);
                let spec = &l.joints[k];
                let to_axis = Rotation::from_rotation_arc(Vector::X, layout.axis[j]);
                let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                    .local_frame1(Pose::from_parts(layout.anchor[j], layout.frame_rot[j] * to_axis))
                    .local_frame2(Pose::from_parts(Vector::ZERO, to_axis))
                    .limits(JointAxis::AngX, [spec.lower, spec.upper])
                    .contacts_enabled(false)
                    .build();
                world.impulse_joints.insert(bodies[layout.parent[j]], bodies[1 + j], joint, true);
            }
        }
        Robot {
            bodies,
            colliders,
            origin,
            params: DomainParams::nominal(),
            q_target: alam_robot::default_joint_pose(),
            torques: [0.0; NUM_JOINTS],
            q_last: alam_robot::default_joint_pose(),
            faulted: false,
        }
    }

    /// A copy of the world's state (see [`WorldSnapshot`]).
    pub fn snapshot(&self) -> WorldSnapshot {
        let w = &self.world;
        // PhysicsWorld is not Clone; its parts are (its pipelines are workspace only).
        let mut world = PhysicsWorld::new();
        world.gravity = w.gravity;
        world.integration_parameters = w.integration_parameters;
        world.islands = w.islands.clone();
        world.broad_phase = w.broad_phase.clone();
        world.narrow_phase = w.narrow_phase.clone();
        world.bodies = w.bodies.clone();
        world.colliders = w.colliders.clone();
        world.impulse_joints = w.impulse_joints.clone();
        world.multibody_joints = w.multibody_joints.clone();
        world.soft_bodies = w.soft_bodies.clone();
        WorldSnapshot { world, robots: self.robots.clone(), kp: self.kp, kd: self.kd }
    }

    /// Puts the world back in the state of `snapshot`, taken from a world built alike (same
    /// model, config and number of robots); the next steps are those the snapshot's world would
    /// have taken.
    pub fn restore(&mut self, snapshot: WorldSnapshot) -> Result<(), String> {
        if snapshot.robots.len() != self.robots.len() {
            return Err(format!("a snapshot of {} robots, the world has {}", snapshot.robots.len(), self.robots.len()));
        }
        let bodies = |robots: &[Robot]| robots.iter().map(|r| r.bodies).collect::<Vec<_>>();
        if bodies(&snapshot.robots) != bodies(&self.robots) || !snapshot.world.colliders.contains(self.ground) {
            return Err("the snapshot's world was built differently".into());
        }
        let WorldSnapshot { mut world, robots, kp, kd } = snapshot;
        // The contact dispatcher is code, not state: serde restores rapier's default one.
        world.narrow_phase.set_query_dispatcher(GroundDispatcher);
        self.world = world;
        self.robots = robots;
        (self.kp, self.kd) = (kp, kd);
        Ok(())
    }

    /// Number of robots (envs) in this world.
    pub fn num_robots(&self) -> usize {
        self.robots.len()
    }

    /// Trunk height at which the lowest foot of pose `q` (level trunk) clears the ground by `clearance`.
    pub fn standing_height(&self, q: &[f32; NUM_JOINTS], clearance: f32) -> f32 {
        let lowest = (0..NUM_LEGS)
            .map(|l| self.layout.kinematics[l].foot_position(leg_joints(q, l)).z)
            .fold(f32::INFINITY, f32::min);
        -lowest + self.layout.foot_radius + clearance
    }

    /// Clamps joint angles into the URDF limits.
    pub fn clamp_to_limits(&self, q: &mut [f32; NUM_JOINTS]) {
        for j in 0..NUM_JOINTS {
            q[j] = q[j].clamp(self.layout.lower[j], self.layout.upper[j]);
        }
    }

    /// Places robot `r`'s trunk at `base` (relative to its origin) and its joints at `q`, at
    /// rest; its PD targets become `q`.
    pub fn set_pose(&mut self, r: usize, base: &Isometry3<f32>, q: &[f32; NUM_JOINTS]) {
        let robot = &mut self.robots[r];
        let base = Isometry3::from_parts(
            nalgebra::Translation3::from(base.translation.vector + to_na(robot.origin)),
            base.rotation,
        );
        let mut poses = [base; NUM_BODIES];
        for l in 0..NUM_LEGS {
            let links = self.layout.kinematics[l].link_poses(leg_joints(q, l));
            for k in 0..3 {
                poses[1 + 3 * l + k] = base * links[k];
            }
        }
        for (h, pose) in robot.bodies.iter().zip(&poses) {
            let rb = &mut self.world.bodies[*h];
            if !rb.is_enabled() {
                rb.set_enabled(true);
            }
            rb.set_position(iso_to_pose(pose), false);
            rb.set_linvel(Vector::ZERO, false);
            rb.set_angvel(Vector::ZERO, false);
            rb.reset_forces(false);
            rb.reset_torques(false);
        }
        robot.q_target = *q;
        robot.q_last = *q;
        robot.torques = [0.0; NUM_JOINTS];
        robot.faulted = false;
    }

    /// Whether rapier found robot `r`'s state non-finite since its last [`Self::set_pose`].
    pub fn faulted(&self, r: usize) -> bool {
        self.robots[r].faulted
    }

    /// Applies robot `r`'s domain parameters: payload on the trunk, friction on its colliders.
    ///
    /// The ground's friction is set to 1 and combined by product, so each robot sees its own μ.
    pub fn set_params(&mut self, r: usize, params: DomainParams) {
        let robot = &mut self.robots[r];
        robot.params = params;
        let mp = mass_properties(&self.layout.trunk_inertial, params.payload);
        self.world.bodies[robot.bodies[0]].set_additional_mass_properties(mp, false);
        for h in &robot.colliders {
            let c = &mut self.world.colliders[*h];
            c.set_friction(params.friction);
            c.set_friction_combine_rule(CoefficientCombineRule::Multiply);
        }
        let g = &mut self.world.colliders[self.ground];
        g.set_friction(1.0);
        g.set_friction_combine_rule(CoefficientCombineRule::Multiply);
    }

    /// Robot `r`'s domain parameters.
    pub fn params(&self, r: usize) -> &DomainParams {
        &self.robots[r].params
    }

    /// Sets robot `r`'s PD targets q_target for the next physics steps.
    pub fn set_targets(&mut self, r: usize, q_target: &[f32; NUM_JOINTS]) {
        self.robots[r].q_target = *q_target;
    }

    /// Sets the PD gains (κP, κD) of every robot.
    pub fn set_gains(&mut self, kp: f32, kd: f32) {
        self.kp = kp;
        self.kd = kd;
    }

    /// Reads robot `r`'s joint positions (unwrapped against the last reading) and velocities.
    fn read_joints(&mut self, r: usize) -> ([f32; NUM_JOINTS], [f32; NUM_JOINTS]) {
        let robot = &mut self.robots[r];
        let l = &self.layout;
        let mut q = [0.0; NUM_JOINTS];
        let mut qd = [0.0; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let p = &self.world.bodies[robot.bodies[l.parent[j]]];
            let c = &self.world.bodies[robot.bodies[1 + j]];
            let rel = (*p.rotation() * l.frame_rot[j]).inverse() * *c.rotation();
            let s = Vector::new(rel.x, rel.y, rel.z).dot(l.axis[j]);
            let angle = 2.0 * s.atan2(rel.w);
            q[j] = robot.q_last[j] + wrap_pi(angle - robot.q_last[j]);
            qd[j] = (c.angvel() - p.angvel()).dot(*c.rotation() * l.axis[j]);
        }
        robot.q_last = q;
        (q, qd)
    }

    /// One physics step of every robot: PD torques from the current state, then rapier integrates dt.
    pub fn step_physics(&mut self) {
        for r in 0..self.robots.len() {
            let (q, qd) = self.read_joints(r);
            let robot = &mut self.robots[r];
            let l = &self.layout;
            let mut body_torque = [Vector::ZERO; NUM_BODIES];
            for j in 0..NUM_JOINTS {
                let pd = self.kp * (robot.q_target[j] - q[j]) - self.kd * qd[j];
                let mut tau = (robot.params.motor_strength[j] * pd).clamp(-l.effort[j], l.effort[j]);
                if !tau.is_finite() {
                    // A NaN target or state: never let it into the shared solver.
                    robot.faulted = true;
                    tau = 0.0;
                }
                robot.torques[j] = tau;
                let world_axis = *self.world.bodies[robot.bodies[1 + j]].rotation() * l.axis[j];
                body_torque[1 + j] += world_axis * tau;
                body_torque[l.parent[j]] -= world_axis * tau;
            }
            for (h, t) in robot.bodies.iter().zip(body_torque) {
                let rb = &mut self.world.bodies[*h];
                rb.reset_torques(false);
                rb.add_torque(t, false);
            }
        }
        self.world.step();
        for h in self.world.quarantine().bodies() {
            if let Some(rb) = self.world.bodies.get(*h) {
                self.robots[rb.user_data as usize].faulted = true;
            }
        }
    }

    /// Fills `out[r]` with robot `r`'s state (see [`RobotState`]); `out` has one slot per robot.
    pub fn read_states(&mut self, out: &mut [RobotState]) {
        assert_eq!(out.len(), self.robots.len(), "one state per robot");
        for (r, s) in out.iter_mut().enumerate() {
            self.read_state_without_contacts(r, s);
        }
        // Contacts: normal impulses summed over the step's substeps; friction from the last substep.
        let inv_dt = 1.0 / self.world.integration_parameters.dt;
        let substeps = self.world.integration_parameters.num_solver_iterations as f32;
        for pair in self.world.narrow_phase.contact_pairs_with(self.ground) {
            let (other, sign) =
                if pair.collider1 == self.ground { (pair.collider2, -1.0) } else { (pair.collider1, 1.0) };
            let data = self.world.colliders[other].user_data;
            let (s, slot) = (&mut out[(data / SLOTS) as usize], data % SLOTS);
            let mut force = Vector::ZERO;
            for m in pair.solver_manifolds() {
                for pt in &m.points {
                    force += (m.data.normal * pt.data.impulse) * inv_dt
                        + pt.data.warmstart_tangent_world * (substeps * inv_dt);
                }
            }
            // Impulses act on collider 1; flip so the force is the ground's push on the robot.
            let force = force * -sign;
            let touching = force.z > CONTACT_FORCE_THRESHOLD;
            match slot {
                SLOT_TRUNK => s.body_contact.trunk |= touching,
                x if x < SLOT_CALF => s.body_contact.thigh[(x - SLOT_THIGH) as usize] |= touching,
                x if x < SLOT_FOOT => s.body_contact.calf[(x - SLOT_CALF) as usize] |= touching,
                x => s.foot_force[(x - SLOT_FOOT) as usize] += to_na(force),
            }
        }
        for s in out.iter_mut() {
            for l in 0..NUM_LEGS {
                s.foot_contact[l] = s.foot_force[l].z > CONTACT_FORCE_THRESHOLD;
            }
            let ground_points = s.foot_pos_world.map(|p| p - Vector3::z() * self.layout.foot_radius);
            s.center_of_pressure = crate::state::center_of_pressure(&ground_points, &s.foot_force, &s.foot_contact);
        }
    }

    /// Robot `r`'s read-out with every contact field cleared (used right after a reset).
    pub fn read_state_without_contacts(&mut self, r: usize, out: &mut RobotState) {
        let (q, qd) = self.read_joints(r);
        let robot = &self.robots[r];
        let l = &self.layout;
        let bodies = &self.world.bodies;
        let trunk = &bodies[robot.bodies[0]];
        let base_pos = trunk.translation();
        let base_rot = *trunk.rotation();
        let inv = base_rot.inverse();
        let v_origin = trunk.velocity_at_point(base_pos);
        out.base_position = to_na(base_pos - robot.origin);
        out.base_orientation = quat_to_na(base_rot);
        out.projected_gravity = to_na(inv * Vector::NEG_Z);
        out.base_lin_vel = to_na(inv * v_origin);
        out.base_ang_vel = to_na(inv * trunk.angvel());
        out.base_lin_vel_world = to_na(v_origin);
        out.q = q;
        out.qd = qd;
        out.torques = robot.torques;
        out.q_target = robot.q_target;

        // From the model rather than rapier's cached mass properties, which lag a reset by a step.
        let mut mass = 0.0;
        let mut com = Vector::ZERO;
        for (i, h) in robot.bodies.iter().enumerate() {
            let m = l.body_mass[i] + if i == 0 { robot.params.payload } else { 0.0 };
            mass += m;
            com += bodies[*h].position().transform_point(l.body_com[i]) * m;
        }
        com /= mass;
        out.total_mass = mass;
        out.com_world = to_na(com - robot.origin);
        out.com_base = to_na(inv * (com - base_pos));

        for leg in 0..NUM_LEGS {
            let calf = &bodies[robot.bodies[3 + 3 * leg]];
            let p = calf.position().transform_point(l.foot_offset[leg]);
            out.foot_pos_world[leg] = to_na(p - robot.origin);
            out.foot_pos_base[leg] = to_na(inv * (p - base_pos));
            out.foot_vel_world[leg] = to_na(calf.velocity_at_point(p));
            out.foot_ang_vel_world[leg] = to_na(calf.angvel());
        }
        out.joint_beyond_soft_limit = std::array::from_fn(|j| q[j] < l.soft_lower[j] || q[j] > l.soft_upper[j]);
        out.foot_force = [Vector3::zeros(); NUM_LEGS];
        out.foot_contact = [false; NUM_LEGS];
        out.center_of_pressure = None;
        out.body_contact = crate::state::BodyContacts::default();
    }

    /// Poses of robot `r`'s trunk and leg links (trunk, then hip, thigh, calf per leg), relative to its origin.
    pub fn body_poses(&self, r: usize) -> [Isometry3<f32>; NUM_BODIES] {
        let robot = &self.robots[r];
        std::array::from_fn(|i| {
            let p = self.world.bodies[robot.bodies[i]].position();
            Isometry3::from_parts(
                nalgebra::Translation3::from(to_na(p.translation - robot.origin)),
                quat_to_na(p.rotation),
            )
        })
    }

    /// Largest separation of any of robot `r`'s impulse joints (parent anchor vs child origin), m.
    pub fn max_joint_drift(&self, r: usize) -> f32 {
        let robot = &self.robots[r];
        (0..NUM_JOINTS)
            .map(|j| {
                let p = self.world.bodies[robot.bodies[self.layout.parent[j]]].position();
                let c = self.world.bodies[robot.bodies[1 + j]].position();
                (p.transform_point(self.layout.anchor[j]) - c.translation).length()
            })
            .fold(0.0, f32::max)
    }

    /// Physics time step, s.
    pub fn dt(&self) -> f32 {
        self.world.integration_parameters.dt
    }

    /// Sets gravity (world frame), m/s².
    pub fn set_gravity(&mut self, g: Vector3<f32>) {
        self.world.gravity = to_glam(&g);
    }

    /// Removes the ground (free-fall checks).
    pub fn remove_ground(&mut self) {
        self.world.remove_collider(self.ground);
    }

    /// Linear velocity of robot `r`'s trunk centre of mass, world frame, m/s.
    pub fn trunk_com_velocity(&self, r: usize) -> Vector3<f32> {
        to_na(self.world.bodies[self.robots[r].bodies[0]].linvel())
    }

    /// Foot-sphere radius, m.
    pub fn foot_radius(&self) -> f32 {
        self.layout.foot_radius
    }
}

/// Uniform in [lo, hi), or `lo` when the range is empty (a fixed value in config).
pub(crate) fn uniform(rng: &mut impl Rng, lo: f32, hi: f32) -> f32 {
    if lo < hi { rng.random_range(lo..hi) } else { lo }
}
