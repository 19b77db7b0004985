//! The kernels against burn's own ops: equal values and gradients, the same bits for any
//! thread count, bf16 products that are f32 products of bf16 operands.

use alam_kernels::amx::{available, bf16_value};
use alam_kernels::{Products, elu, elu_composed, linear, mlp};
use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

fn device() -> Device {
    Device::flex().autodiff()
}

/// Standard normal draws from a seed.
struct Normals(StdRng);

impl Normals {
    fn new(seed: u64) -> Self {
        Self(StdRng::seed_from_u64(seed))
    }

    fn normal(&mut self) -> f32 {
        StandardNormal.sample(&mut self.0)
    }
}

#[test]
fn elu_matches_burn_and_keeps_its_gradient_finite_for_large_inputs() {
    let device = device();
    let xs = [-30.0f32, -1.0, -1e-3, 0.0, 0.5, 20.0, 100.0, 1000.0];
    let x = Tensor::<1>::from_floats(xs, &device).require_grad();
    let y = elu(x.clone());
    let reference: Vec<f32> =
        burn::tensor::activation::elu(x.clone().inner(), 1.0).into_data().try_to_vec::<f32>().unwrap();
    let values: Vec<f32> = y.clone().inner().into_data().try_to_vec::<f32>().unwrap();
    for (a, b) in values.iter().zip(&reference) {
        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{values:?} vs {reference:?}");
    }
    let grads = y.sum().backward();
    let g: Vec<f32> = x.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
    for (&xi, &gi) in xs.iter().zip(&g) {
        let want = if xi > 0.0 { 1.0 } else { xi.exp() };
        assert!(gi.is_finite() && (gi - want).abs() <= 1e-6, "d elu/dx at {xi}: {gi}, want {want}");
    }
}

#[test]
fn the_fused_elu_equals_burns_composed_ops_in_value_and_gradient() {
    let device = device();
    let (rows, cols) = (300, 77);
    let mut rng = Normals::new(3);
    let xs: Vec<f32> = (0..rows * cols).map(|_| 3.0 * rng.normal()).collect();
    let ws: Vec<f32> = (0..rows * cols).map(|_| rng.normal()).collect();
    let data = |v: &Vec<f32>, shape: [usize; 2]| burn::tensor::TensorData::new(v.clone(), shape);
    // A transposed (non-contiguous) input, as a backward pass produces them.
    let x = Tensor::<2>::from_data(data(&xs, [cols, rows]), &device).require_grad();
    let w = Tensor::<2>::from_data(data(&ws, [rows, cols]), &device);
    let run = |f: fn(Tensor<2>) -> Tensor<2>| {
        let y = f(x.clone().transpose());
        let grads = (y.clone() * w.clone()).sum().backward();
        let g = x.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
        (y.inner().into_data().try_to_vec::<f32>().unwrap(), g)
    };
    let ((y1, g1), (y2, g2)) = (run(elu), run(elu_composed));
    for k in 0..y1.len() {
        assert!((y1[k] - y2[k]).abs() <= 1e-6 * y2[k].abs().max(1.0), "value {k}: {} vs {}", y1[k], y2[k]);
        assert!((g1[k] - g2[k]).abs() <= 1e-6 * g2[k].abs().max(1.0), "gradient {k}: {} vs {}", g1[k], g2[k]);
    }
    // Without autodiff (inference) the kernel runs on the plain backend.
    let plain = elu(Tensor::<2>::from_data(data(&xs, [rows, cols]), &Device::flex()));
    let plain = plain.into_data().try_to_vec::<f32>().unwrap();
    let reference = elu_composed(Tensor::<2>::from_data(data(&xs, [rows, cols]), &Device::flex()));
    for (a, b) in plain.iter().zip(reference.into_data().try_to_vec::<f32>().unwrap()) {
        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0));
    }
}

