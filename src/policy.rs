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

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use roamflow_baselines::{
    AnyGenerator, Ddpm, DdpmConfig, FlowMatchingConfig, Generator, GeneratorConfig, GeneratorKind,
    Guidance, GuidanceConfig,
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

/// Everything that fixes a policy's architecture and its action representation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PolicyConfig {
    /// The backbones and the fusion Transformer (`C_t` has `encoder.d_model` values).
    pub encoder: EncoderConfig,
    /// The conditional UNet predicting the average velocity.
    pub generator: UnetConfig,
    /// The evaluator MLP.
    pub evaluator: EvaluatorConfig,
    /// Waypoint spacing and normalization.
    pub actions: ActionSpace,
    /// MeanFlow steps at inference. Default 1 (one network pass). Used by
    /// [`GeneratorMethod::MeanFlow`] only.
    pub sampler_steps: usize,
    /// What the generator network is trained and sampled as: RoamFlow's MeanFlow (the
    /// default, and what every checkpoint written before this field existed holds) or a
    /// baseline's generator on the same network.
    pub method: GeneratorMethod,
    /// Depth is divided by this many metres before the encoder (the camera's range).
    /// Default 10.
    pub max_depth_m: f32,
    /// The depth scan given to the evaluator next to `C_t` (`bins = 0`: none, the
    /// evaluator sees `C_t` only; see [`crate::scan`]). Default: none.
    pub depth_scan: DepthScanConfig,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl PolicyConfig {
    /// The paper's sizes: B0 backbones at 96x96, 256-d `C_t`, NoMaD's UNet.
    pub fn paper() -> Self {
        Self::with_parts(EncoderConfig::paper(), UnetConfig::paper(), vec![256, 256])
    }

    /// Trainable on a 2-core CPU in about an hour: width/depth 0.5 backbones at 64x64,
    /// 128-d `C_t`, the half-width UNet.
    pub fn small() -> Self {
        Self::with_parts(EncoderConfig::small(), UnetConfig::small(), vec![128, 128])
    }

    /// For tests (32x32 images, 32-d `C_t`, a 60 k-parameter UNet).
    pub fn tiny() -> Self {
        Self::with_parts(EncoderConfig::tiny(), UnetConfig::tiny(), vec![64, 64])
    }

    /// `tiny`, `small` or `paper`.
    pub fn named(name: &str) -> Result<Self> {
        named_scale(name, Self::tiny, Self::small, Self::paper)
    }

    fn with_parts(encoder: EncoderConfig, generator: UnetConfig, hidden: Vec<usize>) -> Self {
        let actions = ActionSpace::default();
        let d = encoder.d_model;
        Self {
            generator: UnetConfig {
                cond_dim: d,
                horizon: actions.horizon,
                action_dim: 2,
                ..generator
            },
            evaluator: EvaluatorConfig {
                cond_dim: d,
                horizon: actions.horizon,
                action_dim: 2,
                hidden,
                // Waypoints are at most 2 m from the robot: metres are already of unit size.
                trajectory_scale: 1.0,
            },
            encoder,
            actions,
            sampler_steps: 1,
            method: GeneratorMethod::MeanFlow,
            max_depth_m: 10.0,
            depth_scan: DepthScanConfig::default(),
        }
    }

    /// The same with the evaluator conditioned on `C_t` and a depth scan of `bins`
    /// bearings (its input width grows by `bins`; NavDP's critic sees the scan only).
    pub fn with_depth_scan(mut self, bins: usize) -> Self {
        self.depth_scan.bins = bins;
        self.evaluator.cond_dim = self.evaluator_context_dim() + bins;
        self
    }

    /// The same holding `method`'s generator, with the encoder and evaluator the method
    /// has: no depth backbone for the methods the paper runs without depth (NoMaD and
    /// its student, [`GeneratorMethod::uses_depth`]); NavDP's critic sees no `C_t` (which
    /// carries the goal) and needs a depth scan, 32 bins where the configuration has none.
    pub fn with_method(mut self, method: GeneratorMethod) -> Self {
        self.encoder.depth = method.uses_depth();
        self.method = method;
        let bins = match (&self.method, self.depth_scan.bins) {
            (GeneratorMethod::NavDp(_), 0) => 32,
            (_, bins) => bins,
        };
        self.with_depth_scan(bins)
    }

    /// Whether the evaluator is conditioned on `C_t` (all but NavDP's critic).
    pub fn evaluator_sees_context(&self) -> bool {
        !matches!(self.method, GeneratorMethod::NavDp(_))
    }

    fn evaluator_context_dim(&self) -> usize {
        if self.evaluator_sees_context() {
            self.encoder.d_model
        } else {
            0
        }
    }

    /// The input image size `[height, width]`.
    pub fn image_size(&self) -> [usize; 2] {
        self.encoder.image_size
    }

    /// Checks that the parts fit together.
    pub fn validate(&self) -> Result<()> {
        self.actions.validate()?;
        let d = self.encoder.d_model;
        let check = |field: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::config(
                    field,
                    format!("is {got}, must equal {want} to fit the other parts"),
                ))
            }
        };
        check("generator.cond_dim", self.generator.cond_dim, d)?;
        check(
            "evaluator.cond_dim",
            self.evaluator.cond_dim,
            self.evaluator_context_dim() + self.depth_scan.bins,
        )?;
        if !self.evaluator_sees_context() && self.depth_scan.bins == 0 {
            return Err(Error::config(
                "depth_scan.bins",
                "NavDP's critic sees only the depth scan: it needs at least one bin",
            ));
        }
        if self.depth_scan.bins > 0 {
            self.depth_scan.validate()?;
            if self.depth_scan.bins > self.encoder.image_size[1] {
                return Err(Error::config(
                    "depth_scan.bins",
                    "must not exceed the image width",
                ));
            }
        }
        check(
            "generator.horizon",
            self.generator.horizon,
            self.actions.horizon,
        )?;
        check(
            "evaluator.horizon",
            self.evaluator.horizon,
            self.actions.horizon,
        )?;
        check("generator.action_dim", self.generator.action_dim, 2)?;
        check("evaluator.action_dim", self.evaluator.action_dim, 2)?;
        if self.sampler_steps == 0 {
            return Err(Error::config("sampler_steps", "must be >= 1"));
        }
        self.method
            .sampler(self.sampler_steps)
            .map_err(|e| Error::config("method", e.to_string()))?;
        if !(self.max_depth_m.is_finite() && self.max_depth_m > 0.0) {
            return Err(Error::config("max_depth_m", "must be positive"));
        }
        Ok(())
    }

    /// Builds the policy with freshly initialised (seeded) weights on `device`.
    pub fn init(&self, device: &Device) -> Result<RoamFlowPolicy> {
        self.validate()?;
        Ok(RoamFlowPolicy {
            encoder: self.encoder.init(device)?,
            generator: self.generator.init(device)?,
            evaluator: self.evaluator.init(device)?,
            config: self.clone(),
        })
    }
}

