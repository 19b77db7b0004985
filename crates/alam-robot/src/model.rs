//! URDF → [`RobotModel`]: the trunk and four legs, fixed links merged into their parents.

use std::collections::HashMap;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::{LEG_NAMES, NUM_LEGS};

/// Why a URDF could not become a Go1 model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The text is not valid URDF XML.
    #[error("malformed URDF: {0}")]
    Parse(String),
    /// A link the controller needs is absent.
    #[error("URDF has no link named `{0}` (alam needs trunk, and per leg FR/FL/RR/RL: _hip, _thigh, _calf, _foot)")]
    MissingLink(String),
    /// A joint the controller needs is absent.
    #[error("URDF has no joint named `{0}` (alam needs per leg FR/FL/RR/RL: _hip_joint, _thigh_joint, _calf_joint)")]
    MissingJoint(String),
    /// A joint exists but does not connect the links alam expects or has the wrong type.
    #[error("URDF joint `{name}`: {problem}")]
    BadJoint {
        /// The joint's name.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A link's inertial or collision data is unusable.
    #[error("URDF link `{name}`: {problem}")]
    BadLink {
        /// The link's name.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// Mass, centre of mass and inertia tensor of a rigid body, in its link frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Inertial {
    /// Mass in kg.
    pub mass: f32,
    /// Centre of mass in the link frame, m.
    pub com: Vector3<f32>,
    /// Inertia tensor about the CoM, axes of the link frame, kg·m².
    pub inertia: Matrix3<f32>,
}

impl Inertial {
    /// Combines `other`, given in a frame placed at `pose` in this body's frame.
    fn absorb(&mut self, other: &Inertial, pose: &Isometry3<f32>) {
        let m = self.mass + other.mass;
        if m <= 0.0 {
            return;
        }
        let rot = pose.rotation.to_rotation_matrix();
        let other_com = pose * nalgebra::Point3::from(other.com);
        let com = (self.com * self.mass + other_com.coords * other.mass) / m;
        let shift = |i: &Matrix3<f32>, mass: f32, c: Vector3<f32>| {
            let d = c - com;
            i + mass * (Matrix3::identity() * d.dot(&d) - d * d.transpose())
        };
        let other_i = rot.matrix() * other.inertia * rot.matrix().transpose();
        self.inertia = shift(&self.inertia, self.mass, self.com) + shift(&other_i, other.mass, other_com.coords);
        self.com = com;
        self.mass = m;
    }
}

/// A collision primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Box.
    Cuboid {
        /// Half the box's size along each axis, m.
        half_extents: Vector3<f32>,
    },
    /// Sphere.
    Sphere {
        /// Radius, m.
        radius: f32,
    },
    /// Capsule along the local z axis.
    Capsule {
        /// Radius, m.
        radius: f32,
        /// Half the length of the cylinder part, m.
        half_length: f32,
    },
}

/// A collision primitive placed in a link frame.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionShape {
    /// Pose of the primitive in the link frame.
    pub origin: Isometry3<f32>,
    /// The primitive.
    pub shape: Shape,
}

/// A rigid body of the model: a URDF link with its fixed children merged in.
#[derive(Clone, Debug)]
pub struct LinkBody {
    /// URDF link name.
    pub name: String,
    /// Merged inertial properties.
    pub inertial: Inertial,
    /// Collision primitives in this body's frame.
    pub collisions: Vec<CollisionShape>,
}

/// A revolute joint between two bodies.
#[derive(Clone, Debug)]
pub struct JointSpec {
    /// URDF joint name.
    pub name: String,
    /// Child frame in the parent frame at q = 0.
    pub origin: Isometry3<f32>,
    /// Rotation axis in the child (and, at q = 0, parent) frame.
    pub axis: Unit<Vector3<f32>>,
    /// Lower position limit, rad.
    pub lower: f32,
    /// Upper position limit, rad.
    pub upper: f32,
    /// Torque limit, N·m.
    pub effort: f32,
    /// Velocity limit, rad/s.
    pub velocity: f32,
}

impl JointSpec {
    /// Child frame in the parent frame at joint angle `q`.
    pub fn transform(&self, q: f32) -> Isometry3<f32> {
        self.origin * UnitQuaternion::from_axis_angle(&self.axis, q)
    }
}

/// One leg: hip, thigh and calf bodies, their joints, and the foot on the calf.
#[derive(Clone, Debug)]
pub struct Leg {
    /// Leg name (FR, FL, RR, RL).
    pub name: &'static str,
    /// Hip, thigh and calf bodies (the foot is merged into the calf).
    pub bodies: [LinkBody; 3],
    /// Hip (trunk→hip), thigh (hip→thigh), calf (thigh→calf) joints.
    pub joints: [JointSpec; 3],
    /// Foot-sphere centre in the calf frame.
    pub foot_offset: Vector3<f32>,
    /// Foot-sphere radius.
    pub foot_radius: f32,
}

