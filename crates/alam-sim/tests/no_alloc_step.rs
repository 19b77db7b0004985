//! Stepping a warm batch allocates nothing per robot.
//!
//! rapier 0.36 itself allocates a few times per world step (its solver's stage sync, and the
//! set of bodies touched by our torques, whose Vec it takes and rebuilds each step, growing by
//! doubling): measured 6 per world step with 2 robots, 9 with 16. Our per-robot code adds none,
//! which is what this test pins down.

mod common;

use std::sync::Arc;

use alam_robot::{RobotModel, default_joint_pose};
use alam_sim::{BatchSim, SimConfig};

fn allocations_per_world_step(robots_per_world: usize) -> f64 {
    let mut cfg = SimConfig::nominal();
    cfg.robots_per_world = robots_per_world;
    let envs = 2 * robots_per_world;
    let mut sim = BatchSim::new(Arc::new(RobotModel::go1()), cfg, envs, 1, Some(2)).unwrap();
    let targets = vec![default_joint_pose(); envs];
    for _ in 0..50 {
        sim.step(&targets);
        sim.reset_done();
    }
    let n = common::count_allocations(|| {
        for _ in 0..100 {
            sim.step(&targets);
            sim.reset_done();
        }
    });
    n as f64 / (100 * 4 * 2) as f64
}

#[test]
fn stepping_a_warm_batch_allocates_nothing_per_robot() {
    let small = allocations_per_world_step(2);
    let large = allocations_per_world_step(16);
    eprintln!("allocations per world step: {small} (2 robots), {large} (16 robots)");
    assert!(small <= 8.0, "{small} allocations per world step");
    // 8× the robots: rapier's touched-body Vec doubles 3 more times; anything more is ours.
    assert!(large <= small + 3.5, "per-robot allocations: {small} → {large}");
}
