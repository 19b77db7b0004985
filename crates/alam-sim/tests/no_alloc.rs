//! The hot loop makes no heap allocation of its own once warm.
//!
//! rapier 0.36 itself allocates a few times per world step (its solver's stage sync, and the
//! set of bodies touched by our torques, whose Vec it takes and rebuilds each step, growing by
//! doubling): measured 6 per world step with 2 robots, 9 with 16. Our per-robot code adds none,
//! which is what these tests pin down.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use alam_robot::{RobotModel, default_joint_pose};
use alam_sim::{BatchSim, SimConfig};

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
/// The counter is global: tests in this file take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    COUNTING.store(true, Ordering::SeqCst);
    for _ in 0..100 {
        sim.step(&targets);
        sim.reset_done();
    }
    COUNTING.store(false, Ordering::SeqCst);
    let n = ALLOCATIONS.swap(0, Ordering::SeqCst);
    n as f64 / (100 * 4 * 2) as f64
}

#[test]
fn stepping_a_warm_batch_allocates_nothing_per_robot() {
    let _turn = SERIAL.lock().unwrap();
    let small = allocations_per_world_step(2);
    let large = allocations_per_world_step(16);
    eprintln!("allocations per world step: {small} (2 robots), {large} (16 robots)");
    assert!(small <= 8.0, "{small} allocations per world step");
    // 8× the robots: rapier's touched-body Vec doubles 3 more times; anything more is ours.
    assert!(large <= small + 3.5, "per-robot allocations: {small} → {large}");
}

#[test]
fn reading_states_and_checking_resets_does_not_allocate() {
    let _turn = SERIAL.lock().unwrap();
    let mut cfg = SimConfig::nominal();
    cfg.robots_per_world = 4;
    let mut sim = BatchSim::new(Arc::new(RobotModel::go1()), cfg.clone(), 4, 1, Some(1)).unwrap();
    let targets = vec![default_joint_pose(); 4];
    for _ in 0..20 {
        sim.step(&targets);
        sim.reset_done();
    }
    let model = RobotModel::go1();
    let mut world = alam_sim::Go1World::new(&model, &cfg, 4);
    let mut states = vec![alam_sim::RobotState::default(); 4];
    world.step_physics();
    world.read_states(&mut states);
    COUNTING.store(true, Ordering::SeqCst);
    for _ in 0..100 {
        world.read_states(&mut states);
        for r in 0..4 {
            world.set_targets(r, &targets[r]);
        }
        assert_eq!(sim.reset_done(), 0);
    }
    COUNTING.store(false, Ordering::SeqCst);
    assert_eq!(ALLOCATIONS.swap(0, Ordering::SeqCst), 0);
}
