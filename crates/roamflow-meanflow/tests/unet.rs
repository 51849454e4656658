//! Growing a trained UNet's action dimensions keeps what it computes.

mod common;

use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::VelocityModel;
use roamflow_meanflow::util::{randn, to_vec};

#[test]
fn a_grown_unet_keeps_its_outputs_and_starts_the_new_ones_at_zero() {
    let device = Device::flex();
    let model = common::tiny_unet(5, &device);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let b = 3;
    let z = randn(&mut rng, [b, 8, 2], &device);
    let extra = randn(&mut rng, [b, 8, 2], &device);
    let cond = randn(&mut rng, [b, 16], &device);
    let r = Tensor::<1>::from_floats([0.1, 0.3, 0.0], &device);
    let t = Tensor::<1>::from_floats([0.5, 0.9, 0.2], &device);
    let before = to_vec(model.forward(z.clone(), r.clone(), t.clone(), cond.clone())).unwrap();
    let dz = randn(&mut rng, [b, 8, 2], &device);
    let dr = Tensor::<1>::from_floats([0.0, 0.5, -0.2], &device);
    let dt = Tensor::<1>::from_floats([1.0, 0.3, 0.7], &device);
    let (_, du_before) = model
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
    let du_before = to_vec(du_before).unwrap();

    let grown = model.with_action_dim(4).unwrap();
    assert_eq!(grown.shape().action_dim, 4);
    // Whatever the new input channels hold, the old outputs are the same.
    let wide = Tensor::cat(vec![z, extra.clone()], 2);
    let after = to_vec(grown.forward(wide.clone(), r.clone(), t.clone(), cond.clone())).unwrap();
    // The exact tangent (MeanFlow's JVP) keeps its first channels too, whatever the new
    // tangent channels hold.
    let wide_dz = Tensor::cat(vec![dz, extra], 2);
    let (_, du_after) = grown.jvp(wide, r, t, cond, wide_dz, dr, dt).unwrap();
    let du_after = to_vec(du_after).unwrap();
    for (row, old) in du_after.chunks_exact(4).zip(du_before.chunks_exact(2)) {
        for d in 0..2 {
            assert!((row[d] - old[d]).abs() < 1e-4, "{row:?} against {old:?}");
        }
        assert_eq!(&row[2..], &[0.0, 0.0]);
    }
    assert_eq!(after.len(), b * 8 * 4);
    for (row, old) in after.chunks_exact(4).zip(before.chunks_exact(2)) {
        for d in 0..2 {
            assert!((row[d] - old[d]).abs() < 1e-5, "{row:?} against {old:?}");
        }
        assert_eq!(&row[2..], &[0.0, 0.0]);
    }
    // Shrinking is refused, with the numbers in the message.
    let err = grown.with_action_dim(3).unwrap_err().to_string();
    assert!(err.contains("from 4 to 3"), "{err}");
}