/// What a policy's generator network is: RoamFlow's MeanFlow, or one of the generators of
/// the paper's baselines on the same network (`roamflow_baselines`). In a config file:
/// `[policy.method]` with `kind = "mean-flow"`, `"ddpm"` or `"flow-matching"` and the
/// generator's own settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum GeneratorMethod {
    /// MeanFlow, [`PolicyConfig::sampler_steps`] jumps, trained with Stage I's MeanFlow
    /// objective (RoamFlow).
    #[default]
    MeanFlow,
    /// NoMaD's DDPM (noise prediction, 10 ancestral steps by default).
    Ddpm(DdpmConfig),
    /// FlowNav's conditional flow matching (9 Euler steps by default).
    FlowMatching(FlowMatchingConfig),
    /// NoMaD + distillation: a DDPM student of progressive distillation, sampled by DDIM
    /// through its levels (`stage1::distill`).
    DdpmDistilled(DdpmConfig),
    /// FlowNav + distillation: a one-step flow-matching student (`stage1::distill`).
    FlowMatchingDistilled(FlowMatchingConfig),
    /// NaviDiffusor: NoMaD's DDPM, trained as NoMaD's, whose every denoising step is
    /// steered by an obstacle cost from the current depth image; the candidate of lowest
    /// cost is chosen ([`crate::guidance`]).
    NaviDiffusor(NaviDiffusorConfig),
    /// NavDP: NoMaD's DDPM (NavDP's own generator is a DDPM too), its candidates scored
    /// by a critic that sees the depth scan and the trajectory but not the goal, trained
    /// on NavDP's labels ([`roamflow_evaluator::navdp`]); the policy's evaluator head is
    /// that critic, and the best-scored candidate is chosen.
    NavDp(NavDpConfig),
}

