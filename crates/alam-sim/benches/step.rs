//! `cargo bench -p alam-sim`: one policy step (4 physics steps and the state read-out) of a
//! world holding one robot, and of one holding 64 (the default seating), on the calling thread.

use alam_robot::{RobotModel, default_joint_pose};
use alam_sim::{Go1World, RobotState, SimConfig};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench_step(c: &mut Criterion) {
    let model = RobotModel::go1();
    let mut group = c.benchmark_group("policy_step");
    for robots in [1usize, 64] {
        let cfg = SimConfig::nominal();
        let mut world = Go1World::new(&model, &cfg, robots);
        let mut states = vec![RobotState::default(); robots];
        for r in 0..robots {
            world.set_targets(r, &default_joint_pose());
        }
        let mut step = || {
            for _ in 0..cfg.decimation {
                world.step_physics();
            }
            world.read_states(&mut states);
        };
        for _ in 0..100 {
            step();
        }
        group.throughput(Throughput::Elements((robots * cfg.decimation) as u64));
        group.bench_function(format!("{robots}_robot_world"), |b| b.iter(&mut step));
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
