//! The device plumbing computes the right thing: a matmul and a conv2d, forward and
//! backward, on Flex (and on NdArray when the `ndarray` feature is on) agree within 1e-4
//! with each other and with a plain f64 reference written out by hand below.

use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Tensor, TensorData};
use roamflow::DeviceSpec;

const TOL: f64 = 1e-4;

/// Deterministic pseudo-random values in [-1, 1] (no RNG crate needed for fixtures).
fn fixture(len: usize, salt: u64) -> Vec<f32> {
    let mut state = 0x9E37_79B9_7F4A_7C15u64 ^ salt;
    (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
        })
        .collect()
}

// Shapes of the fixture computation.
const M: usize = 5;
const K: usize = 7;
const N: usize = 3;
const BATCH: usize = 2;
const C_IN: usize = 3;
const C_OUT: usize = 4;
const SIZE: usize = 6;
const KS: usize = 3;
const PAD: usize = 1;

/// Outputs and gradients of the fixture computation, flattened.
#[derive(Debug)]
struct Results {
    matmul: Vec<f64>,
    grad_a: Vec<f64>,
    grad_b: Vec<f64>,
    conv: Vec<f64>,
    grad_x: Vec<f64>,
    grad_w: Vec<f64>,
    grad_bias: Vec<f64>,
}

struct Inputs {
    a: Vec<f32>,
    b: Vec<f32>,
    h: Vec<f32>,
    x: Vec<f32>,
    w: Vec<f32>,
    bias: Vec<f32>,
    g: Vec<f32>,
}

fn inputs() -> Inputs {
    Inputs {
        a: fixture(M * K, 1),
        b: fixture(K * N, 2),
        h: fixture(M * N, 3),
        x: fixture(BATCH * C_IN * SIZE * SIZE, 4),
        w: fixture(C_OUT * C_IN * KS * KS, 5),
        bias: fixture(C_OUT, 6),
        g: fixture(BATCH * C_OUT * SIZE * SIZE, 7),
    }
}

fn to_f64(t: Tensor<1>) -> Vec<f64> {
    t.into_data()
        .try_to_vec::<f32>()
        .expect("f32 tensor")
        .into_iter()
        .map(f64::from)
        .collect()
}

/// loss = sum(A·B ∘ H) + sum(conv2d(X, W, bias) ∘ G), differentiated on `spec`'s device.
fn run_on(spec: &DeviceSpec) -> Results {
    let device = spec.device(true).expect("device is compiled in");
    let i = inputs();
    let t2 =
        |v: &[f32], s: [usize; 2]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), s), &device);
    let t4 =
        |v: &[f32], s: [usize; 4]| Tensor::<4>::from_data(TensorData::new(v.to_vec(), s), &device);

    let a = t2(&i.a, [M, K]).require_grad();
    let b = t2(&i.b, [K, N]).require_grad();
    let h = t2(&i.h, [M, N]);
    let x = t4(&i.x, [BATCH, C_IN, SIZE, SIZE]).require_grad();
    let w = t4(&i.w, [C_OUT, C_IN, KS, KS]).require_grad();
    let bias =
        Tensor::<1>::from_data(TensorData::new(i.bias.clone(), [C_OUT]), &device).require_grad();
    let g = t4(&i.g, [BATCH, C_OUT, SIZE, SIZE]);

    let product = a.clone().matmul(b.clone());
    let conv = conv2d(
        x.clone(),
        w.clone(),
        Some(bias.clone()),
        ConvOptions::new([1, 1], [PAD, PAD], [1, 1], 1),
    );
    let loss = (product.clone() * h).sum() + (conv.clone() * g).sum();
    let grads = loss.backward();

    Results {
        matmul: to_f64(product.flatten(0, 1)),
        grad_a: to_f64(a.grad(&grads).unwrap().flatten(0, 1)),
        grad_b: to_f64(b.grad(&grads).unwrap().flatten(0, 1)),
        conv: to_f64(conv.flatten(0, 3)),
        grad_x: to_f64(x.grad(&grads).unwrap().flatten(0, 3)),
        grad_w: to_f64(w.grad(&grads).unwrap().flatten(0, 3)),
        grad_bias: to_f64(bias.grad(&grads).unwrap()),
    }
}

