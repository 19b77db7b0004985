//! One env: a rapier world holding the ground and one Go1, stepped under explicit PD torques.
//!
//! Joints are rapier impulse joints (measured ~6× faster than reduced-coordinate multibodies
//! at equal iterations for this robot); the PD torque τ = κP·(q_target − q) − κD·q̇ is applied
//! every physics step as an equal and opposite torque pair about the joint's world axis.

use alam_robot::{LegKinematics, NUM_JOINTS, NUM_LEGS, RobotModel, Shape};
use nalgebra::{Isometry3, Quaternion, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;

use crate::config::{RandomizationConfig, SimConfig};
use crate::state::RobotState;

/// The 14 randomised parameters R of Table 1: payload, friction and 12 motor strengths.
#[derive(Clone, Copy, Debug, PartialEq)]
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
        let mut u = |r: [f32; 2]| if r[0] < r[1] { rng.random_range(r[0]..r[1]) } else { r[0] };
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

/// Collider slots, stored in each collider's user data.
const SLOT_TRUNK: u128 = 0;
const SLOT_THIGH: u128 = 1;
const SLOT_CALF: u128 = 5;
const SLOT_FOOT: u128 = 9;

/// Number of rigid bodies: trunk plus hip, thigh and calf per leg.
pub const NUM_BODIES: usize = 1 + NUM_JOINTS;

/// A foot counts as in contact above this normal force, N (legged_gym's threshold).
pub const CONTACT_FORCE_THRESHOLD: f32 = 1.0;

/// One simulated Go1 on flat ground.
pub struct Go1World {
    world: PhysicsWorld,
    /// Trunk first, then per leg hip, thigh, calf: body `1 + j` is the child of joint `j`.
    bodies: [RigidBodyHandle; NUM_BODIES],
    /// Parent body index of joint j.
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
    ground: ColliderHandle,
    robot_colliders: Vec<ColliderHandle>,
    foot_offset: [Vector; NUM_LEGS],
    foot_radius: f32,
    kinematics: [LegKinematics; NUM_LEGS],
    trunk_inertial: alam_robot::Inertial,
    kp: f32,
    kd: f32,
    params: DomainParams,
    q_target: [f32; NUM_JOINTS],
    torques: [f32; NUM_JOINTS],
    /// Last joint reading, to unwrap angles past ±π (the thigh's range reaches 4.5 rad).
    q_last: [f32; NUM_JOINTS],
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

fn mass_properties(i: &alam_robot::Inertial, extra_mass: f32) -> MassProperties {
    let m = i.inertia;
    let scale = (i.mass + extra_mass) / i.mass;
    let mat = Matrix::from_cols_array(&[
        m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)], m[(0, 2)], m[(1, 2)], m[(2, 2)],
    ]) * scale;
    MassProperties::with_inertia_matrix(to_glam(&i.com), i.mass + extra_mass, mat)
}

/// Wraps an angle difference into (−π, π].
fn wrap_pi(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    a - TAU * ((a + PI) / TAU).floor()
}

impl Go1World {
    /// Builds a world with the ground plane and the robot standing in its default pose.
    pub fn new(model: &RobotModel, cfg: &SimConfig) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        let ip = &mut world.integration_parameters;
        ip.dt = cfg.dt;
        ip.num_solver_iterations = cfg.solver_iterations;
        ip.warmstart_joints = cfg.warmstart_joints;
        ip.max_ccd_substeps = 0;

