//! The RoamFlow policy: the observation encoder, the MeanFlow generator, the trajectory
//! evaluator and the temporal-distance head, composed (the paper's Section III-A).
//!
//! [`RoamFlowPolicy::act`] encodes the current RGB-D frame with the goal image into `C_t`,
//! draws `N` candidate trajectories in one batched generator pass (MeanFlow; a baseline's
//! generator, [`GeneratorMethod`], takes its own number of passes), scores them with the
//! evaluator and returns them all with the chosen one (the highest score), in metres in
//! the robot frame. [`RoamFlowPolicy::save`] writes one checkpoint file (weights and
//! configuration, with a format version); [`RoamFlowPolicy::load`] rebuilds the policy
//! from it.
//!
//! ```
//! use burn::tensor::Device;
//! use rand::SeedableRng;
//! use roamflow::policy::{Observation, PolicyConfig};
//!
//! let config = PolicyConfig::tiny(); // 32x32 images
//! let policy = config.init(&Device::flex())?;
//! let rgb = vec![90u8; 32 * 32 * 3];
//! let depth = vec![3.0f32; 32 * 32];
//! let goal = vec![60u8; 32 * 32 * 3];
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let action = policy.act(&Observation { rgb: &rgb, depth: &depth }, &goal, 8, &mut rng)?;
//! assert_eq!(action.candidates.len(), 8);
//! assert_eq!(action.waypoints().len(), 8); // T = 8 waypoints (x, y) in metres
//! # Ok::<(), roamflow::Error>(())
//! ```

mod config;
mod header;
mod inference;
mod method;

pub use config::{PolicyConfig, Scale, config_differences, named_scale};
pub use header::{CheckpointKind, PolicyHeader, policy_stage, read_policy_checkpoint};
pub use inference::InferencePolicy;
pub use method::{
    GeneratorMethod, NAVIBRIDGER_PRIOR_SPEED, NavDpConfig, NaviDiffusorConfig, straight_ahead_prior,
};

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use roamflow_baselines::{
    AnyGenerator, BridgeConfig, Ddpm, DdpmConfig, FlowMatchingConfig, Generator, GeneratorConfig,
    GeneratorKind, Guidance, GuidanceConfig, TrajectoryPrior,
};
use roamflow_encoder::preprocess::{depth_to_tensor, rgb_to_tensor};
use roamflow_encoder::{EncoderConfig, EncoderInput, InferenceEncoder, ObservationEncoder};
use roamflow_evaluator::{EvaluatorConfig, EvaluatorHead, NavDpLabelConfig, select_best};
use roamflow_meanflow::{ConditionalUnet1D, MeanFlowConfig, UnetConfig};
use serde::{Deserialize, Serialize};

use crate::actions::ActionSpace;
use crate::checkpoint::{self, CHECKPOINT_VERSION};
use crate::error::{Error, Result};
use crate::guidance::{DepthObstacleCost, ObstacleCostConfig};
use crate::scan::DepthScanConfig;

/// The current observation: an RGB frame (`u8`, HWC) and its depth (metres), both of
/// the policy's image size.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// `height * width * 3` bytes.
    pub rgb: &'a [u8],
    /// `height * width` depths in metres (beyond the range is fine, NaN is an error).
    pub depth: &'a [f32],
}

impl<'a> From<&'a roamflow_world::RgbdFrame> for Observation<'a> {
    fn from(frame: &'a roamflow_world::RgbdFrame) -> Self {
        Self {
            rgb: frame.rgb(),
            depth: frame.depth(),
        }
    }
}

/// What [`RoamFlowPolicy::act`] decided.
#[derive(Clone, Debug, PartialEq)]
pub struct Action {
    /// Every candidate: `T` waypoints `(x, y)` in metres in the robot frame.
    pub candidates: Vec<Vec<[f32; 2]>>,
    /// The heading at each waypoint of each candidate (radians, robot frame), for a
    /// policy whose actions carry one ([`ActionSpace::heading`](crate::actions::ActionSpace::heading)).
    pub headings: Option<Vec<Vec<f32>>>,
    /// The evaluator's score of each candidate (higher is better).
    pub scores: Vec<f32>,
    /// The guidance cost of each candidate (NaviDiffusor's; `None` for the other
    /// methods).
    pub costs: Option<Vec<f32>>,
    /// Index of the chosen candidate: the highest score, or for NaviDiffusor the lowest
    /// cost (the first of equals).
    pub chosen: usize,
    /// The distance head's estimate of the steps to the goal (in waypoint strides).
    pub distance: f32,
}