/// NavDP's settings: its DDPM, its critic's labels and the negatives they are fitted on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NavDpConfig {
    /// The diffusion model (NoMaD's defaults, which are NavDP's: 10 steps, squared
    /// cosine, clipped, ε-prediction).
    pub ddpm: DdpmConfig,
    /// The critic's labels.
    pub labels: NavDpLabelConfig,
    /// The negative of each sample is the expert's trajectory rotated about the start by
    /// a yaw drawn uniformly within this many degrees. Default 60 (NavDP's π/3).
    pub negative_max_yaw_deg: f32,
}

impl Default for NavDpConfig {
    fn default() -> Self {
        Self {
            ddpm: DdpmConfig::default(),
            labels: NavDpLabelConfig::default(),
            negative_max_yaw_deg: 60.0,
        }
    }
}

/// NaviDiffusor's settings: its DDPM, the guidance's strength and the obstacle cost.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NaviDiffusorConfig {
    /// The diffusion model (NoMaD's defaults).
    pub ddpm: DdpmConfig,
    /// How strongly the cost steers each step.
    pub guidance: GuidanceConfig,
    /// The cost.
    pub obstacle_cost: ObstacleCostConfig,
}

impl GeneratorMethod {
    /// The names [`FromStr`](std::str::FromStr) takes: the paper's methods.
    pub const NAMES: &'static [&'static str] =
        &["roamflow", "nomad", "flownav", "navidiffusor", "navdp"];

    /// The generator family.
    pub fn kind(&self) -> GeneratorKind {
        match self {
            Self::MeanFlow => GeneratorKind::MeanFlow,
            Self::Ddpm(_) | Self::DdpmDistilled(_) | Self::NaviDiffusor(_) | Self::NavDp(_) => {
                GeneratorKind::Ddpm
            }
            Self::FlowMatching(_) | Self::FlowMatchingDistilled(_) => GeneratorKind::FlowMatching,
        }
    }

    /// The paper's name of the method whose generator this is.
    pub fn method_name(&self) -> &'static str {
        match self {
            Self::MeanFlow => "roamflow",
            Self::Ddpm(_) => "nomad",
            Self::FlowMatching(_) => "flownav",
            Self::DdpmDistilled(_) => "nomad-distilled",
            Self::FlowMatchingDistilled(_) => "flownav-distilled",
            Self::NaviDiffusor(_) => "navidiffusor",
            Self::NavDp(_) => "navdp",
        }
    }

    /// Whether the method's encoder has a depth backbone: all but NoMaD and its distilled
    /// student, which the paper's Table I runs on RGB only.
    pub fn uses_depth(&self) -> bool {
        !matches!(self, Self::Ddpm(_) | Self::DdpmDistilled(_))
    }

    /// Whether this is a distilled student (trained by `stage1::distill`, not by Stage I's
    /// objective).
    pub fn is_distilled(&self) -> bool {
        matches!(
            self,
            Self::DdpmDistilled(_) | Self::FlowMatchingDistilled(_)
        )
    }

    /// The generator as sampled at inference (MeanFlow with `meanflow_steps` jumps).
    pub fn sampler(&self, meanflow_steps: usize) -> roamflow_baselines::Result<AnyGenerator> {
        self.build(&MeanFlowConfig::default(), meanflow_steps)
    }

    /// The generator for training: MeanFlow's objective is `meanflow` (Stage I's).
    pub fn build(
        &self,
        meanflow: &MeanFlowConfig,
        meanflow_steps: usize,
    ) -> roamflow_baselines::Result<AnyGenerator> {
        match self {
            Self::MeanFlow => GeneratorConfig::MeanFlow {
                objective: meanflow.clone(),
                steps: meanflow_steps,
            },
            Self::Ddpm(c) | Self::DdpmDistilled(c) => GeneratorConfig::Ddpm(c.clone()),
            // Trained and, unguided, sampled as NoMaD's DDPM; the guidance is applied at
            // inference only (`act`).
            Self::NaviDiffusor(c) => GeneratorConfig::Ddpm(c.ddpm.clone()),
            Self::NavDp(c) => GeneratorConfig::Ddpm(c.ddpm.clone()),
            Self::FlowMatching(c) | Self::FlowMatchingDistilled(c) => {
                GeneratorConfig::FlowMatching(c.clone())
            }
        }
        .build()
    }
}