        // Robot colliders touch only the ground (group 2); the ground touches the robot (group 1).
        let robot_groups = InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);
        let ground_groups = InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
        let ground = world.colliders.insert(
            ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
                .collision_groups(ground_groups)
                .friction(crate::config::NOMINAL_FRICTION),
        );

        let mut robot_colliders = Vec::new();
        let add_body = |world: &mut PhysicsWorld, inertial: &alam_robot::Inertial| {
            let rb = RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .additional_mass_properties(mass_properties(inertial, 0.0))
                .build();
            world.bodies.insert(rb)
        };
        let mut add_collider = |world: &mut PhysicsWorld, body, c: &alam_robot::CollisionShape, slot: u128| {
            let col = shape_to_collider(&c.shape)
                .position(iso_to_pose(&c.origin))
                .density(0.0)
                .collision_groups(robot_groups)
                .friction(crate::config::NOMINAL_FRICTION)
                .user_data(slot)
                .build();
            let PhysicsWorld { colliders, bodies, .. } = world;
            robot_colliders.push(colliders.insert_with_parent(col, body, bodies));
        };

        let trunk = add_body(&mut world, &model.trunk.inertial);
        for c in &model.trunk.collisions {
            add_collider(&mut world, trunk, c, SLOT_TRUNK);
        }
        let mut bodies = [trunk; NUM_BODIES];
        let mut parent = [0; NUM_JOINTS];
        let mut axis = [Vector::X; NUM_JOINTS];
        let mut frame_rot = [Rotation::IDENTITY; NUM_JOINTS];
        let mut anchor = [Vector::ZERO; NUM_JOINTS];
        let mut effort = [0.0; NUM_JOINTS];
        let mut lower = [0.0; NUM_JOINTS];
        let mut upper = [0.0; NUM_JOINTS];
        let mut soft_lower = [0.0; NUM_JOINTS];
        let mut soft_upper = [0.0; NUM_JOINTS];
        let mut foot_offset = [Vector::ZERO; NUM_LEGS];
        let mut foot_radius = 0.02;
        for (l, leg) in model.legs.iter().enumerate() {
            for k in 0..3 {
                let j = 3 * l + k;
                let b = add_body(&mut world, &leg.bodies[k].inertial);
                bodies[1 + j] = b;
                parent[j] = if k == 0 { 0 } else { j }; // body index of the previous link
                let spec = &leg.joints[k];
                axis[j] = to_glam(&spec.axis);
                frame_rot[j] = quat_to_glam(&spec.origin.rotation);
                anchor[j] = to_glam(&spec.origin.translation.vector);
                effort[j] = spec.effort;
                lower[j] = spec.lower;
                upper[j] = spec.upper;
                let mid = 0.5 * (spec.lower + spec.upper);
                let half = 0.5 * (spec.upper - spec.lower) * cfg.soft_joint_limit;
                soft_lower[j] = mid - half;
                soft_upper[j] = mid + half;
                let slot = match k {
                    0 => None,
                    1 => Some(SLOT_THIGH + l as u128),
                    _ => Some(SLOT_CALF + l as u128),
                };
                for c in &leg.bodies[k].collisions {
                    let is_foot = matches!(c.shape, Shape::Sphere { .. }) && k == 2;
                    let slot = if is_foot { Some(SLOT_FOOT + l as u128) } else { slot };
                    if let Some(slot) = slot {
                        add_collider(&mut world, b, c, slot);
                    }
                }
                let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                    .local_frame1(Pose::from_parts(
                        to_glam(&spec.origin.translation.vector),
                        frame_rot[j] * Rotation::from_rotation_arc(Vector::X, axis[j]),
                    ))
                    .local_frame2(Pose::from_parts(Vector::ZERO, Rotation::from_rotation_arc(Vector::X, axis[j])))
                    .limits(JointAxis::AngX, [spec.lower, spec.upper])
                    .contacts_enabled(false)
                    .build();
                world.impulse_joints.insert(bodies[parent[j]], b, joint, true);
            }
            foot_offset[l] = to_glam(&leg.foot_offset);
            foot_radius = leg.foot_radius;
        }
        let kinematics = std::array::from_fn(|l| LegKinematics::new(model, l));
        let mut w = Self {
            world,
            bodies,
            parent,
            axis,
            frame_rot,
            anchor,
            effort,
            lower,
            upper,
            soft_lower,
            soft_upper,
            ground,
            robot_colliders,
            foot_offset,
            foot_radius,
            kinematics,
            trunk_inertial: model.trunk.inertial.clone(),
            kp: cfg.kp,
            kd: cfg.kd,
            params: DomainParams::nominal(),
            q_target: alam_robot::default_joint_pose(),
            torques: [0.0; NUM_JOINTS],
            q_last: [0.0; NUM_JOINTS],
        };
        let q0 = alam_robot::default_joint_pose();
        let h = w.standing_height(&q0, 0.0);
        w.set_pose(&Isometry3::translation(0.0, 0.0, h), &q0);
        w
    }

    /// Trunk height at which the lowest foot of pose `q` (level trunk) clears the ground by `clearance`.
    pub fn standing_height(&self, q: &[f32; NUM_JOINTS], clearance: f32) -> f32 {
        let lowest = (0..NUM_LEGS)
            .map(|l| self.kinematics[l].foot_position([q[3 * l], q[3 * l + 1], q[3 * l + 2]]).z)
            .fold(f32::INFINITY, f32::min);
        -lowest + self.foot_radius + clearance
    }

    /// Clamps joint angles into the URDF limits.
    pub fn clamp_to_limits(&self, q: &mut [f32; NUM_JOINTS]) {
        for j in 0..NUM_JOINTS {
            q[j] = q[j].clamp(self.lower[j], self.upper[j]);
        }
    }

    /// Places the trunk at `base` and the joints at `q`, at rest; PD targets become `q`.
    pub fn set_pose(&mut self, base: &Isometry3<f32>, q: &[f32; NUM_JOINTS]) {
        let mut poses = [*base; NUM_BODIES];
        for l in 0..NUM_LEGS {
            let links = self.kinematics[l].link_poses([q[3 * l], q[3 * l + 1], q[3 * l + 2]]);
            for k in 0..3 {
                poses[1 + 3 * l + k] = base * links[k];
            }
        }
        for (h, pose) in self.bodies.iter().zip(&poses) {
            let rb = &mut self.world.bodies[*h];
            rb.set_position(iso_to_pose(pose), false);
            rb.set_linvel(Vector::ZERO, false);
            rb.set_angvel(Vector::ZERO, false);
            rb.reset_forces(false);
            rb.reset_torques(false);
        }
        self.q_target = *q;
        self.q_last = *q;
        self.torques = [0.0; NUM_JOINTS];
    }

    /// Applies domain parameters: payload on the trunk, friction on every robot collider and the ground.
    pub fn set_params(&mut self, params: DomainParams) {
        self.params = params;
        let mp = mass_properties(&self.trunk_inertial, params.payload);
        self.world.bodies[self.bodies[0]].set_additional_mass_properties(mp, false);
        for h in self.robot_colliders.iter().chain(std::iter::once(&self.ground)) {
            self.world.colliders[*h].set_friction(params.friction);
        }
    }

    /// The domain parameters in force.
    pub fn params(&self) -> &DomainParams {
        &self.params
    }

    /// Sets the PD targets q_target for the next physics steps.
    pub fn set_targets(&mut self, q_target: &[f32; NUM_JOINTS]) {
        self.q_target = *q_target;
    }

    /// Sets the PD gains (κP, κD).
    pub fn set_gains(&mut self, kp: f32, kd: f32) {
        self.kp = kp;
        self.kd = kd;
    }

    /// Reads joint positions (unwrapped against the last reading) and velocities.
    fn read_joints(&mut self) -> ([f32; NUM_JOINTS], [f32; NUM_JOINTS]) {
        let mut q = [0.0; NUM_JOINTS];
        let mut qd = [0.0; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let p = &self.world.bodies[self.bodies[self.parent[j]]];
            let c = &self.world.bodies[self.bodies[1 + j]];
            let rel = (*p.rotation() * self.frame_rot[j]).inverse() * *c.rotation();
            let s = Vector::new(rel.x, rel.y, rel.z).dot(self.axis[j]);
            let angle = 2.0 * s.atan2(rel.w);
            q[j] = self.q_last[j] + wrap_pi(angle - self.q_last[j]);
            let world_axis = *c.rotation() * self.axis[j];
            qd[j] = (c.angvel() - p.angvel()).dot(world_axis);
        }
        self.q_last = q;
        (q, qd)
    }

    /// One physics step: PD torques from the current state, then rapier integrates dt.
    pub fn step_physics(&mut self) {
        let (q, qd) = self.read_joints();
        let mut body_torque = [Vector::ZERO; NUM_BODIES];
        for j in 0..NUM_JOINTS {
            let tau = self.params.motor_strength[j] * (self.kp * (self.q_target[j] - q[j]) - self.kd * qd[j]);
            let tau = tau.clamp(-self.effort[j], self.effort[j]);
            self.torques[j] = tau;
            let world_axis = *self.world.bodies[self.bodies[1 + j]].rotation() * self.axis[j];
            body_torque[1 + j] += world_axis * tau;
            body_torque[self.parent[j]] -= world_axis * tau;
        }
        for (h, t) in self.bodies.iter().zip(body_torque) {
            let rb = &mut self.world.bodies[*h];
            rb.reset_torques(false);
            rb.add_torque(t, false);
        }
        self.world.step();
    }

    /// Fills `out` with the current state (see [`RobotState`]).
    pub fn read_state(&mut self, out: &mut RobotState) {
        let (q, qd) = self.read_joints();
        let bodies = &self.world.bodies;
        let trunk = &bodies[self.bodies[0]];
        let base_pos = trunk.translation();
        let base_rot = *trunk.rotation();
        let inv = base_rot.inverse();
        let v_origin = trunk.velocity_at_point(base_pos);
        out.base_position = to_na(base_pos);
        out.base_orientation = quat_to_na(base_rot);
        out.projected_gravity = to_na(inv * Vector::NEG_Z);
        out.base_lin_vel = to_na(inv * v_origin);
        out.base_ang_vel = to_na(inv * trunk.angvel());
        out.base_lin_vel_world = to_na(v_origin);
        out.q = q;
        out.qd = qd;
        out.torques = self.torques;
        out.q_target = self.q_target;

        let mut mass = 0.0;
        let mut com = Vector::ZERO;
        for h in &self.bodies {
            let rb = &bodies[*h];
            mass += rb.mass();
            com += rb.center_of_mass() * rb.mass();
        }
        com /= mass;
        out.total_mass = mass;
        out.com_world = to_na(com);
        out.com_base = to_na(inv * (com - base_pos));

        for l in 0..NUM_LEGS {
            let calf = &bodies[self.bodies[3 + 3 * l]];
            let p = calf.position().transform_point(self.foot_offset[l]);
            out.foot_pos_world[l] = to_na(p);
            out.foot_pos_base[l] = to_na(inv * (p - base_pos));
            out.foot_vel_world[l] = to_na(calf.velocity_at_point(p));
            out.foot_ang_vel_world[l] = to_na(calf.angvel());
        }

        // Contacts: normal impulses summed over the step's substeps; friction from the last substep.
        let inv_dt = 1.0 / self.world.integration_parameters.dt;
        let substeps = self.world.integration_parameters.num_solver_iterations as f32;
        let mut foot_force = [Vector::ZERO; NUM_LEGS];
        let mut body_contact = crate::state::BodyContacts::default();
        for pair in self.world.narrow_phase.contact_pairs_with(self.ground) {
            let (other, sign) =
                if pair.collider1 == self.ground { (pair.collider2, -1.0) } else { (pair.collider1, 1.0) };
            let slot = self.world.colliders[other].user_data;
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
                SLOT_TRUNK => body_contact.trunk |= touching,
                s if (SLOT_THIGH..SLOT_CALF).contains(&s) => body_contact.thigh[(s - SLOT_THIGH) as usize] |= touching,
                s if (SLOT_CALF..SLOT_FOOT).contains(&s) => body_contact.calf[(s - SLOT_CALF) as usize] |= touching,
                s => foot_force[(s - SLOT_FOOT) as usize] += force,
            }
        }
        let mut cop = Vector::ZERO;
        let mut fz = 0.0;
        for l in 0..NUM_LEGS {
            out.foot_force[l] = to_na(foot_force[l]);
            out.foot_contact[l] = foot_force[l].z > CONTACT_FORCE_THRESHOLD;
            if out.foot_contact[l] {
                let ground_point = to_glam(&out.foot_pos_world[l]) - Vector::Z * self.foot_radius;
                cop += ground_point * foot_force[l].z;
                fz += foot_force[l].z;
            }
        }
        out.center_of_pressure = (fz > 0.0).then(|| to_na(cop / fz));
        out.body_contact = body_contact;
        out.joint_limit_violations =
            (0..NUM_JOINTS).filter(|&j| q[j] < self.soft_lower[j] || q[j] > self.soft_upper[j]).count() as u32;
    }

    /// World poses of the trunk and every leg link (trunk, then hip, thigh, calf per leg).
    pub fn body_poses(&self) -> [Isometry3<f32>; NUM_BODIES] {
        std::array::from_fn(|i| {
            let p = self.world.bodies[self.bodies[i]].position();
            Isometry3::from_parts(nalgebra::Translation3::from(to_na(p.translation)), quat_to_na(p.rotation))
        })
    }

    /// Largest separation of any impulse joint (parent anchor vs child origin), m.
    pub fn max_joint_drift(&self) -> f32 {
        (0..NUM_JOINTS)
            .map(|j| {
                let p = self.world.bodies[self.bodies[self.parent[j]]].position();
                let c = self.world.bodies[self.bodies[1 + j]].position();
                (p.transform_point(self.anchor[j]) - c.translation).length()
            })
            .fold(0.0, f32::max)
    }

    /// Physics time step, s.
    pub fn dt(&self) -> f32 {
        self.world.integration_parameters.dt
    }

    /// Sets gravity (world frame), m/s² (tests use zero or free fall).
    pub fn set_gravity(&mut self, g: Vector3<f32>) {
        self.world.gravity = to_glam(&g);
    }

    /// Removes the ground (free-fall checks).
    pub fn remove_ground(&mut self) {
        self.world.remove_collider(self.ground);
    }

    /// Acceleration-free read of the trunk's centre-of-mass linear velocity, world frame.
    pub fn trunk_com_velocity(&self) -> Vector3<f32> {
        to_na(self.world.bodies[self.bodies[0]].linvel())
    }

    /// Foot-sphere radius, m.
    pub fn foot_radius(&self) -> f32 {
        self.foot_radius
    }
}

/// Draws a random unit-interval sample (helper for resets).
pub(crate) fn uniform(rng: &mut impl Rng, lo: f32, hi: f32) -> f32 {
    if lo < hi { rng.random_range(lo..hi) } else { lo }
}
