//! The Go1 model parsed from the URDF: masses, kinematics, order, and the error paths.

use alam_robot::{GO1_URDF, JOINT_NAMES, LEG_NAMES, LegKinematics, ModelError, RobotModel};
use nalgebra::Vector3;

#[test]
fn total_mass_equals_the_sum_of_the_urdf_links() {
    let urdf = urdf_rs::read_from_string(GO1_URDF).unwrap();
    let sum: f64 = urdf.links.iter().map(|l| l.inertial.mass.value).sum();
    let model = RobotModel::go1();
    assert!((model.total_mass() as f64 - sum).abs() < 1e-4, "{} vs {sum}", model.total_mass());
    // REFERENCE.md §1: ≈ 12.74 kg.
    assert!((model.total_mass() - 12.744).abs() < 1e-3);
}

#[test]
fn feet_at_zero_angles_hang_straight_below_the_thigh_joint() {
    let model = RobotModel::go1();
    for (leg, name) in LEG_NAMES.iter().enumerate() {
        let kin = LegKinematics::new(&model, leg);
        let hip = kin.hip_position();
        let thigh = model.legs[leg].joints[1].origin.translation.vector;
        let expected = hip + thigh + Vector3::new(0.0, 0.0, -0.426);
        let foot = kin.foot_position([0.0; 3]);
        assert!((foot - expected).norm() < 1e-6, "{name}: foot {foot:?} expected {expected:?}");
        // Front legs ahead, left legs on +y.
        assert_eq!(hip.x > 0.0, name.starts_with('F'), "{name}");
        assert_eq!(hip.y > 0.0, name.ends_with('L'), "{name}");
        assert_eq!(thigh.y > 0.0, name.ends_with('L'), "{name}: thigh offset side");
    }
}

#[test]
fn legs_and_joints_are_in_the_papers_order() {
    let model = RobotModel::go1();
    assert_eq!(LEG_NAMES, ["FR", "FL", "RR", "RL"]);
    for (leg, name) in LEG_NAMES.iter().enumerate() {
        assert_eq!(model.legs[leg].name, *name);
        for (k, joint) in JOINT_NAMES.iter().enumerate() {
            assert_eq!(model.legs[leg].joints[k].name, format!("{name}_{joint}_joint"));
            assert_eq!(model.joint(3 * leg + k).name, format!("{name}_{joint}_joint"));
        }
        // Hip about x, thigh and calf about y.
        assert_eq!(model.legs[leg].joints[0].axis.into_inner(), Vector3::x());
        assert_eq!(model.legs[leg].joints[1].axis.into_inner(), Vector3::y());
        assert_eq!(model.legs[leg].joints[2].axis.into_inner(), Vector3::y());
    }
    assert_eq!(alam_robot::joint_name(4), "FL_thigh");
}

#[test]
fn limits_match_the_reference() {
    let model = RobotModel::go1();
    let calf = model.joint(2);
    assert_eq!((calf.lower, calf.upper, calf.effort, calf.velocity), (-2.818, -0.888, 35.55, 20.06));
    let thigh = model.joint(1);
    assert_eq!((thigh.lower, thigh.upper, thigh.effort), (-0.686, 4.501, 23.7));
}

#[test]
fn foot_mass_is_merged_into_the_calf() {
    let model = RobotModel::go1();
    let calf = &model.legs[0].bodies[2];
    assert_eq!(calf.name, "FR_calf");
    // The calf's own collision capsule plus the foot sphere carried over from the fixed link.
    assert_eq!(calf.collisions.len(), 2);
    assert!((model.legs[0].foot_offset - Vector3::new(0.0, 0.0, -0.213)).norm() < 1e-6);
    assert_eq!(model.legs[0].foot_radius, 0.02);
}

#[test]
fn malformed_urdf_is_a_parse_error() {
    let err = RobotModel::from_urdf_str("<robot name=\"x\"><link name=").unwrap_err();
    assert!(matches!(err, ModelError::Parse(_)), "{err}");
    assert!(err.to_string().starts_with("malformed URDF"), "{err}");
}