#[test]
fn the_fused_linear_layer_equals_burns_linear_in_value_and_gradients() {
    let device = device();
    let mut rng = Normals::new(5);
    // The second size is past the threshold where the matrix multiply runs on several threads;
    // neither row count is a multiple of the row blocks.
    for (rows, input, output) in [(300, 77, 45), (2001, 96, 128)] {
        let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.normal()).collect() };
        let (xs, ws, bs, cs) = (draw(rows * input), draw(input * output), draw(output), draw(rows * output));
        let data = |v: &Vec<f32>, shape: Vec<usize>| burn::tensor::TensorData::new(v.clone(), shape);
        for elu in [true, false] {
            let run = |fused: bool| {
                // A transposed (non-contiguous) input, as backward passes produce them.
                let x = Tensor::<2>::from_data(data(&xs, vec![input, rows]), &device).require_grad();
                let layer = burn::nn::Linear {
                    weight: burn::module::Param::from_tensor(Tensor::from_data(
                        data(&ws, vec![input, output]),
                        &device,
                    )),
                    bias: Some(burn::module::Param::from_tensor(Tensor::from_data(data(&bs, vec![output]), &device))),
                };
                let y = if fused {
                    linear(x.clone().transpose(), &layer, elu, Products::F32)
                } else {
                    let z = layer.forward(x.clone().transpose());
                    if elu { elu_composed(z) } else { z }
                };
                let c = Tensor::<2>::from_data(data(&cs, vec![rows, output]), &device);
                let grads = (y.clone() * c).sum().backward();
                let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
                let gb =
                    layer.bias.as_ref().unwrap().val().grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
                [v(y.inner()), v(x.grad(&grads).unwrap()), v(layer.weight.val().grad(&grads).unwrap()), gb]
            };
            let (fused, reference) = (run(true), run(false));
            // The weight and bias gradients sum over up to 2,001 rows in another order.
            for (what, (a, b)) in
                ["value", "input gradient", "weight gradient", "bias gradient"].iter().zip(fused.iter().zip(&reference))
            {
                assert_eq!(a.len(), b.len(), "{what}");
                for (k, (a, b)) in a.iter().zip(b).enumerate() {
                    assert!(
                        (a - b).abs() <= 5e-5 * b.abs().max(1.0),
                        "{rows}×{input}→{output} elu {elu}: {what} {k}: {a} vs {b}"
                    );
                }
            }
        }
    }
}

#[test]
fn the_fused_linear_layer_gives_the_same_bits_on_one_two_or_sixty_four_threads() {
    let device = device();
    // Past the multi-threaded matrix multiply threshold; 79 row blocks of the backward.
    let (rows, input, output) = (20001, 96, 128);
    let mut rng = Normals::new(9);
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.normal()).collect() };
    let (xs, ws, bs) = (draw(rows * input), draw(input * output), draw(output));
    let run = |products: Products| {
        let data = |v: &Vec<f32>, shape: Vec<usize>| burn::tensor::TensorData::new(v.clone(), shape);
        let x = Tensor::<2>::from_data(data(&xs, vec![rows, input]), &device).require_grad();
        let layer = burn::nn::Linear {
            weight: burn::module::Param::from_tensor(Tensor::from_data(data(&ws, vec![input, output]), &device)),
            bias: Some(burn::module::Param::from_tensor(Tensor::from_data(data(&bs, vec![output]), &device))),
        };
        let y = linear(x.clone(), &layer, true, products);
        let grads = y.clone().square().sum().backward();
        let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
        let gb = layer.bias.as_ref().unwrap().val().grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
        [v(y.inner()), v(x.grad(&grads).unwrap()), v(layer.weight.val().grad(&grads).unwrap()), gb]
    };
    // Bf16: on AMX where the CPU has it, else f32 again.
    for products in [Products::F32, Products::Bf16] {
        let on =
            |threads| rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| run(products));
        let one = on(1);
        assert!(one == on(2), "the fused linear layer ({products:?} products) depends on the thread count");
        // More workers than cores: a task that waits inside a block's nested parallel packing
        // steals other blocks, which must not find that block's thread-local buffers in use.
        for _ in 0..20 {
            assert!(one == on(64), "the fused linear layer ({products:?} products) on sixty-four threads");
        }
    }
}

