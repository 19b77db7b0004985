//! The ground: a wide flat box for the broad phase, a half-space for contacts.
//!
//! A half-space collider's bounding box is infinite, so the broad phase pairs it with every
//! robot collider and the narrow phase recomputes all 13 of each robot's pairs every physics
//! step, most of them trunks, thighs and calves well above the floor. A box's bounding box
//! lets the broad phase drop those, but parry meets a capsule on a box with GJK and a box on
//! a box by clipping, both slower than the half-space's closed form, and fallen robots lie on
//! the floor with all of their colliders (measured: the box alone was no faster in training).
//! [`GroundDispatcher`] keeps both: the ground collider is the box [`ground_shape`], and
//! contacts against it are computed as against the half-space of its top face.

use rapier3d::parry::query::{
    ClosestPoints, Contact, ContactManifold, ContactManifoldsWorkspace, DefaultQueryDispatcher, NonlinearRigidMotion,
    PersistentQueryDispatcher, QueryDispatcher, ShapeCastHit, ShapeCastOptions, ShapeDistance, ShapeIntersection,
    Unsupported, details::NormalConstraints,
};
use rapier3d::parry::shape::{Cuboid, HalfSpace, Shape};
use rapier3d::prelude::{Pose, Real, SharedShape, Vector};

/// Half the ground box's side, m: far beyond where any robot of a world walks.
const HALF_SIDE: f32 = 1.0e3;
/// Half the ground box's thickness, m (its top face is z = 0).
pub(crate) const HALF_THICKNESS: f32 = 1.0;

/// The ground box (centre it at z = −[`HALF_THICKNESS`]).
pub(crate) fn ground_shape() -> SharedShape {
    SharedShape::cuboid(HALF_SIDE, HALF_SIDE, HALF_THICKNESS)
}

/// Whether `shape` is the ground box.
fn is_ground(shape: &dyn Shape) -> bool {
    shape.as_shape::<Cuboid>().is_some_and(|c| c.half_extents.x >= HALF_SIDE && c.half_extents.y >= HALF_SIDE)
}

/// Parry's default dispatcher, except that contact manifolds against the ground box are the
/// half-space's of its top face (the same contacts for anything above its bottom face).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct GroundDispatcher;

impl<M, C> PersistentQueryDispatcher<M, C> for GroundDispatcher
where
    M: Default + Clone + Send + Sync,
    C: Default + Copy + Send + Sync,
{
    fn contact_manifolds(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: Real,
        manifolds: &mut Vec<ContactManifold<M, C>>,
        workspace: &mut Option<ContactManifoldsWorkspace>,
    ) -> Result<(), Unsupported> {
        let plane = HalfSpace::new(Vector::Z);
        // The half-space's frame is the box's, raised to its top face.
        let lift = Pose::translation(0.0, 0.0, HALF_THICKNESS);
        if is_ground(g1) {
            DefaultQueryDispatcher.contact_manifolds(
                &(lift.inverse() * *pos12),
                &plane,
                g2,
                prediction,
                manifolds,
                workspace,
            )?;
            for m in manifolds.iter_mut() {
                m.points.iter_mut().for_each(|p| p.local_p1.z += HALF_THICKNESS);
            }
            Ok(())
        } else if is_ground(g2) {
            DefaultQueryDispatcher.contact_manifolds(&(*pos12 * lift), g1, &plane, prediction, manifolds, workspace)?;
            for m in manifolds.iter_mut() {
                m.points.iter_mut().for_each(|p| p.local_p2.z += HALF_THICKNESS);
            }
            Ok(())
        } else {
            DefaultQueryDispatcher.contact_manifolds(pos12, g1, g2, prediction, manifolds, workspace)
        }
    }

    fn contact_manifold_convex_convex(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        normal_constraints1: Option<&dyn NormalConstraints>,
        normal_constraints2: Option<&dyn NormalConstraints>,
        prediction: Real,
        manifold: &mut ContactManifold<M, C>,
    ) -> Result<(), Unsupported> {
        DefaultQueryDispatcher.contact_manifold_convex_convex(
            pos12,
            g1,
            g2,
            normal_constraints1,
            normal_constraints2,
            prediction,
            manifold,
        )
    }
}

/// The scene queries (rays, distances, casts) see the box as it is.
impl QueryDispatcher for GroundDispatcher {
    fn intersection_test(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
    ) -> Result<ShapeIntersection, Unsupported> {
        DefaultQueryDispatcher.intersection_test(pos12, g1, g2)
    }

