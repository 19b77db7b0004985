//! Balance geometry of the paper: centroid of feet, gravitational moment, locomotion feet
//! polygon, the reachability sphere and its projected goal (§3.2.1, §3.2.2, §3.3).

use alam_robot::{LegKinematics, NUM_LEGS};
use nalgebra::{UnitQuaternion, Vector2, Vector3};

/// Leg states ℓ (Table 1): `true` for a locomotion leg, `false` for the manipulation leg.
pub type LegStates = [bool; NUM_LEGS];

/// Velocity of the centroid of locomotion feet in the base frame (Table 1's v_cof).
pub fn cof_velocity(
    foot_vel_world: &[Vector3<f32>; NUM_LEGS],
    base_orientation: &UnitQuaternion<f32>,
    legs: &LegStates,
) -> Vector3<f32> {
    let n = legs.iter().filter(|&&l| l).count().max(1) as f32;
    let v: Vector3<f32> = (0..NUM_LEGS).filter(|&l| legs[l]).map(|l| foot_vel_world[l]).sum::<Vector3<f32>>() / n;
    base_orientation.inverse() * v
}

/// Centroid of locomotion feet (§3.2.1): the mean xy of the feet whose leg state is 1.
///
/// Returns None when no leg is a locomotion leg (the paper always has at least three).
pub fn centroid_of_feet(feet: &[Vector3<f32>; NUM_LEGS], legs: &LegStates) -> Option<Vector2<f32>> {
    let n = legs.iter().filter(|&&l| l).count();
    (n > 0).then(|| feet.iter().zip(legs).filter(|(_, l)| **l).map(|(f, _)| f.xy()).sum::<Vector2<f32>>() / n as f32)
}

/// Magnitude of the gravitational moment |M_g| = |r × F_g| about a ground pivot (§3.2.1).
///
/// r runs from the pivot to the whole-body CoM. We take F_g as the robot's weight m·g, not g
/// alone: with σ_g = 10 the reward exp(−|M_g|/σ_g) then falls to 1/e at a CoM offset of
/// 10 / (12.7 kg · 9.81 m/s²) ≈ 8 cm, the scale of a Go1's three-leg support triangle. With g
/// alone it would take ≈ 1 m, wider than the robot, and the reward could not tell a balanced
/// stance from a falling one. Gravity is along −z, so only r's horizontal part matters.
pub fn gravitational_moment(pivot: Vector2<f32>, com: Vector3<f32>, mass: f32, gravity: f32) -> Vector3<f32> {
    let r = Vector3::new(com.x - pivot.x, com.y - pivot.y, com.z);
    let weight = Vector3::new(0.0, 0.0, -mass * gravity);
    r.cross(&weight)
}

/// Convex hull of points in counter-clockwise order (Andrew's monotone chain), into `out`.
///
/// Returns the number of hull vertices written (collinear points are dropped).
pub fn convex_hull(points: &[Vector2<f32>], out: &mut [Vector2<f32>; NUM_LEGS]) -> usize {
    let mut pts = [Vector2::zeros(); NUM_LEGS];
    let n = points.len().min(NUM_LEGS);
    pts[..n].copy_from_slice(&points[..n]);
    pts[..n].sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: Vector2<f32>, a: Vector2<f32>, b: Vector2<f32>| (a - o).perp(&(b - o));
    let mut hull = [Vector2::zeros(); 2 * NUM_LEGS];
    let mut k = 0;
    for &p in &pts[..n] {
        while k >= 2 && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
            k -= 1;
        }
        hull[k] = p;
        k += 1;
    }
    let lower = k + 1;
    for &p in pts[..n].iter().rev().skip(1) {
        while k >= lower && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
            k -= 1;
        }
        hull[k] = p;
        k += 1;
    }
    let m = if n <= 1 { n } else { k - 1 };
    out[..m].copy_from_slice(&hull[..m]);
    m
}

