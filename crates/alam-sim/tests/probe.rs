use alam_robot::RobotModel;
use alam_sim::*;

#[test]
fn probe() {
    let model = RobotModel::go1();
    let cfg = SimConfig::nominal();
    let mut w = Go1World::new(&model, &cfg);
    let mut s = RobotState::default();
    let t0 = std::time::Instant::now();
    for i in 0..2000 {
        w.step_physics();
        if i % 200 == 0 {
            w.read_state(&mut s);
            let fz: f32 = s.foot_force.iter().map(|f| f.z).sum();
            println!("t={:.2} z={:.4} rp={:?} contacts={:?} fz={:.2} mg={:.2} f0={:?} q={:?}", i as f32*0.005, s.base_position.z, s.roll_pitch(), s.foot_contact, fz, s.total_mass*9.81, s.foot_force[0], &s.q[0..3]);
        }
    }
    println!("{:?} per 2000 steps", t0.elapsed());
}