    fn distance(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape) -> Result<ShapeDistance, Unsupported> {
        DefaultQueryDispatcher.distance(pos12, g1, g2)
    }

    fn contact(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: Real,
    ) -> Result<Option<Contact>, Unsupported> {
        DefaultQueryDispatcher.contact(pos12, g1, g2, prediction)
    }

    fn closest_points(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        max_dist: Real,
    ) -> Result<ClosestPoints, Unsupported> {
        DefaultQueryDispatcher.closest_points(pos12, g1, g2, max_dist)
    }

    fn cast_shapes(
        &self,
        pos12: &Pose,
        local_vel12: Vector,
        g1: &dyn Shape,
        g2: &dyn Shape,
        options: ShapeCastOptions,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        DefaultQueryDispatcher.cast_shapes(pos12, local_vel12, g1, g2, options)
    }

    fn cast_shapes_nonlinear(
        &self,
        motion1: &NonlinearRigidMotion,
        g1: &dyn Shape,
        motion2: &NonlinearRigidMotion,
        g2: &dyn Shape,
        start_time: Real,
        end_time: Real,
        stop_at_penetration: bool,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        DefaultQueryDispatcher.cast_shapes_nonlinear(
            motion1,
            g1,
            motion2,
            g2,
            start_time,
            end_time,
            stop_at_penetration,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rapier3d::math::Rotation;

    type Manifolds = Vec<ContactManifold<(), ()>>;

    /// World-frame contacts (point on the ground, point on the shape, depth) of `shape` at
    /// `pose` against the ground box, with the box first or second.
    fn contacts(
        dispatcher: &dyn PersistentQueryDispatcher<(), ()>,
        ground: &dyn Shape,
        ground_pose: Pose,
        shape: &dyn Shape,
        pose: Pose,
        ground_first: bool,
    ) -> Vec<[f32; 7]> {
        let mut manifolds = Manifolds::new();
        let mut workspace = None;
        let result = if ground_first {
            dispatcher.contact_manifolds(
                &(ground_pose.inverse() * pose),
                ground,
                shape,
                0.01,
                &mut manifolds,
                &mut workspace,
            )
        } else {
            dispatcher.contact_manifolds(
                &(pose.inverse() * ground_pose),
                shape,
                ground,
                0.01,
                &mut manifolds,
                &mut workspace,
            )
        };
        result.unwrap();
        manifolds
            .iter()
            .flat_map(|m| m.points.iter())
            .map(|p| {
                let (on_ground, on_shape) =
                    if ground_first { (p.local_p1, p.local_p2) } else { (p.local_p2, p.local_p1) };
                let (a, b) = (ground_pose * on_ground, pose * on_shape);
                [a.x, a.y, a.z, b.x, b.y, b.z, p.dist]
            })
            .collect()
    }

    #[test]
    fn contacts_with_the_ground_box_are_the_half_spaces_of_its_top_face() {
        let shapes: [(&str, SharedShape); 3] = [
            ("ball", SharedShape::ball(0.02)),
            ("capsule", SharedShape::capsule_z(0.1, 0.015)),
            ("box", SharedShape::cuboid(0.19, 0.05, 0.06)),
        ];
        let box_pose = Pose::translation(0.0, 0.0, -HALF_THICKNESS);
        let plane = HalfSpace::new(Vector::Z);
        let mut compared = 0;
        for (name, shape) in &shapes {
            for (i, height) in [-0.01f32, 0.0, 0.004, 0.03, 0.2].into_iter().enumerate() {
                let tilt = Rotation::from_axis_angle(Vector::new(0.3, 1.0, 0.2 * i as f32).normalize(), 0.7);
                let pose = Pose::from_parts(Vector::new(3.0, -2.0, height + 0.05), tilt);
                for ground_first in [true, false] {
                    let got = contacts(&GroundDispatcher, &*ground_shape(), box_pose, &**shape, pose, ground_first);
                    let want = contacts(&DefaultQueryDispatcher, &plane, Pose::IDENTITY, &**shape, pose, ground_first);
                    assert_eq!(got.len(), want.len(), "{name} at {height}: contact count");
                    for (g, w) in got.iter().zip(&want) {
                        for k in 0..7 {
                            assert!((g[k] - w[k]).abs() < 1e-5, "{name} at {height}: {g:?} against {w:?}");
                        }
                        // The ground's point lies on its top face.
                        assert!(g[2].abs() < 1e-5, "{name}: ground point {g:?}");
                    }
                    compared += got.len();
                }
            }
        }
        // Some of the poses touch (the test compares contacts, not only their absence).
        assert!(compared >= 12, "only {compared} contacts compared");
    }
}
