//! Data parallelism inside one step: the batch is cut into [`Stage1Config::shards`] shards
//! of equal size (the last one smaller for an odd batch), each runs its forward and
//! backward pass on its own thread with its own autodiff graph (a fork of the policy), and
//! the gradients are summed in shard order before the optimizer step.
//!
//! What keeps a step bit-for-bit reproducible for a given shard count:
//! - Randomness. Each shard draws its MeanFlow noise and times and its proposals from a
//!   `ChaCha8Rng` of its own, and the backbones' stochastic depth masks from ChaCha streams
//!   of its own (`roamflow_encoder::EncoderInput::drop_path_seed`). The Transformer's
//!   dropout can only draw from the device's generator, one per process: each shard seeds
//!   it and runs its Transformer in turn ([`EncoderTurn`]); the backbones, most of the
//!   encoder's time, run concurrently.
//!   (Two trainers stepping at once in one process still interleave their draws.) Some
//!   parameters of a freshly built policy initialise on first use, from the device's
//!   generator too: the trainer initialises them ([`initialise_lazy_parameters`]) before
//!   the shards start.
//! - Threads. Each shard's ops run in a rayon pool of one thread of its own, so kernels
//!   split their work only within the shard.
//! - BatchNorm's running averages: burn keeps one pending update per thread and averages
//!   them when they are next read. The trainer applies what is pending before the shards
//!   start and after they end ([`settle_running_averages`]), so each step averages exactly
//!   the shards' two updates: the mean of the shards' batch means (the whole batch's mean
//!   when the batch is even) and of their variances. (PyTorch's data parallel training
//!   keeps the first replica's instead.) The average of two values does not depend on the
//!   order burn visits them in; of more it would (burn keeps them in a hash map), which is
//!   why at most [`MAX_SHARDS`] are allowed.
//!
//! Each term of the loss is a mean over its own samples (the MeanFlow loss over the
//! imitated ones, the goal pose loss over the posed ones); a shard scales each by its share
//! of the batch's samples of that kind, so that the shards' gradients sum to the gradient of
//! the whole batch's loss. What differs from one shard: BatchNorm normalises each shard by
//! its own statistics, MeanFlow's share of `r != t` rows is rounded per shard, and the
//! random draws come from other streams.
//!
//! [`Stage1Config::shards`]: crate::stage1::Stage1Config::shards

use std::sync::mpsc::{Receiver, SyncSender};

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};

use crate::error::{Error, Result};
use crate::stage1::samples::Sample;

/// The most shards a step may be cut into (see the module docs for why).
pub const MAX_SHARDS: usize = 2;

/// Initialises every parameter of `module` that is still lazy (a freshly built policy
/// initialises some on first use, from the device's generator), so that it happens here,
/// in order, and not in the shards' threads.
pub(crate) fn initialise_lazy_parameters<M: Module>(module: &M) {
    struct Touch;
    impl ModuleVisitor for Touch {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    module.visit(&mut Touch);
}

/// Applies the BatchNorm running-average updates still pending in `module` (burn keeps
/// one per thread and averages them when they are next read): before the shards, so that
/// no earlier update joins their average, and after them, so that the step ends with one
/// value.
pub(crate) fn settle_running_averages<M: Module>(module: &M) {
    let _ = module.valid();
}

/// One rayon pool of one thread per shard. A shard's ops run inside its own pool, so that
/// kernels split their work only within the shard (one pool shared by both shards measured
/// slower: 371–426 ms for a `small` step's passes against 313–341 ms).
pub(crate) fn shard_pools(shards: usize) -> Result<Vec<rayon::ThreadPool>> {
    (0..shards)
        .map(|k| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .thread_name(move |_| format!("stage1-shard-{k}"))
                .build()
                .map_err(|e| Error::Input {
                    what: "training threads",
                    reason: format!("cannot start shard {k}'s thread: {e}"),
                })
        })
        .collect()
}

/// How many samples of each kind the whole batch has.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BatchShare {
    samples: usize,
    imitated: usize,
    posed: usize,
}

/// A shard's part of the whole batch, per kind of sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Fractions {
    pub(crate) samples: f32,
    pub(crate) imitated: f32,
    pub(crate) posed: f32,
}

impl BatchShare {
    /// The counts of `batch`, the whole step's samples.
    pub(crate) fn of(batch: &[Sample]) -> Self {
        Self {
            samples: batch.len(),
            imitated: batch.iter().filter(|s| s.kind.imitated()).count(),
            posed: batch.iter().filter(|s| s.goal_pose.is_some()).count(),
        }
    }

    /// The part of each count that `shard` holds: 1 for the whole batch, and 1 where
    /// neither has a sample of the kind (the term is then zero; never 0 / 0).
    pub(crate) fn fractions(&self, shard: &[Sample]) -> Fractions {
        let part = |n: usize, of: usize| {
            if n == of { 1.0 } else { n as f32 / of as f32 }
        };
        Fractions {
            samples: part(shard.len(), self.samples),
            imitated: part(
                shard.iter().filter(|s| s.kind.imitated()).count(),
                self.imitated,
            ),
            posed: part(
                shard.iter().filter(|s| s.goal_pose.is_some()).count(),
                self.posed,
            ),
        }
    }
}