/// The Go1: trunk plus four legs in the paper's order.
#[derive(Clone, Debug)]
pub struct RobotModel {
    /// The floating base.
    pub trunk: LinkBody,
    /// Legs FR, FL, RR, RL.
    pub legs: [Leg; NUM_LEGS],
}

fn vec3(v: &urdf_rs::Vec3) -> Vector3<f32> {
    Vector3::new(v.0[0] as f32, v.0[1] as f32, v.0[2] as f32)
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f32> {
    let t = vec3(&p.xyz);
    let r = vec3(&p.rpy);
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_euler_angles(r.x, r.y, r.z))
}

fn bad_link(name: &str, problem: impl Into<String>) -> ModelError {
    ModelError::BadLink { name: name.to_string(), problem: problem.into() }
}

fn link_inertial(link: &urdf_rs::Link) -> Result<Inertial, ModelError> {
    let i = &link.inertial;
    let mass = i.mass.value as f32;
    if !mass.is_finite() || mass < 0.0 {
        return Err(bad_link(&link.name, format!("mass must be finite and ≥ 0, got {mass}")));
    }
    let t = &i.inertia;
    let m = Matrix3::new(
        t.ixx as f32,
        t.ixy as f32,
        t.ixz as f32, //
        t.ixy as f32,
        t.iyy as f32,
        t.iyz as f32, //
        t.ixz as f32,
        t.iyz as f32,
        t.izz as f32,
    );
    if m.iter().any(|x| !x.is_finite()) {
        return Err(bad_link(&link.name, "inertia must be finite"));
    }
    let frame = pose(&i.origin);
    let rot = frame.rotation.to_rotation_matrix();
    Ok(Inertial { mass, com: frame.translation.vector, inertia: rot.matrix() * m * rot.matrix().transpose() })
}

fn link_collisions(link: &urdf_rs::Link) -> Result<Vec<CollisionShape>, ModelError> {
    link.collision
        .iter()
        .map(|c| {
            let shape = match &c.geometry {
                urdf_rs::Geometry::Box { size } => Shape::Cuboid { half_extents: vec3(size) * 0.5 },
                urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius as f32 },
                urdf_rs::Geometry::Capsule { radius, length } => {
                    Shape::Capsule { radius: *radius as f32, half_length: *length as f32 * 0.5 }
                }
                urdf_rs::Geometry::Cylinder { radius, length } => {
                    // A capsule of the same radius whose caps stay within the cylinder's length.
                    let (r, l) = (*radius as f32, *length as f32);
                    Shape::Capsule { radius: r, half_length: (l * 0.5 - r).max(0.0) }
                }
                urdf_rs::Geometry::Mesh { filename, .. } => {
                    return Err(bad_link(
                        &link.name,
                        format!("mesh collision `{filename}` is not supported; use box, sphere, capsule or cylinder"),
                    ));
                }
            };
            Ok(CollisionShape { origin: pose(&c.origin), shape })
        })
        .collect()
}