impl std::str::FromStr for GeneratorMethod {
    type Err = Error;

    /// `roamflow`, `nomad`, `flownav`, `navidiffusor` or `navdp`, each with its paper's
    /// default settings.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "roamflow" => Ok(Self::MeanFlow),
            "nomad" => Ok(Self::Ddpm(DdpmConfig::default())),
            "flownav" => Ok(Self::FlowMatching(FlowMatchingConfig::default())),
            "navidiffusor" => Ok(Self::NaviDiffusor(NaviDiffusorConfig::default())),
            "navdp" => Ok(Self::NavDp(NavDpConfig::default())),
            other => Err(Error::config(
                "method",
                format!(
                    "unknown method `{other}`: expected one of {}",
                    Self::NAMES.join(", ")
                ),
            )),
        }
    }
}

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

/// The header of a policy checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PolicyHeader {
    /// [`CHECKPOINT_VERSION`].
    pub format_version: u32,
    /// `"policy"` (weights only) or `"stage1"` (weights, optimizer and training state).
    pub kind: String,
    /// The architecture.
    pub config: PolicyConfig,
    /// Training state for a resumable checkpoint.
    #[serde(default)]
    pub training: Option<serde_json::Value>,
    /// The training stage the weights come from: 1 (imitation; files written before the
    /// field existed read as 1) or 2 (PPO fine-tuning).
    #[serde(default = "first_stage")]
    pub stage: u8,
}

fn first_stage() -> u8 {
    1
}

impl PolicyHeader {
    /// The JSON header of a resumable training checkpoint of `kind` at `stage`, with the
    /// trainer's `state`; `path` names the file in errors.
    pub fn training_json(
        kind: &str,
        stage: u8,
        config: &PolicyConfig,
        state: &impl Serialize,
        path: &Path,
    ) -> Result<String> {
        let header = Self {
            format_version: CHECKPOINT_VERSION,
            kind: kind.into(),
            config: config.clone(),
            training: Some(
                serde_json::to_value(state).map_err(|e| Error::checkpoint(path, e.to_string()))?,
            ),
            stage,
        };
        serde_json::to_string(&header).map_err(|e| Error::checkpoint(path, e.to_string()))
    }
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

    /// Writes a weights-only checkpoint (weights and configuration) to `path`, marked as
    /// Stage I in its header.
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
        let header = PolicyHeader {
            format_version: CHECKPOINT_VERSION,
            kind: "policy".into(),
            config: self.config.clone(),
            training: None,
            stage,
        };
        let header = serde_json::to_string_pretty(&header)
            .map_err(|e| Error::checkpoint(path.as_ref(), e.to_string()))?;
        checkpoint::write(path.as_ref(), &header, &[&self.weight_bytes()?])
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

/// A [`RoamFlowPolicy`] prepared for inference ([`RoamFlowPolicy::for_inference`]): its
/// `act`, `distances` and the rest give the same results up to float rounding, faster on a
/// CPU.
#[derive(Debug)]
pub struct InferencePolicy<'a> {
    policy: &'a RoamFlowPolicy,
    encoder: InferenceEncoder<'a>,
}