/// `term` scaled by `fraction`; untouched for the whole batch, so that one shard computes
/// exactly what an unsharded step did.
pub(crate) fn share(term: Tensor<1>, fraction: f32) -> Tensor<1> {
    if fraction == 1.0 {
        term
    } else {
        term.mul_scalar(fraction)
    }
}

/// One shard's turn at the device's random generator: waits for the previous shard's
/// Transformer pass, seeds the generator, and hands over after its own. A shard that never
/// takes its turn (an error, or the frozen encoder of evaluator-only runs) drops its
/// sender when it ends, which releases the next shard's wait.
pub(crate) struct EncoderTurn {
    /// The device generator's seed for the shard's Transformer dropout.
    pub(crate) seed: u64,
    /// The seed of the shard's stochastic depth masks
    /// (`roamflow_encoder::EncoderInput::drop_path_seed`).
    pub(crate) drop_path_seed: u64,
    pub(crate) wait: Option<Receiver<()>>,
    pub(crate) hand_over: Option<SyncSender<()>>,
}

impl EncoderTurn {
    /// Before the Transformer's forward pass.
    pub(crate) fn begin(&self, device: &Device) {
        if let Some(wait) = &self.wait {
            // An error means the previous shard failed before its turn ended; its error
            // is the step's, and this shard's result is dropped.
            let _ = wait.recv();
        }
        device.seed(self.seed);
    }

    /// After the Transformer's forward pass.
    pub(crate) fn end(&self) {
        if let Some(next) = &self.hand_over {
            let _ = next.send(());
        }
    }
}

/// The device seed of `shard` at `step`: shard 0 has the seed an unsharded step has.
pub(crate) fn device_seed(seed: u64, step: usize, shard: usize) -> u64 {
    seed ^ (step as u64).wrapping_mul(0x9E37_79B9)
        ^ (shard as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage1::samples::{GoalKind, SampleIndex};
    use roamflow_world::Pose2;

    fn sample(kind: GoalKind, posed: bool) -> Sample {
        Sample {
            index: SampleIndex {
                trajectory: 0,
                frame: 0,
            },
            goal_trajectory: 0,
            goal_frame: 1,
            kind,
            pose: Pose2::new(0.0, 0.0, 0.0),
            waypoints: Vec::new(),
            normalized: Vec::new(),
            distance: 1.0,
            strides_ahead: None,
            goal_pose: posed.then_some([0.0; 4]),
        }
    }

    #[test]
    fn shard_fractions_of_each_kind_sum_to_one() {
        use GoalKind::*;
        // 7 samples, 4 imitated, 3 posed, cut into 4 + 3 as the trainer cuts them.
        let batch = [
            sample(Final, true),
            sample(Nearby, false),
            sample(Ahead, true),
            sample(OtherScene, false),
            sample(Ahead, false),
            sample(Nearby, true),
            sample(Ahead, false),
        ];
        let whole = BatchShare::of(&batch);
        let all = whole.fractions(&batch);
        assert_eq!(
            all,
            Fractions {
                samples: 1.0,
                imitated: 1.0,
                posed: 1.0
            }
        );
        let (a, b) = batch.split_at(batch.len().div_ceil(2));
        let (fa, fb) = (whole.fractions(a), whole.fractions(b));
        assert_eq!((fa.samples, fb.samples), (4.0 / 7.0, 3.0 / 7.0));
        assert_eq!((fa.imitated, fb.imitated), (0.5, 0.5));
        assert_eq!((fa.posed, fb.posed), (2.0 / 3.0, 1.0 / 3.0));
        // A shard with none of a kind gets 0 of it.
        let (c, d) = batch.split_at(3);
        let (fc, fd) = (whole.fractions(c), whole.fractions(&d[..0]));
        assert_eq!(
            (fc.samples, fc.imitated, fc.posed),
            (3.0 / 7.0, 0.5, 2.0 / 3.0)
        );
        assert_eq!((fd.samples, fd.imitated, fd.posed), (0.0, 0.0, 0.0));
        let posed_first = BatchShare::of(&batch[..3]);
        assert_eq!(posed_first.fractions(&batch[..1]).posed, 0.5);
        assert_eq!(posed_first.fractions(&batch[1..2]).posed, 0.0);
        // A kind the batch lacks gives 1 (its term is zero), never NaN.
        let none = BatchShare::of(&batch[1..2]).fractions(&batch[1..2]);
        assert_eq!((none.imitated, none.posed), (1.0, 1.0));
        let none = BatchShare::of(&batch[3..4]).fractions(&[]);
        assert_eq!((none.samples, none.imitated, none.posed), (0.0, 1.0, 1.0));
    }

    #[test]
    fn a_whole_batch_term_is_left_untouched_and_shard_seeds_differ() {
        let device = Device::flex();
        let t = Tensor::<1>::from_floats([0.1f32 + 0.2], &device);
        let same = share(t.clone(), 1.0).into_data();
        assert_eq!(same, t.clone().into_data());
        let half: Vec<f32> = share(t, 0.5).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(half, vec![(0.1f32 + 0.2) * 0.5]);
        assert_eq!(device_seed(7, 3, 0), 7 ^ 3u64.wrapping_mul(0x9E37_79B9));
        assert_ne!(device_seed(7, 3, 0), device_seed(7, 3, 1));
    }
}