#[test]
fn a_missing_joint_is_named() {
    let text = GO1_URDF.replace("name=\"RL_calf_joint\"", "name=\"RL_knee\"");
    let err = RobotModel::from_urdf_str(&text).unwrap_err();
    assert!(err.to_string().contains("`RL_calf_joint`"), "{err}");
}

#[test]
fn a_missing_link_is_named() {
    let text = GO1_URDF.replace("<link name=\"trunk\">", "<link name=\"base\">");
    let err = RobotModel::from_urdf_str(&text).unwrap_err();
    assert!(err.to_string().contains("`trunk`"), "{err}");
}

#[test]
fn a_joint_with_wrong_limits_is_named() {
    let text = GO1_URDF.replacen("effort=\"23.7\"", "effort=\"0\"", 1);
    let err = RobotModel::from_urdf_str(&text).unwrap_err();
    assert!(err.to_string().contains("FR_hip_joint") && err.to_string().contains("effort"), "{err}");
}

#[test]
fn fixed_child_inertia_uses_the_parallel_axis_theorem() {
    // A 1 kg foot merged into the calf: mass adds, CoM moves, inertia shifts by m·d².
    let text = GO1_URDF.replace(
        "<link name=\"FR_foot\">",
        "<link name=\"FR_foot\">\n    <inertial><origin xyz=\"0 0 0\"/><mass value=\"1\"/><inertia ixx=\"0\" ixy=\"0\" ixz=\"0\" iyy=\"0\" iyz=\"0\" izz=\"0\"/></inertial>",
    );
    let base = RobotModel::go1();
    let heavy = RobotModel::from_urdf_str(&text).unwrap();
    let (b, h) = (&base.legs[0].bodies[2].inertial, &heavy.legs[0].bodies[2].inertial);
    assert!((h.mass - b.mass - 1.0).abs() < 1e-5);
    let foot = Vector3::new(0.0, 0.0, -0.213);
    let com = (b.com * b.mass + foot) / h.mass;
    assert!((h.com - com).norm() < 1e-5, "{:?} vs {com:?}", h.com);
    let d_b = b.com - com;
    let d_f = foot - com;
    let ixx = b.inertia[(0, 0)] + b.mass * (d_b.y * d_b.y + d_b.z * d_b.z) + (d_f.y * d_f.y + d_f.z * d_f.z);
    assert!((h.inertia[(0, 0)] - ixx).abs() < 1e-5, "{} vs {ixx}", h.inertia[(0, 0)]);
}

#[test]
fn inverse_kinematics_inverts_forward_kinematics_in_the_workspace() {
    let model = RobotModel::go1();
    for leg in 0..4 {
        let kin = LegKinematics::new(&model, leg);
        for &q in &[[0.0, 0.8, -1.5], [0.3, 0.2, -1.0], [-0.4, 1.3, -2.2], [0.1, -0.5, -1.2]] {
            let p = kin.foot_position(q);
            let back = kin.inverse_kinematics(p);
            let p2 = kin.foot_position(back);
            assert!((p - p2).norm() < 1e-4, "leg {leg} q {q:?}: {p:?} → {back:?} → {p2:?}");
        }
    }
}

#[test]
fn an_unreachable_point_is_approached_along_its_direction() {
    let model = RobotModel::go1();
    let kin = LegKinematics::new(&model, 0);
    let far = kin.hip_position() + Vector3::new(0.3, -0.1, -0.8);
    let q = kin.inverse_kinematics(far);
    let p = kin.foot_position(q);
    assert!(((p - kin.hip_position()).norm() - kin.max_reach()).abs() < 0.01, "{p:?}");
    // Reach = sqrt(0.08² + 0.426²).
    assert!((kin.max_reach() - (0.08f32 * 0.08 + 0.426 * 0.426).sqrt()).abs() < 1e-5);
}
