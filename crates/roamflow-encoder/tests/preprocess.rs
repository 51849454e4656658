//! Preprocessing of RGB and depth frames.

use burn::tensor::Device;
use roamflow_encoder::preprocess::{IMAGENET_MEAN, IMAGENET_STD, depth_to_tensor, rgb_to_tensor};

#[test]
fn rgb_is_normalised_nchw() {
    let device = Device::flex();
    // 2x3 image; pixel (row 1, col 2) is (255, 0, 128) in the second frame.
    let a = vec![0u8; 2 * 3 * 3];
    let mut b = vec![10u8; 2 * 3 * 3];
    let p = (3 + 2) * 3;
    b[p..p + 3].copy_from_slice(&[255, 0, 128]);
    let t = rgb_to_tensor(&[&a, &b], 2, 3, &device).unwrap();
    assert_eq!(t.dims(), [2, 3, 2, 3]);
    let v: Vec<f32> = t.into_data().try_to_vec::<f32>().unwrap();
    let at = |n: usize, c: usize, y: usize, x: usize| v[((n * 3 + c) * 2 + y) * 3 + x];
    for (c, raw) in [255.0f32, 0.0, 128.0].into_iter().enumerate() {
        let want = (raw / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        assert!((at(1, c, 1, 2) - want).abs() < 1e-6);
        assert!((at(0, c, 0, 0) + IMAGENET_MEAN[c] / IMAGENET_STD[c]).abs() < 1e-6);
    }
    assert!((at(1, 0, 0, 0) - (10.0 / 255.0 - IMAGENET_MEAN[0]) / IMAGENET_STD[0]).abs() < 1e-6);
    assert!(rgb_to_tensor(&[&a[..17]], 2, 3, &device).is_err());
    assert!(rgb_to_tensor(&[], 2, 3, &device).is_err());
}

#[test]
fn depth_is_scaled_by_max_range_and_clamped() {
    let device = Device::flex();
    let d = vec![0.0f32, 2.5, 5.0, 9.0, f32::INFINITY, -1.0];
    let t = depth_to_tensor(&[&d], 2, 3, 5.0, &device).unwrap();
    assert_eq!(t.dims(), [1, 1, 2, 3]);
    let v: Vec<f32> = t.into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(v, vec![0.0, 0.5, 1.0, 1.0, 1.0, 0.0]);
    assert!(depth_to_tensor(&[&[f32::NAN; 6]], 2, 3, 5.0, &device).is_err());
    assert!(depth_to_tensor(&[&d], 3, 3, 5.0, &device).is_err());
    assert!(depth_to_tensor(&[&d], 2, 3, 0.0, &device).is_err());
}
