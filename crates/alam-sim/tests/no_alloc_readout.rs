//! Reading states, setting targets and checking for resets allocate nothing once warm.

mod common;

use std::sync::Arc;

use alam_robot::{RobotModel, default_joint_pose};
use alam_sim::{BatchSim, Go1World, RobotState, SimConfig};

#[test]
fn reading_states_and_checking_resets_does_not_allocate() {
    let mut cfg = SimConfig::nominal();
    cfg.robots_per_world = 4;
    let mut sim = BatchSim::new(Arc::new(RobotModel::go1()), cfg.clone(), 4, 1, Some(1)).unwrap();
    let targets = vec![default_joint_pose(); 4];
    for _ in 0..20 {
        sim.step(&targets);
        sim.reset_done();
    }
    let model = RobotModel::go1();
    let mut world = Go1World::new(&model, &cfg, 4);
    let mut states = vec![RobotState::default(); 4];
    world.step_physics();
    world.read_states(&mut states);
    let n = common::count_allocations(|| {
        for _ in 0..100 {
            world.read_states(&mut states);
            for (r, t) in targets.iter().enumerate() {
                world.set_targets(r, t);
            }
        }
    });
    assert_eq!(n, 0, "{n} allocations reading states and setting targets");
    // Handing work to the rayon pool allocates one queue block per ~63 jobs (crossbeam's
    // injector), nothing per env.
    let n = common::count_allocations(|| {
        for _ in 0..630 {
            assert_eq!(sim.reset_done(), 0);
        }
    });
    assert!(n <= 12, "{n} allocations in 630 reset checks");
}
