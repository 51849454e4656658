//! Sensor noise: the Gaussian RGB and proportional depth noise that
//! [`Camera::render_noisy`](super::Camera::render_noisy) adds.

use rand::Rng;

use super::config::CameraNoise;
use super::frame::RgbdFrame;

/// A standard normal pair by the Box–Muller transform.
fn normal_pair(rng: &mut impl Rng) -> (f32, f32) {
    let u1: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
    let u2: f32 = rng.random::<f32>();
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f32::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

pub(super) fn add_noise(frame: &mut RgbdFrame, noise: CameraNoise, rng: &mut impl Rng) {
    if noise.rgb_std > 0.0 {
        for pair in frame.rgb.chunks_mut(2) {
            let (a, b) = normal_pair(rng);
            for (x, n) in pair.iter_mut().zip([a, b]) {
                *x = (*x as f32 + n * noise.rgb_std).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    if noise.depth_std > 0.0 {
        let max = frame.max_depth;
        for pair in frame.depth.chunks_mut(2) {
            let (a, b) = normal_pair(rng);
            for (d, n) in pair.iter_mut().zip([a, b]) {
                if *d > 0.0 {
                    *d = (*d * (1.0 + noise.depth_std * n)).clamp(0.0, max);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::config::CameraConfig;
    use super::super::fixtures::{camera, hall, wall_ahead};
    use super::super::prepare::Camera;
    use super::*;
    use crate::math::Pose2;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn noise_is_reproducible_and_clean_rendering_deterministic() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(3.0, 1));
        let pose = Pose2::new(0.1, 0.2, 0.3);
        let clean = camera(&scene);
        let a = clean.render(pose).unwrap();
        let b = clean.render(pose).unwrap();
        assert_eq!(a, b);
        let mut reused = RgbdFrame::new(3, 3, 1.0);
        clean.render_into(pose, &mut reused).unwrap();
        assert_eq!(a, reused);
        // Without configured noise, render_noisy is the clean render.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(clean.render_noisy(pose, &mut rng).unwrap(), a);

        let config = CameraConfig {
            noise: Some(CameraNoise {
                rgb_std: 8.0,
                depth_std: 0.02,
            }),
            ..CameraConfig::default()
        };
        let noisy = Camera::new(&scene, config).unwrap();
        let n1 = noisy
            .render_noisy(pose, &mut ChaCha8Rng::seed_from_u64(42))
            .unwrap();
        let n2 = noisy
            .render_noisy(pose, &mut ChaCha8Rng::seed_from_u64(42))
            .unwrap();
        let n3 = noisy
            .render_noisy(pose, &mut ChaCha8Rng::seed_from_u64(43))
            .unwrap();
        assert_eq!(n1, n2);
        assert_ne!(n1, n3);
        assert_ne!(n1, a);
        // Roughly the configured spread.
        let rgb_err: f32 = n1
            .rgb
            .iter()
            .zip(&a.rgb)
            .map(|(x, y)| (*x as f32 - *y as f32).powi(2))
            .sum::<f32>()
            / a.rgb.len() as f32;
        assert!(
            rgb_err.sqrt() > 5.0 && rgb_err.sqrt() < 10.0,
            "{}",
            rgb_err.sqrt()
        );
        assert!(n1.depth.iter().all(|d| (0.0..=10.0).contains(d)));
    }
}
