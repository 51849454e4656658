//! The run's inputs besides the policy: its random streams, the scenes' distance fields
//! and worlds, and the held-out validation samples.

use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_world::collision::CollisionWorld;
use roamflow_world::{DistanceField, World, distance_field::DEFAULT_CELL};

use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::stage1::config::Stage1Config;
use crate::stage1::samples::{Sample, draw_sample, sample_indices};

pub(super) const STEP_STREAM: u64 = 1 << 32;
pub(super) const EPOCH_STREAM: u64 = 2 << 32;
pub(super) const VAL_STREAM: u64 = 3 << 32;

pub(super) fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Distance fields of every scene of a dataset (for the evaluator's targets).
pub fn distance_fields(dataset: &Dataset) -> Result<Vec<DistanceField>> {
    dataset
        .scenes
        .iter()
        .map(|s| {
            s.scene.validate()?;
            let collision = CollisionWorld::new(s.scene.solids());
            Ok(DistanceField::from_collision(
                &collision,
                s.scene.bounds,
                DEFAULT_CELL,
            )?)
        })
        .collect()
}

pub(super) fn require_autodiff(device: &Device) -> Result<()> {
    if device.is_autodiff() {
        Ok(())
    } else {
        Err(Error::config(
            "device",
            "training needs an autodiff device (Device::flex().autodiff())",
        ))
    }
}

/// The held-out samples a run with `config` validates on: `config.val_samples` frames
/// evenly spread over `val`, their goals drawn from the run's validation stream (the same
/// samples for every run with the same seed and sampling settings).
pub fn validation_samples(val: &Dataset, config: &Stage1Config) -> Result<Vec<Sample>> {
    validation_samples_in(val, &scene_worlds(val)?, config)
}

/// [`validation_samples`] with the worlds of `val`'s scenes already built.
pub(super) fn validation_samples_in(
    val: &Dataset,
    worlds: &[World],
    config: &Stage1Config,
) -> Result<Vec<Sample>> {
    let all = sample_indices(val);
    let n = config.val_samples.min(all.len());
    let mut rng = stream(config.seed, VAL_STREAM);
    (0..n)
        .map(|k| {
            let index = all[k * all.len() / n.max(1)];
            draw_sample(
                val,
                &config.policy.actions,
                &config.samples,
                worlds,
                index,
                &mut rng,
            )
        })
        .collect()
}

/// The worlds of every scene of a dataset (for the geodesic labels of nearby views).
pub fn scene_worlds(dataset: &Dataset) -> Result<Vec<World>> {
    (0..dataset.scenes.len())
        .map(|i| Ok(dataset.world(i)?))
        .collect()
}