impl InferencePolicy<'_> {
    /// The policy.
    pub fn policy(&self) -> &RoamFlowPolicy {
        self.policy
    }

    /// Whether the encoder's backbones run folded.
    pub fn is_folded(&self) -> bool {
        self.encoder.is_folded()
    }

    /// [`RoamFlowPolicy::act`].
    pub fn act(
        &self,
        observation: &Observation<'_>,
        goal: &[u8],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Action> {
        let mut actions = self.act_batch(&[*observation], &[goal], candidates, rng)?;
        Ok(actions.pop().expect("one action per observation"))
    }

    /// [`RoamFlowPolicy::act_batch`].
    pub fn act_batch(
        &self,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<Action>> {
        self.policy
            .act_batch_with(&self.encoder, observations, goals, candidates, rng)
    }

    /// [`RoamFlowPolicy::goal_poses`].
    pub fn goal_poses(
        &self,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
    ) -> Result<Vec<[f32; 4]>> {
        self.policy
            .goal_poses_with(&self.encoder, observations, goals)
    }

    /// [`RoamFlowPolicy::distances`].
    pub fn distances(&self, observations: &[Observation<'_>], goals: &[&[u8]]) -> Result<Vec<f32>> {
        self.policy
            .distances_with(&self.encoder, observations, goals)
    }

    /// [`RoamFlowPolicy::distances_to_many`].
    pub fn distances_to_many(
        &self,
        observation: &Observation<'_>,
        goals: &[&[u8]],
    ) -> Result<Vec<f32>> {
        self.policy
            .distances_to_many_with(&self.encoder, observation, goals)
    }

    /// `C_t` of each observation with its goal image: `[B, d_model]`, the condition every
    /// head reads (Stage II caches it per decision, so PPO never runs the backbones).
    pub fn context(&self, observations: &[Observation<'_>], goals: &[&[u8]]) -> Result<Tensor<2>> {
        self.policy.context(&self.encoder, observations, goals)
    }
}

/// The named scales of every configuration: `tiny` (tests, CI: seconds), `small` (this
/// 2-core machine: an hour or two), `paper` (the paper's sizes, for a GPU).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scale {
    /// Tests and CI.
    Tiny,
    /// A CPU.
    Small,
    /// The paper's sizes.
    Paper,
}

impl Scale {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &["tiny", "small", "paper"];

    /// The name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Tiny => "tiny",
            Self::Small => "small",
            Self::Paper => "paper",
        }
    }
}

impl std::str::FromStr for Scale {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        named_scale(s, || Self::Tiny, || Self::Small, || Self::Paper)
    }
}

/// Picks one of the named scales `tiny`, `small`, `paper`; anything else is an error
/// listing them.
pub fn named_scale<T>(
    name: &str,
    tiny: impl FnOnce() -> T,
    small: impl FnOnce() -> T,
    paper: impl FnOnce() -> T,
) -> Result<T> {
    match name {
        "tiny" => Ok(tiny()),
        "small" => Ok(small()),
        "paper" => Ok(paper()),
        other => Err(Error::config(
            "config",
            format!("unknown configuration `{other}`: expected tiny, small or paper"),
        )),
    }
}

/// Reads and checks a policy checkpoint's header; returns it with the binary sections.
pub fn read_policy_checkpoint(path: &Path) -> Result<(PolicyHeader, Vec<Vec<u8>>)> {
    let container = checkpoint::read(path)?;
    let header: PolicyHeader = serde_json::from_str(&container.header)
        .map_err(|e| Error::checkpoint(path, format!("header: {e}")))?;
    if header.format_version != CHECKPOINT_VERSION {
        return Err(Error::checkpoint(
            path,
            format!(
                "header format version {}, this build reads {CHECKPOINT_VERSION}",
                header.format_version
            ),
        ));
    }
    header
        .config
        .validate()
        .map_err(|e| Error::checkpoint(path, format!("its configuration is invalid: {e}")))?;
    Ok((header, container.sections))
}

/// The training stage (1 or 2) of the weights in the policy checkpoint at `path`.
pub fn policy_stage(path: &Path) -> Result<u8> {
    Ok(read_policy_checkpoint(path)?.0.stage)
}

/// The top-level parts in which two configurations differ.
pub fn config_differences(a: &PolicyConfig, b: &PolicyConfig) -> Vec<&'static str> {
    let mut out = Vec::new();
    if a.encoder != b.encoder {
        out.push("encoder");
    }
    if a.generator != b.generator {
        out.push("generator");
    }
    if a.evaluator != b.evaluator {
        out.push("evaluator");
    }
    if a.actions != b.actions {
        out.push("actions");
    }
    if a.sampler_steps != b.sampler_steps {
        out.push("sampler_steps");
    }
    if a.method != b.method {
        out.push("method");
    }
    if a.max_depth_m != b.max_depth_m {
        out.push("max_depth_m");
    }
    if a.depth_scan != b.depth_scan {
        out.push("depth_scan");
    }
    out
}

/// Reads a tensor back to the host.
pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().try_to_vec::<f32>().map_err(|e| Error::Input {
        what: "tensor data",
        reason: format!("{e:?}"),
    })
}