impl RobotModel {
    /// Parses a URDF document into the Go1 model.
    pub fn from_urdf_str(text: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        let links: HashMap<&str, &urdf_rs::Link> = robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        let joints: HashMap<&str, &urdf_rs::Joint> = robot.joints.iter().map(|j| (j.name.as_str(), j)).collect();

        let body = |name: &str| -> Result<LinkBody, ModelError> {
            let link = links.get(name).ok_or_else(|| ModelError::MissingLink(name.to_string()))?;
            Ok(LinkBody { name: name.to_string(), inertial: link_inertial(link)?, collisions: link_collisions(link)? })
        };
        let joint = |name: &str, parent: &str, child: &str| -> Result<JointSpec, ModelError> {
            let j = joints.get(name).ok_or_else(|| ModelError::MissingJoint(name.to_string()))?;
            let bad = |problem: String| ModelError::BadJoint { name: name.to_string(), problem };
            if j.joint_type != urdf_rs::JointType::Revolute {
                return Err(bad(format!("must be revolute, is {:?}", j.joint_type)));
            }
            if j.parent.link != parent || j.child.link != child {
                return Err(bad(format!(
                    "must connect `{parent}` → `{child}`, connects `{}` → `{}`",
                    j.parent.link, j.child.link
                )));
            }
            let axis = Vector3::new(j.axis.xyz.0[0] as f32, j.axis.xyz.0[1] as f32, j.axis.xyz.0[2] as f32);
            let axis = Unit::try_new(axis, 1e-6).ok_or_else(|| bad("axis must be non-zero".into()))?;
            let l = &j.limit;
            let (lower, upper, effort, velocity) = (l.lower as f32, l.upper as f32, l.effort as f32, l.velocity as f32);
            let valid = lower < upper && effort > 0.0 && velocity > 0.0; // false for NaN too
            if !valid {
                return Err(bad(format!(
                    "limit needs lower < upper and effort, velocity > 0; got lower {lower}, upper {upper}, effort {effort}, velocity {velocity}"
                )));
            }
            Ok(JointSpec { name: name.to_string(), origin: pose(&j.origin), axis, lower, upper, effort, velocity })
        };

        let mut trunk = body("trunk")?;
        merge_fixed_children(&mut trunk, &robot, &links)?;
        let mut legs = Vec::with_capacity(NUM_LEGS);
        for name in LEG_NAMES {
            let (hip, thigh, calf, foot) =
                (format!("{name}_hip"), format!("{name}_thigh"), format!("{name}_calf"), format!("{name}_foot"));
            let joints = [
                joint(&format!("{name}_hip_joint"), "trunk", &hip)?,
                joint(&format!("{name}_thigh_joint"), &hip, &thigh)?,
                joint(&format!("{name}_calf_joint"), &thigh, &calf)?,
            ];
            let foot_joint = robot
                .joints
                .iter()
                .find(|j| j.child.link == foot)
                .ok_or_else(|| ModelError::MissingLink(foot.clone()))?;
            if foot_joint.parent.link != calf || foot_joint.joint_type != urdf_rs::JointType::Fixed {
                return Err(ModelError::BadJoint {
                    name: foot_joint.name.clone(),
                    problem: format!("must be a fixed joint `{calf}` → `{foot}`"),
                });
            }
            let foot_link = links.get(foot.as_str()).ok_or_else(|| ModelError::MissingLink(foot.clone()))?;
            let foot_radius = foot_link
                .collision
                .iter()
                .find_map(|c| match c.geometry {
                    urdf_rs::Geometry::Sphere { radius } => Some(radius as f32),
                    _ => None,
                })
                .ok_or_else(|| bad_link(&foot, "needs a sphere collision (the foot)"))?;
            let foot_pose = pose(&foot_joint.origin);
            let mut bodies = [body(&hip)?, body(&thigh)?, body(&calf)?];
            for b in &mut bodies {
                merge_fixed_children(b, &robot, &links)?;
            }
            let foot_offset = foot_pose.translation.vector;
            legs.push(Leg { name, bodies, joints, foot_offset, foot_radius });
        }
        let legs: [Leg; NUM_LEGS] = legs.try_into().expect("four legs");
        Ok(Self { trunk, legs })
    }

    /// The Go1 embedded in the binary (`assets/go1.urdf`).
    pub fn go1() -> Self {
        Self::from_urdf_str(crate::GO1_URDF).expect("the embedded Go1 URDF is valid")
    }

    /// Total mass of all bodies, kg.
    pub fn total_mass(&self) -> f32 {
        self.trunk.inertial.mass + self.legs.iter().flat_map(|l| l.bodies.iter()).map(|b| b.inertial.mass).sum::<f32>()
    }

    /// Joint `j` (0..12, leg order) of the model.
    pub fn joint(&self, j: usize) -> &JointSpec {
        &self.legs[j / 3].joints[j % 3]
    }
}

/// Merges every link attached to `body` by a fixed joint (recursively) into it.
fn merge_fixed_children(
    body: &mut LinkBody,
    robot: &urdf_rs::Robot,
    links: &HashMap<&str, &urdf_rs::Link>,
) -> Result<(), ModelError> {
    let mut stack = vec![(body.name.clone(), Isometry3::identity())];
    while let Some((parent, parent_pose)) = stack.pop() {
        for j in robot.joints.iter().filter(|j| j.parent.link == parent && j.joint_type == urdf_rs::JointType::Fixed) {
            let child =
                links.get(j.child.link.as_str()).ok_or_else(|| ModelError::MissingLink(j.child.link.clone()))?;
            let child_pose = parent_pose * pose(&j.origin);
            let inertial = link_inertial(child)?;
            body.inertial.absorb(&inertial, &child_pose);
            for mut c in link_collisions(child)? {
                c.origin = child_pose * c.origin;
                body.collisions.push(c);
            }
            stack.push((child.name.clone(), child_pose));
        }
    }
    if body.inertial.mass <= 0.0 {
        return Err(bad_link(&body.name, "a moving body needs a mass > 0"));
    }
    Ok(())
}
