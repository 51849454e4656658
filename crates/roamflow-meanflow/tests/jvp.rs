//! The time derivative `du/dt = v · ∂u/∂z + ∂u/∂t` of MeanFlow's target.

mod common;

use burn::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::dual::Dual;
use roamflow_meanflow::layers::Activation;
use roamflow_meanflow::util::{randn, to_vec};
use roamflow_meanflow::{
    JvpMethod, MlpVelocityConfig, TimeEmbeddingConfig, UnetConfig, VelocityModel, time_derivative,
};

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den).sqrt()
}

fn times(
    rng: &mut impl Rng,
    b: usize,
    device: &Device,
) -> (Vec<f32>, Vec<f32>, Tensor<1>, Tensor<1>) {
    let mut r = Vec::new();
    let mut t = Vec::new();
    for _ in 0..b {
        let a: f32 = rng.random_range(0.05..0.95);
        let c: f32 = rng.random_range(0.05..0.95);
        t.push(a.max(c));
        r.push(a.min(c));
    }
    let rt = Tensor::from_floats(r.as_slice(), device);
    let tt = Tensor::from_floats(t.as_slice(), device);
    (r, t, rt, tt)
}

/// A one-hidden-layer tanh MLP `u = W2ᵀ tanh(W1ᵀ [z, emb(t), emb(t - r), c] + b1) + b2`,
/// differentiated by hand in f64 from its weights.
#[test]
fn finite_difference_and_exact_match_a_hand_derivative() {
    let device = Device::flex();
    let emb = TimeEmbeddingConfig::with_dim(4);
    let config = MlpVelocityConfig {
        horizon: 1,
        action_dim: 2,
        cond_dim: 3,
        hidden: vec![8],
        activation: Activation::Tanh,
        time_embedding: emb.clone(),
        seed: 11,
    };
    let model = config.init(&device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let b = 16;
    let z = randn(&mut rng, [b, 1, 2], &device);
    let v = randn(&mut rng, [b, 1, 2], &device);
    let cond = randn(&mut rng, [b, 3], &device);
    let (r_h, t_h, r, t) = times(&mut rng, b, &device);

    // --- by hand, in f64 ---
    let w1: Vec<f64> = to_vec(model.net.hidden[0].weight.val())
        .unwrap()
        .into_iter()
        .map(f64::from)
        .collect();
    let b1: Vec<f64> = to_vec(model.net.hidden[0].bias.as_ref().unwrap().val())
        .unwrap()
        .into_iter()
        .map(f64::from)
        .collect();
    let w2: Vec<f64> = to_vec(model.net.output.weight.val())
        .unwrap()
        .into_iter()
        .map(f64::from)
        .collect();
    let zs = to_vec(z.clone()).unwrap();
    let vs = to_vec(v.clone()).unwrap();
    let cs = to_vec(cond.clone()).unwrap();
    let (hidden, d_in) = (8usize, 2 + 8 + 3);
    assert_eq!(w1.len(), d_in * hidden);
    let half = emb.dim / 2;
    let freqs: Vec<f64> = (0..half)
        .map(|i| emb.scale as f64 * (-(emb.max_period as f64).ln() * i as f64 / half as f64).exp())
        .collect();
    let mut hand = Vec::new();
    for row in 0..b {
        let (tv, hv) = (t_h[row] as f64, (t_h[row] - r_h[row]) as f64);
        let mut x = vec![zs[2 * row] as f64, zs[2 * row + 1] as f64];
        let mut dx = vec![vs[2 * row] as f64, vs[2 * row + 1] as f64];
        for time in [tv, hv] {
            // d/dt of t and of t - r are both 1 (r is held fixed).
            for f in &freqs {
                x.push((f * time).sin());
                dx.push(f * (f * time).cos());
            }
            for f in &freqs {
                x.push((f * time).cos());
                dx.push(-f * (f * time).sin());
            }
        }
        for c in 0..3 {
            x.push(cs[3 * row + c] as f64);
            dx.push(0.0);
        }
        let mut dh = vec![0.0; hidden];
        for j in 0..hidden {
            let pre: f64 = (0..d_in).map(|i| x[i] * w1[i * hidden + j]).sum::<f64>() + b1[j];
            let dpre: f64 = (0..d_in).map(|i| dx[i] * w1[i * hidden + j]).sum();
            dh[j] = (1.0 - pre.tanh().powi(2)) * dpre;
        }
        for k in 0..2 {
            hand.push((0..hidden).map(|j| dh[j] * w2[j * 2 + k]).sum::<f64>());
        }
    }

    let fd = time_derivative(
        &model,
        z.clone(),
        r.clone(),
        t.clone(),
        cond.clone(),
        v.clone(),
        JvpMethod::FiniteDifference { eps: 1e-3 },
    )
    .unwrap();
    let fd: Vec<f64> = to_vec(fd).unwrap().into_iter().map(f64::from).collect();
    let exact = time_derivative(&model, z, r, t, cond, v, JvpMethod::Exact).unwrap();
    let exact: Vec<f64> = to_vec(exact).unwrap().into_iter().map(f64::from).collect();

    let fd_err = rel_err(&fd, &hand);
    let exact_err = rel_err(&exact, &hand);
    eprintln!(
        "hand-differentiated MLP: finite difference rel. error {fd_err:.2e}, exact {exact_err:.2e}"
    );
    assert!(fd_err < 1e-2, "finite difference vs hand: {fd_err}");
    assert!(exact_err < 1e-4, "exact tangent vs hand: {exact_err}");
}

/// The UNet's exact tangent pass against a central difference, along a general direction
/// (dz, dr, dt) and along MeanFlow's (v, 0, 1).
#[test]
fn unet_exact_tangent_matches_finite_difference() {
    let device = Device::flex();
    let model = common::tiny_unet(3, &device);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let b = 6;
    let (z, cond) = common::tiny_inputs(&mut rng, b, &device);
    let (_, _, r, t) = times(&mut rng, b, &device);
    let dz = randn(&mut rng, [b, 8, 2], &device);
    let dr = randn::<1>(&mut rng, [b], &device).mul_scalar(0.5);
    let dt = randn::<1>(&mut rng, [b], &device).mul_scalar(0.5);

    let (u, du) = model
        .jvp(
            z.clone(),
            r.clone(),
            t.clone(),
            cond.clone(),
            dz.clone(),
            dr.clone(),
            dt.clone(),
        )
        .unwrap();
    // The primal of the tangent pass is the plain forward pass, bit for bit.
    let plain = model.forward(z.clone(), r.clone(), t.clone(), cond.clone());
    assert_eq!(to_vec(u).unwrap(), to_vec(plain).unwrap());

    let eps = 1e-3f32;
    let step = |s: f32| {
        model.forward(
            z.clone() + dz.clone().mul_scalar(s),
            r.clone() + dr.clone().mul_scalar(s),
            t.clone() + dt.clone().mul_scalar(s),
            cond.clone(),
        )
    };
    let fd = (step(eps) - step(-eps)).div_scalar(2.0 * eps);
    let to64 =
        |x: Tensor<3>| -> Vec<f64> { to_vec(x).unwrap().into_iter().map(f64::from).collect() };
    let err = rel_err(&to64(fd), &to64(du.clone()));
    eprintln!("UNet general direction: exact vs central difference rel. error {err:.2e}");
    assert!(err < 1e-2, "general direction: {err}");
    // The tangent is not trivially zero.
    assert!(to64(du).iter().map(|x| x.abs()).sum::<f64>() > 1e-3);

    // MeanFlow's tangent through `time_derivative`.
    let v = randn(&mut rng, [b, 8, 2], &device);
    let exact = time_derivative(
        &model,
        z.clone(),
        r.clone(),
        t.clone(),
        cond.clone(),
        v.clone(),
        JvpMethod::Exact,
    )
    .unwrap();
    let fd = time_derivative(
        &model,
        z,
        r,
        t,
        cond,
        v,
        JvpMethod::FiniteDifference { eps: 1e-3 },
    )
    .unwrap();
    let err = rel_err(&to64(fd), &to64(exact));
    eprintln!("UNet (v, 0, 1): exact vs central difference rel. error {err:.2e}");
    assert!(err < 1e-2, "MeanFlow direction: {err}");
}

/// Both time inputs, and the dual pass of every building block used by the UNet.
#[test]
fn tangent_follows_the_time_input_choice() {
    let device = Device::flex();
    for input in [
        roamflow_meanflow::TimeInput::TAndInterval,
        roamflow_meanflow::TimeInput::RAndT,
    ] {
        let mut config = UnetConfig::tiny();
        config.time_embedding.input = input;
        let model = config.init(&device).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let b = 4;
        let (z, cond) = common::tiny_inputs(&mut rng, b, &device);
        let (_, _, r, t) = times(&mut rng, b, &device);
        // Only r moves: with (t, t - r) and with (r, t) the derivative must match a
        // difference in r alone.
        let out = model
            .forward_dual(
                Dual::constant(z.clone()),
                Dual::new(r.clone(), r.ones_like()),
                Dual::constant(t.clone()),
                cond.clone(),
            )
            .unwrap();
        let eps = 1e-3;
        let fd = (model.forward(
            z.clone(),
            r.clone().add_scalar(eps),
            t.clone(),
            cond.clone(),
        ) - model.forward(z, r.sub_scalar(eps), t, cond))
        .div_scalar(2.0 * eps);
        let a: Vec<f64> = to_vec(fd).unwrap().into_iter().map(f64::from).collect();
        let e: Vec<f64> = to_vec(out.tangent.unwrap())
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect();
        let err = rel_err(&a, &e);
        assert!(err < 1e-2, "{input:?}: {err}");
    }
}

#[test]
fn alpha_flow_is_not_a_derivative_and_bad_eps_is_rejected() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let z = Tensor::<3>::zeros([2, 8, 2], &device);
    let r = Tensor::<1>::zeros([2], &device);
    let t = Tensor::<1>::ones([2], &device);
    let c = Tensor::<2>::zeros([2, 16], &device);
    let call = |m: JvpMethod| {
        time_derivative(
            &model,
            z.clone(),
            r.clone(),
            t.clone(),
            c.clone(),
            z.clone(),
            m,
        )
    };
    assert!(call(JvpMethod::AlphaFlow { alpha: 0.5 }).is_err());
    assert!(call(JvpMethod::FiniteDifference { eps: 0.0 }).is_err());
    assert!(call(JvpMethod::FiniteDifference { eps: f32::NAN }).is_err());
    // A wrong shape is an error, not a panic.
    let bad = Tensor::<3>::zeros([2, 4, 2], &device);
    assert!(time_derivative(&model, bad, r, t, c, z, JvpMethod::Exact).is_err());
}
