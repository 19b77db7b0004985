//! The learner: masked actions get exactly zero gradient, resume is exact, a capped action std
//! stays trained, and PPO learns the Pendulum swing-up.

use alam_ppo::Matmul;
use alam_ppo::modules::NetworkConfig;
use alam_ppo::pendulum::Pendulum;
use alam_ppo::ppo::masked_log_prob;
use alam_ppo::symmetry::SymmetryConfig;
use alam_ppo::{PpoConfig, Runner};
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};

fn device() -> Device {
    Device::flex().autodiff()
}

fn small(steps: usize) -> PpoConfig {
    PpoConfig {
        steps_per_env: steps,
        network: NetworkConfig { actor_hidden: vec![32, 32], critic_hidden: vec![32, 32], ..NetworkConfig::default() },
        ..PpoConfig::default()
    }
}

#[test]
fn masked_action_dimensions_get_exactly_zero_gradient() {
    let dev = device();
    let mu = Tensor::<2>::from_data(TensorData::new(vec![0.3, -0.2, 0.5, 0.1, 0.7, -0.4], [2, 3]), &dev).require_grad();
    let log_std = Tensor::<1>::from_data(TensorData::new(vec![0.1, -0.3, 0.2], [3]), &dev).require_grad();
    let act = Tensor::<2>::from_data(TensorData::new(vec![0.5, 0.0, 0.1, -0.2, 0.0, 0.3], [2, 3]), &dev);
    let mask = Tensor::<2>::from_data(TensorData::new(vec![1.0, 0.0, 1.0, 1.0, 0.0, 1.0], [2, 3]), &dev);
    let lp = masked_log_prob(mu.clone(), log_std.clone(), act, mask);
    let grads = lp.sum().backward();
    let g_mu: Vec<f32> = mu.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
    let g_std: Vec<f32> = log_std.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
    assert_eq!((g_mu[1], g_mu[4]), (0.0, 0.0), "masked column: {g_mu:?}");
    assert!(g_mu[0] != 0.0 && g_mu[2] != 0.0 && g_mu[3] != 0.0 && g_mu[5] != 0.0, "{g_mu:?}");
    assert_eq!(g_std[1], 0.0, "masked log σ: {g_std:?}");
    assert!(g_std[0] != 0.0 && g_std[2] != 0.0);
}

/// Every float parameter, flattened, in visiting order.
struct Flatten(Vec<f32>);

impl ModuleVisitor for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.extend(param.val().into_data().try_to_vec::<f32>().unwrap());
    }
}

fn weights(runner: &Runner) -> Vec<f32> {
    let mut f = Flatten(Vec::new());
    runner.ppo.model().visit(&mut f);
    f.0
}