/// The same computation in plain f64 loops, with the gradients derived by hand.
fn reference() -> Results {
    let i = inputs();
    let f = |v: &[f32]| v.iter().map(|&e| f64::from(e)).collect::<Vec<_>>();
    let (a, b, h, x, w, bias, g) = (
        f(&i.a),
        f(&i.b),
        f(&i.h),
        f(&i.x),
        f(&i.w),
        f(&i.bias),
        f(&i.g),
    );

    let mut matmul = vec![0.0; M * N];
    let mut grad_a = vec![0.0; M * K];
    let mut grad_b = vec![0.0; K * N];
    for m in 0..M {
        for n in 0..N {
            for k in 0..K {
                matmul[m * N + n] += a[m * K + k] * b[k * N + n];
                grad_a[m * K + k] += h[m * N + n] * b[k * N + n];
                grad_b[k * N + n] += a[m * K + k] * h[m * N + n];
            }
        }
    }

    let xi = |n: usize, c: usize, y: usize, xx: usize| ((n * C_IN + c) * SIZE + y) * SIZE + xx;
    let wi = |o: usize, c: usize, ky: usize, kx: usize| ((o * C_IN + c) * KS + ky) * KS + kx;
    let oi = |n: usize, o: usize, y: usize, xx: usize| ((n * C_OUT + o) * SIZE + y) * SIZE + xx;
    let mut conv = vec![0.0; BATCH * C_OUT * SIZE * SIZE];
    let mut grad_x = vec![0.0; x.len()];
    let mut grad_w = vec![0.0; w.len()];
    let mut grad_bias = vec![0.0; C_OUT];
    for n in 0..BATCH {
        for o in 0..C_OUT {
            for y in 0..SIZE {
                for xx in 0..SIZE {
                    let out = oi(n, o, y, xx);
                    conv[out] += bias[o];
                    grad_bias[o] += g[out];
                    for c in 0..C_IN {
                        for ky in 0..KS {
                            for kx in 0..KS {
                                let (sy, sx) = (
                                    (y + ky) as isize - PAD as isize,
                                    (xx + kx) as isize - PAD as isize,
                                );
                                if sy < 0 || sx < 0 || sy >= SIZE as isize || sx >= SIZE as isize {
                                    continue;
                                }
                                let inp = xi(n, c, sy as usize, sx as usize);
                                let wk = wi(o, c, ky, kx);
                                conv[out] += x[inp] * w[wk];
                                grad_x[inp] += g[out] * w[wk];
                                grad_w[wk] += g[out] * x[inp];
                            }
                        }
                    }
                }
            }
        }
    }
    Results {
        matmul,
        grad_a,
        grad_b,
        conv,
        grad_x,
        grad_w,
        grad_bias,
    }
}

fn assert_close(name: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{name}: length");
    let worst = got
        .iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0f64, f64::max);
    assert!(
        worst <= TOL,
        "{name}: max abs difference {worst:e} > {TOL:e}"
    );
}

fn assert_results_close(label: &str, got: &Results, want: &Results) {
    assert_close(&format!("{label} matmul"), &got.matmul, &want.matmul);
    assert_close(&format!("{label} dA"), &got.grad_a, &want.grad_a);
    assert_close(&format!("{label} dB"), &got.grad_b, &want.grad_b);
    assert_close(&format!("{label} conv"), &got.conv, &want.conv);
    assert_close(&format!("{label} dX"), &got.grad_x, &want.grad_x);
    assert_close(&format!("{label} dW"), &got.grad_w, &want.grad_w);
    assert_close(&format!("{label} dbias"), &got.grad_bias, &want.grad_bias);
}

#[test]
fn flex_matches_the_f64_reference() {
    let flex = run_on(&DeviceSpec::Flex);
    assert_results_close("flex vs reference", &flex, &reference());
}

#[cfg(feature = "ndarray")]
#[test]
fn ndarray_matches_flex() {
    let flex = run_on(&DeviceSpec::Flex);
    let ndarray = run_on(&DeviceSpec::NdArray);
    assert_results_close("ndarray vs flex", &ndarray, &flex);
    assert_results_close("ndarray vs reference", &ndarray, &reference());
}

#[test]
fn parse_errors_are_clear() {
    #[cfg(not(feature = "cuda"))]
    {
        let err = DeviceSpec::parse("cuda:0")
            .unwrap()
            .device(false)
            .unwrap_err();
        assert!(err.to_string().contains("cuda"), "{err}");
    }
    let err = DeviceSpec::parse("tpu").unwrap_err().to_string();
    assert!(err.contains("flex") && err.contains("wgpu"), "{err}");
}