#[test]
fn the_fused_linear_layer_in_bf16_is_burns_linear_of_the_bf16_operands() {
    if !available() {
        eprintln!("skipped: this CPU has no AMX-BF16");
        return;
    }
    let device = device();
    let mut rng = Normals::new(11);
    // Past a row block, past the weight gradient's row blocks, neither a multiple of them; the
    // output both narrower and wider than the input (the weight gradient transposes the narrower).
    for (rows, input, output) in [(700, 77, 45), (530, 40, 96)] {
        let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.normal()).collect() };
        let (xs, ws, bs, cs) = (draw(rows * input), draw(input * output), draw(output), draw(rows * output));
        // Without an ELU the output gradient is `c` itself, so every product's operands are
        // inputs of the test: burn's f32 linear of their bf16 values is what bf16 must give.
        let run = |products: Products, round: bool| {
            let r = |v: &Vec<f32>| -> Vec<f32> { v.iter().map(|&x| if round { bf16_value(x) } else { x }).collect() };
            let data = |v: Vec<f32>, shape: Vec<usize>| burn::tensor::TensorData::new(v, shape);
            let x = Tensor::<2>::from_data(data(r(&xs), vec![rows, input]), &device).require_grad();
            let layer = burn::nn::Linear {
                weight: burn::module::Param::from_tensor(Tensor::from_data(data(r(&ws), vec![input, output]), &device)),
                bias: Some(burn::module::Param::from_tensor(Tensor::from_data(
                    data(bs.clone(), vec![output]),
                    &device,
                ))),
            };
            let c = Tensor::<2>::from_data(data(r(&cs), vec![rows, output]), &device);
            let y = linear(x.clone(), &layer, false, products);
            let grads = (y.clone() * c).sum().backward();
            let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
            [v(y.inner()), v(x.grad(&grads).unwrap()), v(layer.weight.val().grad(&grads).unwrap())]
        };
        let (bf16, reference, f32) = (run(Products::Bf16, false), run(Products::F32, true), run(Products::F32, false));
        for (what, ((a, b), c)) in
            ["value", "input gradient", "weight gradient"].iter().zip(bf16.iter().zip(&reference).zip(&f32))
        {
            let mut differs = false;
            for (k, ((a, b), c)) in a.iter().zip(b).zip(c).enumerate() {
                assert!((a - b).abs() <= 5e-5 * b.abs().max(1.0), "{rows}×{input}→{output}: {what} {k}: {a} vs {b}");
                differs |= a != c;
            }
            assert!(differs, "{what}: the bf16 products gave f32's bits (were they used?)");
        }
    }
}

#[test]
fn the_fused_mlp_gives_the_layer_by_layer_values_and_gradients_bit_for_bit() {
    if !available() {
        eprintln!("skipped: this CPU has no AMX-BF16");
        return;
    }
    let device = device();
    let mut rng = Normals::new(21);
    // Three and four layers; partial row blocks; widths on and off the tile edges; the default
    // config's actor on a mini-batch.
    for (rows, sizes) in [(700, vec![77, 96, 45, 12]), (530, vec![40, 64, 33]), (6144, vec![81, 256, 128, 64, 12])] {
        let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.normal()).collect() };
        let data = |v: Vec<f32>, shape: Vec<usize>| TensorData::new(v, shape);
        let x = Tensor::<2>::from_data(data(draw(rows * sizes[0]), vec![rows, sizes[0]]), &device).require_grad();
        let layers: Vec<burn::nn::Linear> = sizes
            .windows(2)
            .map(|w| burn::nn::Linear {
                weight: Param::from_tensor(Tensor::from_data(data(draw(w[0] * w[1]), vec![w[0], w[1]]), &device)),
                bias: Some(Param::from_tensor(Tensor::from_data(data(draw(w[1]), vec![w[1]]), &device))),
            })
            .collect();
        let out = *sizes.last().unwrap();
        let c = Tensor::<2>::from_data(data(draw(rows * out), vec![rows, out]), &device);
        let run = |fused: bool| {
            let n = layers.len();
            let y = if fused {
                mlp(x.clone(), &layers, Products::Bf16)
            } else {
                layers.iter().enumerate().fold(x.clone(), |x, (i, l)| linear(x, l, i + 1 < n, Products::Bf16))
            };
            let grads = (y.clone() * c.clone()).sum().backward();
            let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
            let mut all = vec![v(y.inner()), v(x.grad(&grads).unwrap())];
            for l in &layers {
                all.push(v(l.weight.val().grad(&grads).unwrap()));
                let b = l.bias.as_ref().unwrap().val().grad(&grads).unwrap();
                all.push(b.into_data().try_to_vec::<f32>().unwrap());
            }
            all
        };
        let on = |threads, fused| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| run(fused))
        };
        let layer_by_layer = on(2, false);
        assert!(layer_by_layer.iter().flatten().all(|v| v.is_finite()));
        assert!(on(2, true) == layer_by_layer, "{sizes:?}: the fused MLP differs from its layers");
        assert!(on(1, true) == layer_by_layer, "{sizes:?}: the fused MLP on one thread");
        // Oversubscribed: blocks run inside other blocks' nested parallel packing.
        for _ in 0..5 {
            assert!(on(64, true) == layer_by_layer, "{sizes:?}: the fused MLP on sixty-four threads");
        }
    }
}