#[test]
fn resume_is_exact() {
    let dir = std::env::temp_dir().join(format!("alam-ppo-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut env_a = Pendulum::new(8, 3);
    let mut straight = Runner::new(&env_a, small(16), true, 1, device());
    for _ in 0..5 {
        straight.iterate(&mut env_a);
    }
    let mut env_b = Pendulum::new(8, 3);
    let mut first = Runner::new(&env_b, small(16), true, 1, device());
    for _ in 0..3 {
        first.iterate(&mut env_b);
    }
    first.save(&dir).unwrap();
    assert!(!dir.with_extension("partial").exists());
    drop(first);
    let mut resumed = Runner::new(&env_b, small(16), true, 999, device());
    resumed.load(&dir).unwrap();
    assert_eq!(resumed.iteration, 3);
    for _ in 0..2 {
        resumed.iterate(&mut env_b);
    }
    let (w1, w2) = (weights(&straight), weights(&resumed));
    let differing = w1.iter().zip(&w2).filter(|(a, b)| a != b).count();
    assert_eq!(differing, 0, "3 + save + load + 2 ≠ 5 straight: {differing} of {} weights differ", w1.len());
    assert_eq!(straight.ppo.learning_rate, resumed.ppo.learning_rate);
    assert_eq!(straight.obs_normalizer, resumed.obs_normalizer);
    // A corrupt checkpoint is a clear error naming the file.
    let mut bad = Runner::new(&Pendulum::new(2, 0), small(16), false, 0, device());
    std::fs::write(dir.join("state.json"), b"{ not json").unwrap();
    let err = bad.load(&dir).unwrap_err().to_string();
    assert!(err.contains("state.json"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_capped_action_std_stays_a_trained_parameter() {
    let mut env = Pendulum::new(8, 3);
    let cfg = PpoConfig { network: NetworkConfig { init_std: 0.5, ..small(16).network }, ..small(16) };
    let mut runner = Runner::new(&env, cfg, true, 3, device());
    runner.ppo.cap_action_std(0.2);
    let capped = runner.ppo.action_std();
    assert!(capped.iter().all(|s| (s - 0.2).abs() < 1e-6), "{capped:?}");
    runner.ppo.cap_action_std(0.3);
    assert_eq!(runner.ppo.action_std(), capped, "a cap above the std leaves it");
    runner.iterate(&mut env);
    let after = runner.ppo.action_std();
    assert!(after.iter().zip(&capped).all(|(a, c)| a != c), "the update no longer moves the std: {after:?}");

    // A cap above the std changes nothing, not even the next updates' bits.
    let trained = |cap: Option<f32>| {
        let mut env = Pendulum::new(8, 3);
        let mut runner = Runner::new(&env, small(16), true, 3, device());
        for _ in 0..2 {
            if let Some(c) = cap {
                runner.ppo.cap_action_std(c);
            }
            runner.iterate(&mut env);
        }
        weights(&runner)
    };
    assert_eq!(trained(Some(10.0)), trained(None));
}

/// Mean |μ(M s) − M μ(s)| of a runner's policy over mirrored pairs of pendulum states
/// (M: θ → −θ, so M μ = −μ), through its frozen normaliser as in the update.
fn asymmetry(runner: &Runner) -> f32 {
    let states: Vec<(f32, f32)> = (0..64).map(|i| (-3.0 + 6.0 * i as f32 / 63.0, (i % 7) as f32 - 3.0)).collect();
    let obs = |sign: f32| -> Vec<f32> {
        let mut o: Vec<f32> = states.iter().flat_map(|&(th, thd)| [th.cos(), sign * th.sin(), sign * thd]).collect();
        runner.obs_normalizer.as_ref().unwrap().normalize(&mut o);
        o
    };
    let mean = |o: Vec<f32>| {
        let mut mu = vec![0.0; states.len()];
        runner.ppo.act_mean(&o, &[], &vec![1.0; states.len()], &mut mu);
        mu
    };
    let (mu, mu_m) = (mean(obs(1.0)), mean(obs(-1.0)));
    mu.iter().zip(&mu_m).map(|(a, b)| (a + b).abs()).sum::<f32>() / states.len() as f32
}

#[test]
fn the_mirror_loss_makes_the_policy_symmetric_and_augmentation_trains() {
    let trained = |symmetry: SymmetryConfig| {
        let mut env = Pendulum::new(16, 5);
        let mut runner = Runner::new(&env, PpoConfig { symmetry, ..small(32) }, true, 5, device());
        let mut last = Default::default();
        for _ in 0..6 {
            last = runner.iterate(&mut env);
        }
        (asymmetry(&runner), last)
    };
    let (plain, plain_stats) = trained(SymmetryConfig::default());
    let (mirrored, mirrored_stats) = trained(SymmetryConfig { augment: false, mirror_loss: 10.0 });
    let (augmented, augmented_stats) = trained(SymmetryConfig { augment: true, mirror_loss: 0.0 });
    eprintln!("asymmetry: plain {plain:.4}, mirror loss {mirrored:.4}, augmented {augmented:.4}");
    assert_eq!(plain_stats.update.mirror_loss, 0.0, "no symmetry, no statistic");
    assert!(mirrored_stats.update.mirror_loss > 0.0 && augmented_stats.update.mirror_loss > 0.0);
    assert!(mirrored < 0.3 * plain, "the mirror loss: {mirrored} against {plain} without");
    assert!(augmented < plain, "augmentation also pulls toward symmetry: {augmented} against {plain}");
    assert!(augmented_stats.update.value_loss.is_finite() && augmented_stats.update.kl > 0.0);
}

/// Measured: from −1208 to −227 (mean of the last three iterations) in 40 iterations of
/// 64 × 200 steps, 26 s on 2 cores.
#[test]
fn ppo_learns_the_pendulum_swing_up() {
    let mut env = Pendulum::new(64, 7);
    let cfg = PpoConfig {
        steps_per_env: 200,
        gamma: 0.95,
        entropy_coef: 0.0,
        epochs: 10,
        mini_batches: 8,
        network: NetworkConfig {
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
            init_std: 1.0,
            ..NetworkConfig::default()
        },
        ..PpoConfig::default()
    };
    let mut runner = Runner::new(&env, cfg, true, 7, device());
    let t0 = std::time::Instant::now();
    let mut returns = Vec::new();
    for it in 0..150 {
        let s = runner.iterate(&mut env);
        let r = s.mean_episode_return.unwrap();
        eprintln!(
            "iteration {it}: return {r:.0}, std {:.2}, lr {:.1e}, {:.0} steps/s",
            s.update.action_std, s.update.learning_rate, s.steps_per_second
        );
        returns.push(r);
        let recent = &returns[returns.len().saturating_sub(3)..];
        if returns.len() >= 3 && recent.iter().sum::<f32>() / 3.0 > -250.0 {
            break;
        }
    }
    let first = returns[0];
    let last3 = returns[returns.len() - 3..].iter().sum::<f32>() / 3.0;
    eprintln!(
        "first {first:.0}, last three {last3:.0}, {} iterations, {:.0} s",
        returns.len(),
        t0.elapsed().as_secs_f64()
    );
    assert!(first < -900.0, "a random policy scores about −1200, got {first}");
    assert!(last3 > -400.0, "PPO should beat −400, got {last3}");
}
#[test]
fn the_rollout_acts_with_the_updates_products_and_eval_in_f32() {
    use alam_ppo::ppo::ActOutput;
    if !alam_kernels::amx::available() {
        eprintln!("skipped: this CPU has no AMX-BF16");
        return;
    }
    let (rows, obs_dim, actions) = (300, 20, 4);
    let mut rng = alam_ppo::rng::LearnerRng::new(5);
    let obs: Vec<f32> = (0..rows * obs_dim).map(|_| rng.normal()).collect();
    let mask = vec![1.0f32; rows * actions];
    let means_of = |matmul: Matmul| {
        let cfg = PpoConfig { matmul, ..small(8) };
        let mut ppo = alam_ppo::Ppo::new(cfg, obs_dim, 0, actions, 3, device());
        let (mut a, mut lp, mut means, mut v) =
            (vec![0.0; rows * actions], vec![0.0; rows], vec![0.0; rows * actions], vec![0.0; rows]);
        ppo.act(&obs, &[], &mask, ActOutput { actions: &mut a, log_probs: &mut lp, means: &mut means, values: &mut v });
        let mut eval = vec![0.0; rows * actions];
        ppo.act_mean(&obs, &[], &mask, &mut eval);
        (means, v, eval)
    };
    let (bf16, f32) = (means_of(Matmul::Bf16), means_of(Matmul::F32));
    // The same seed gives the same network; only the products differ.
    assert_eq!(bf16.2, f32.2, "evaluation's deterministic actions are f32 whatever the update uses");
    assert_eq!(f32.0, f32.2, "with f32 products the rollout's means are evaluation's");
    assert!(bf16.0 != f32.0 && bf16.1 != f32.1, "the rollout ignored matmul = bf16");
    for (b, f) in bf16.0.iter().chain(&bf16.1).zip(f32.0.iter().chain(&f32.1)) {
        assert!((b - f).abs() <= 2e-2 * f.abs().max(1.0), "bf16 {b} against f32 {f}");
    }
}
