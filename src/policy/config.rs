//! [`PolicyConfig`]: what fixes a policy's architecture and action representation, the
//! named scales, and how two configurations differ.

use super::*;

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
    /// carries the goal) and needs a depth scan, 32 bins where the configuration has none;
    /// NaviBridger's prior is the straight line ahead in this policy's action units.
    pub fn with_method(mut self, method: GeneratorMethod) -> Self {
        self.encoder.depth = method.uses_depth();
        self.method = method;
        // NaviBridger's straight line ahead, in this policy's own action units (an invalid
        // action space keeps the default one's prior; `validate` refuses it anyway).
        if let GeneratorMethod::NaviBridger(c) = &mut self.method
            && let Ok(prior) = super::straight_ahead_prior(&self.actions)
        {
            c.prior.mean = prior.mean;
        }
        let bins = match (&self.method, self.depth_scan.bins) {
            (GeneratorMethod::NavDp(_), 0) => 32,
            (_, bins) => bins,
        };
        self.with_depth_scan(bins)
    }

    /// The same with a heading at every waypoint ([`ActionSpace::heading`], not in the
    /// paper): the generator's trajectories grow to 4 values a waypoint, the evaluator
    /// still scores positions.
    pub fn with_headings(mut self) -> Self {
        self.actions.heading = true;
        self.generator.action_dim = self.actions.dims();
        self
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
        if let GeneratorMethod::NavDp(c) = &self.method {
            c.labels
                .validate()
                .map_err(|e| Error::config("method.labels", e.to_string()))?;
            if !(c.negative_max_yaw_deg.is_finite()
                && (0.0..=180.0).contains(&c.negative_max_yaw_deg))
            {
                return Err(Error::config(
                    "method.negative_max_yaw_deg",
                    format!("must be in [0, 180], got {}", c.negative_max_yaw_deg),
                ));
            }
        }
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
        check(
            "generator.action_dim",
            self.generator.action_dim,
            self.actions.dims(),
        )?;
        if self.actions.heading && !matches!(self.method, GeneratorMethod::MeanFlow) {
            return Err(Error::config(
                "actions.heading",
                "waypoint headings are built for RoamFlow's generator only",
            ));
        }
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