/// The triangle CoF–edge of the locomotion feet polygon with the smallest height from the CoF
/// to its edge (§3.2.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmallestTriangle {
    /// Area A of that triangle, m².
    pub area: f32,
    /// Its height: the CoF's distance to the nearest polygon edge, m.
    pub height: f32,
    /// Index of the edge (from hull vertex `edge` to `edge + 1`).
    pub edge: usize,
}

/// Projects the locomotion feet, builds their convex polygon (a triangle for three legs, a
/// quadrilateral for four), joins the CoF to each edge and returns the triangle of smallest
/// height. None if fewer than three feet span a polygon.
pub fn smallest_height_triangle(feet: &[Vector3<f32>; NUM_LEGS], legs: &LegStates) -> Option<SmallestTriangle> {
    let cof = centroid_of_feet(feet, legs)?;
    let mut pts = [Vector2::zeros(); NUM_LEGS];
    let mut n = 0;
    for (f, &l) in feet.iter().zip(legs) {
        if l {
            pts[n] = f.xy();
            n += 1;
        }
    }
    let mut hull = [Vector2::zeros(); NUM_LEGS];
    let m = convex_hull(&pts[..n], &mut hull);
    if m < 3 {
        return None;
    }
    let mut best: Option<SmallestTriangle> = None;
    for i in 0..m {
        let (a, b) = (hull[i], hull[(i + 1) % m]);
        let base = (b - a).norm();
        if base <= 0.0 {
            continue;
        }
        let area = 0.5 * (a - cof).perp(&(b - cof)).abs();
        let height = 2.0 * area / base;
        if best.is_none_or(|t| height < t.height) {
            best = Some(SmallestTriangle { area, height, edge: i });
        }
    }
    best
}

/// Signed distances from `p` to each edge line of a counter-clockwise polygon (positive inside).
pub fn edge_distances(polygon: &[Vector2<f32>], p: Vector2<f32>, out: &mut [f32; NUM_LEGS]) -> usize {
    let m = polygon.len();
    for i in 0..m {
        let (a, b) = (polygon[i], polygon[(i + 1) % m]);
        let e = b - a;
        out[i] = e.perp(&(p - a)) / e.norm().max(1e-9);
    }
    m
}

/// The reachability map of §3.3: a sphere about the manipulation leg's hip joint whose radius
/// is the leg's maximum extension.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReachSphere {
    /// Hip joint position, base frame.
    pub center: Vector3<f32>,
    /// Maximum extension of the leg, m.
    pub radius: f32,
}

impl ReachSphere {
    /// Leg `kin`'s sphere: about its hip, `fraction` of its straight-leg reach
    /// (`task.reach_sphere_fraction`; 1 is the paper's).
    pub fn of_leg(kin: &LegKinematics, fraction: f32) -> Self {
        Self { center: kin.hip_position(), radius: kin.max_reach() * fraction }
    }

    /// The projected goal Ĝ_B: the goal itself inside the sphere, else the point where the
    /// hip→goal ray leaves the sphere.
    pub fn projected_goal(&self, goal: Vector3<f32>) -> Vector3<f32> {
        let d = goal - self.center;
        let r = d.norm();
        if r <= self.radius { goal } else { self.center + d * (self.radius / r) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_a_square_with_an_inner_point_is_the_square_ccw() {
        let pts = [Vector2::new(1.0, 1.0), Vector2::new(0.0, 0.0), Vector2::new(0.5, 0.4), Vector2::new(1.0, 0.0)];
        let mut out = [Vector2::zeros(); 4];
        let n = convex_hull(&pts, &mut out);
        assert_eq!(n, 3);
        // Counter-clockwise: positive signed area.
        let area: f32 = (0..n).map(|i| out[i].perp(&out[(i + 1) % n])).sum::<f32>() * 0.5;
        assert!((area - 0.5).abs() < 1e-6, "{area}");
    }
}