impl Action {
    /// The chosen trajectory.
    pub fn waypoints(&self) -> &[[f32; 2]] {
        &self.candidates[self.chosen]
    }

    /// The chosen trajectory's headings, where the policy predicts them.
    pub fn chosen_headings(&self) -> Option<&[f32]> {
        self.headings.as_ref().map(|h| h[self.chosen].as_slice())
    }
}

/// The composed policy (see the [module docs](self)).
#[derive(Module, Debug)]
pub struct RoamFlowPolicy {
    /// Backbones, fusion Transformer and distance head.
    pub encoder: ObservationEncoder,
    /// The MeanFlow generator `u_θ(z, r, t | C_t)`.
    pub generator: ConditionalUnet1D,
    /// The evaluator `s_φ(C_t, τ)`.
    pub evaluator: EvaluatorHead,
    /// The configuration it was built from.
    #[module(skip)]
    pub config: PolicyConfig,
}

impl RoamFlowPolicy {
    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.devices().into_iter().next().unwrap_or_default()
    }

    /// Preprocesses a batch of observations and goals into the encoder's input on `device`.
    pub fn encoder_input(
        &self,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
        device: &Device,
    ) -> Result<EncoderInput> {
        if observations.len() != goals.len() {
            return Err(Error::Input {
                what: "batch",
                reason: format!(
                    "{} observations but {} goals",
                    observations.len(),
                    goals.len()
                ),
            });
        }
        let [h, w] = self.config.image_size();
        let rgb: Vec<&[u8]> = observations.iter().map(|o| o.rgb).collect();
        let depth: Vec<&[f32]> = observations.iter().map(|o| o.depth).collect();
        Ok(EncoderInput::new(
            rgb_to_tensor(&rgb, h, w, device)?,
            depth_to_tensor(&depth, h, w, self.config.max_depth_m, device)?,
            rgb_to_tensor(goals, h, w, device)?,
        ))
    }

    /// Proposes `candidates` trajectories toward `goal` (an RGB image of the policy's
    /// size) from `observation`, scores them and picks the best. Noise comes from `rng`.
    ///
    /// Call it on a policy on a plain device (`policy.valid()` after training): on an
    /// autodiff device it works but records a graph.
    pub fn act(
        &self,
        observation: &Observation<'_>,
        goal: &[u8],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Action> {
        self.unfolded().act(observation, goal, candidates, rng)
    }

    /// [`act`](Self::act) for a batch of observations, in one pass of each network.
    pub fn act_batch(
        &self,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<Action>> {
        self.act_batch_with(
            &self.encoder.unfolded(),
            observations,
            goals,
            candidates,
            rng,
        )
    }

    fn act_batch_with(
        &self,
        encoder: &InferenceEncoder<'_>,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<Action>> {
        if candidates == 0 {
            return Err(Error::config("candidates", "must be >= 1"));
        }
        let context = self.context(encoder, observations, goals)?;
        let (normalized, costs) = match &self.config.method {
            GeneratorMethod::NaviDiffusor(c) => {
                let (x, costs) =
                    self.guided_candidates(c, context.clone(), observations, candidates, rng)?;
                (x, Some(costs))
            }
            method => {
                let generator = method.sampler(self.config.sampler_steps)?;
                let x = generator.generate(&self.generator, context.clone(), candidates, rng)?;
                (x, None)
            }
        };
        let mut headings = self.config.actions.headings_of(normalized.clone())?;
        let metres = self.config.actions.decode_tensor(normalized);
        let condition = self.evaluator_condition(context.clone(), observations)?;
        let scores = self.evaluator.forward(condition, metres.clone())?;
        let distance = self.encoder.distance(context)?;
        let metres = to_vec(metres)?;
        let scores = to_vec(scores)?;
        let distance = to_vec(distance)?;
        let t = self.config.actions.horizon;
        let mut out = Vec::with_capacity(observations.len());
        for b in 0..observations.len() {
            let proposals: Vec<Vec<[f32; 2]>> = (0..candidates)
                .map(|n| {
                    let base = (b * candidates + n) * t * 2;
                    (0..t)
                        .map(|k| [metres[base + 2 * k], metres[base + 2 * k + 1]])
                        .collect()
                })
                .collect();
            let s = scores[b * candidates..(b + 1) * candidates].to_vec();
            let own_costs = costs
                .as_ref()
                .map(|c| c[b * candidates..(b + 1) * candidates].to_vec());
            let chosen = match &own_costs {
                // The first of the lowest: candidates are exchangeable draws.
                Some(c) => (0..c.len())
                    .min_by(|&i, &j| c[i].total_cmp(&c[j]).then(i.cmp(&j)))
                    .expect("candidates >= 1"),
                None => select_best(&s)?.index,
            };
            out.push(Action {
                candidates: proposals,
                headings: headings.as_mut().map(|h| h.drain(..candidates).collect()),
                scores: s,
                costs: own_costs,
                chosen,
                distance: distance[b],
            });
        }
        Ok(out)
    }

    /// NaviDiffusor's candidates (normalized, `[B, N, T, 2]`) under the obstacle cost of
    /// each observation's depth image, and the cost of each (`B * N`, row by row).
    fn guided_candidates(
        &self,
        config: &NaviDiffusorConfig,
        context: Tensor<2>,
        observations: &[Observation<'_>],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<(Tensor<4>, Vec<f32>)> {
        let [h, w] = self.config.image_size();
        let obstacles = observations
            .iter()
            .map(|o| self.config.depth_scan.obstacle_points(o.depth, h, w))
            .collect::<Result<Vec<_>>>()?;
        let cost = DepthObstacleCost::new(
            obstacles,
            candidates,
            &self.config.actions,
            &config.obstacle_cost,
        )?;
        let ddpm = Ddpm::new(config.ddpm.clone())?;
        let guidance = Guidance {
            cost: &cost,
            config: &config.guidance,
        };
        let x = ddpm.generate_guided(&self.generator, context, candidates, &guidance, rng)?;
        let [b, n, t, d] = x.dims();
        let (costs, _) = roamflow_baselines::SampleCost::cost_and_gradient(
            &cost,
            x.clone().reshape([b * n, t, d]),
        )?;
        Ok((x, costs))
    }

    /// `C_t` of each observation with its goal, through `encoder`.
    fn context(
        &self,
        encoder: &InferenceEncoder<'_>,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
    ) -> Result<Tensor<2>> {
        let input = self.encoder_input(observations, goals, &self.device())?;
        Ok(encoder.forward(&input)?.context)
    }

    /// What the evaluator is conditioned on: `C_t` (`[B, d]`), followed by the depth
    /// scan of each observation when the configuration has one (`[B, d + bins]`); for
    /// NavDP's critic the scan alone (`[B, bins]`).
    pub fn evaluator_condition(
        &self,
        context: Tensor<2>,
        observations: &[Observation<'_>],
    ) -> Result<Tensor<2>> {
        let scan = &self.config.depth_scan;
        if scan.bins == 0 {
            return Ok(context);
        }
        let sees_context = self.config.evaluator_sees_context();
        let [h, w] = self.config.image_size();
        let mut values = Vec::with_capacity(observations.len() * scan.bins);
        for o in observations {
            values.extend(scan.scan(o.depth, h, w)?);
        }
        let scans = Tensor::<2>::from_data(
            TensorData::new(values, [observations.len(), scan.bins]),
            &context.device(),
        );
        if sees_context {
            Ok(Tensor::cat(vec![context, scans], 1))
        } else {
            Ok(scans)
        }
    }

    /// The distance head's estimate (strides) for each row of `context` (`[B, d_model]`,
    /// from [`InferencePolicy::context`]).
    pub fn context_distances(&self, context: Tensor<2>) -> Result<Vec<f32>> {
        to_vec(self.encoder.distance(context)?)
    }

    /// The evaluator's score of each candidate: `trajectories` `[B, N, T, 2]` in metres,
    /// `N` for each row of `context` (`[B, d_model]`) and its observation. Returns the
    /// `B * N` scores, row by row.
    pub fn score_candidates(
        &self,
        context: Tensor<2>,
        observations: &[Observation<'_>],
        trajectories: Tensor<4>,
    ) -> Result<Vec<f32>> {
        let condition = self.evaluator_condition(context, observations)?;
        to_vec(self.evaluator.forward(condition, trajectories)?)
    }

    /// A copy with the encoder and generator of `self` and a freshly initialised
    /// evaluator for `config`, which may differ from `self.config` only in the evaluator
    /// and the depth scan (to fit an evaluator of another input on a trained policy).
    pub fn with_new_evaluator(self, config: PolicyConfig) -> Result<Self> {
        config.validate()?;
        let same_rest = PolicyConfig {
            evaluator: self.config.evaluator.clone(),
            depth_scan: self.config.depth_scan.clone(),
            ..config.clone()
        } == self.config;
        if !same_rest {
            return Err(Error::config(
                "policy",
                "a new evaluator keeps the encoder, generator, actions and sampler: only \
                 `evaluator` and `depth_scan` may change",
            ));
        }
        let device = self.device();
        Ok(Self {
            evaluator: config.evaluator.init(&device)?,
            config,
            ..self
        })
    }

    /// The same policy with a freshly initialised relative goal pose head on its encoder
    /// (see [`roamflow_encoder::GoalPoseHead`]), every other weight kept: to train the
    /// auxiliary target from a trained policy. A policy that has one keeps it.
    pub fn with_goal_pose_head(self) -> Self {
        let encoder = self.encoder.with_goal_pose_head();
        let mut config = self.config;
        config.encoder = encoder.config.clone();
        Self {
            encoder,
            config,
            ..self
        }
    }

    /// The same policy, every weight kept, for `[height, width]` observations and goal images
    /// ([`ObservationEncoder::with_image_size`]): to fine-tune a trained policy at another
    /// resolution. A size the configuration refuses (zero, or narrower than the depth scan's
    /// bins) is an error.
    pub fn with_image_size(self, size: [usize; 2]) -> Result<Self> {
        let encoder = self.encoder.with_image_size(size)?;
        let mut config = self.config.clone();
        config.encoder = encoder.config.clone();
        config.validate()?;
        Ok(Self {
            encoder,
            config,
            ..self
        })
    }

    /// The same policy predicting a heading at every waypoint
    /// ([`PolicyConfig::with_headings`], not in the paper), every weight kept: the
    /// generator grows two zero-initialised channels
    /// ([`ConditionalUnet1D::with_action_dim`]), so its position outputs start as the
    /// trained one's for the same inputs (its samples differ, since the noise now has four
    /// values a waypoint). A policy that predicts headings is returned as it is; a baseline's
    /// generator is an error.
    pub fn with_headings(self) -> Result<Self> {
        if self.config.actions.heading {
            return Ok(self);
        }
        let config = self.config.clone().with_headings();
        config.validate()?;
        let generator = self.generator.with_action_dim(config.actions.dims())?;
        Ok(Self {
            generator,
            config,
            ..self
        })
    }

    /// The goal pose head's estimate for each observation and goal image:
    /// `[x / R, y / R, cos Δθ, sin Δθ]` of the goal view in the robot frame (an error
    /// when the policy has no such head).
    pub fn goal_poses(
        &self,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
    ) -> Result<Vec<[f32; 4]>> {
        self.goal_poses_with(&self.encoder.unfolded(), observations, goals)
    }

    fn goal_poses_with(
        &self,
        encoder: &InferenceEncoder<'_>,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
    ) -> Result<Vec<[f32; 4]>> {
        let context = self.context(encoder, observations, goals)?;
        let values = to_vec(self.encoder.goal_pose(context)?)?;
        Ok(values
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect())
    }

    /// The distance head's estimate (waypoint strides) from each observation to its goal
    /// image, in one batched pass.
    pub fn distances(&self, observations: &[Observation<'_>], goals: &[&[u8]]) -> Result<Vec<f32>> {
        self.distances_with(&self.encoder.unfolded(), observations, goals)
    }

    fn distances_with(
        &self,
        encoder: &InferenceEncoder<'_>,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
    ) -> Result<Vec<f32>> {
        let context = self.context(encoder, observations, goals)?;
        to_vec(self.encoder.distance(context)?)
    }

    /// The distance head's estimate from one observation to each of `goals`, running the
    /// observation's backbones once ([`ObservationEncoder::forward_one_to_many`]).
    pub fn distances_to_many(
        &self,
        observation: &Observation<'_>,
        goals: &[&[u8]],
    ) -> Result<Vec<f32>> {
        self.distances_to_many_with(&self.encoder.unfolded(), observation, goals)
    }

    fn distances_to_many_with(
        &self,
        encoder: &InferenceEncoder<'_>,
        observation: &Observation<'_>,
        goals: &[&[u8]],
    ) -> Result<Vec<f32>> {
        if goals.is_empty() {
            return Ok(Vec::new());
        }
        let device = self.device();
        let [h, w] = self.config.image_size();
        let current = roamflow_encoder::fusion::Frame {
            rgb: rgb_to_tensor(&[observation.rgb], h, w, &device)?,
            depth: depth_to_tensor(&[observation.depth], h, w, self.config.max_depth_m, &device)?,
        };
        let goals = rgb_to_tensor(goals, h, w, &device)?;
        let context = encoder.forward_one_to_many(&current, goals)?.context;
        to_vec(self.encoder.distance(context)?)
    }

    /// This policy prepared for inference: the same methods, with the encoder's backbones
    /// folded where that applies ([`ObservationEncoder::for_inference`]: on plain Flex). It
    /// borrows the policy, so the weights cannot change under it.
    pub fn for_inference(&self) -> Result<InferencePolicy<'_>> {
        Ok(InferencePolicy {
            policy: self,
            encoder: self.encoder.for_inference()?,
        })
    }

    /// This policy as an [`InferencePolicy`] that runs burn's ops (no folding).
    pub fn unfolded(&self) -> InferencePolicy<'_> {
        InferencePolicy {
            policy: self,
            encoder: self.encoder.unfolded(),
        }
    }

    /// The weights as burnpack bytes.
    pub fn weight_bytes(&self) -> Result<Vec<u8>> {
        checkpoint::module_bytes(self)
    }

    /// Loads burnpack `bytes` (from [`weight_bytes`](Self::weight_bytes)) into this
    /// policy; `path` names the source in errors.
    pub fn with_weight_bytes(self, bytes: Vec<u8>, path: &Path) -> Result<Self> {
        checkpoint::with_module_bytes(self, bytes, path, "weights")
    }

    /// Writes a weights-only checkpoint to `path`, marked as Stage I in its header: a
    /// burnpack file (any burn tool reads its tensors) whose metadata holds the header
    /// with the configuration ([`checkpoint::write_pack`]). Files of the older container
    /// layout keep loading.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.save_stage(path, 1)
    }

    /// [`save`](Self::save) with the training stage (1 or 2) the weights come from written
    /// into the header ([`PolicyHeader::stage`]; [`policy_stage`] reads it back).
    pub fn save_stage(&self, path: impl AsRef<Path>, stage: u8) -> Result<()> {
        if !(1..=2).contains(&stage) {
            return Err(Error::config(
                "stage",
                format!("must be 1 or 2, got {stage}"),
            ));
        }
        let header = PolicyHeader::policy_json(&self.config, stage, path.as_ref())?;
        checkpoint::write_pack(path.as_ref(), &header, self.weight_bytes()?)
    }

    /// Loads a policy (its configuration and weights) from a checkpoint written by
    /// [`save`](Self::save) or by the Stage I trainer, onto `device`.
    pub fn load(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let (header, sections) = read_policy_checkpoint(path.as_ref())?;
        let policy = header.config.init(device)?;
        let weights = sections
            .into_iter()
            .next()
            .ok_or_else(|| Error::checkpoint(path.as_ref(), "the file holds no weights section"))?;
        policy.with_weight_bytes(weights, path.as_ref())
    }

    /// [`load`](Self::load), failing unless the checkpoint's configuration is `expected`.
    pub fn load_expecting(
        path: impl AsRef<Path>,
        expected: &PolicyConfig,
        device: &Device,
    ) -> Result<Self> {
        let (header, _) = read_policy_checkpoint(path.as_ref())?;
        if &header.config != expected {
            return Err(Error::checkpoint(
                path.as_ref(),
                format!(
                    "its configuration differs from the expected one in: {}",
                    config_differences(&header.config, expected).join(", ")
                ),
            ));
        }
        Self::load(path, device)
    }
}

/// Reads a tensor back to the host.
pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().try_to_vec::<f32>().map_err(|e| Error::Input {
        what: "tensor data",
        reason: format!("{e:?}"),
    })
}
