//! [`GeneratorMethod`]: which generator a policy's network is (RoamFlow's MeanFlow or a
//! baseline's), with the baselines' own settings.

use super::*;

/// What a policy's generator network is: RoamFlow's MeanFlow, or one of the generators of
/// the paper's baselines on the same network (`roamflow_baselines`). In a config file:
/// `[policy.method]` with `kind = "mean-flow"`, `"ddpm"`, `"flow-matching"`, ... and the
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
    /// NaviBridger: a diffusion bridge from a prior trajectory (a straight line ahead,
    /// [`straight_ahead_prior`]) to the expert's, 10 steps, on the RGB-only encoder; one
    /// trajectory per decision (the paper's Table I: no selection).
    NaviBridger(BridgeConfig),
}

/// NaviBridger's prior speed: the straight line ahead runs at this fraction of one waypoint
/// spacing per waypoint (0.75: three quarters of the top speed the spacing is defined by).
pub const NAVIBRIDGER_PRIOR_SPEED: f32 = 0.75;

/// The prior of [`GeneratorMethod::NaviBridger`] in `actions`' normalized units: a straight
/// line ahead at [`NAVIBRIDGER_PRIOR_SPEED`] spacings per waypoint, with jitter 0.25.
pub fn straight_ahead_prior(actions: &ActionSpace) -> Result<TrajectoryPrior> {
    actions.validate()?;
    let step = NAVIBRIDGER_PRIOR_SPEED * actions.spacing_m;
    let line: Vec<[f32; 2]> = (1..=actions.horizon)
        .map(|k| [k as f32 * step, 0.0])
        .collect();
    let normalized = actions.encode(&line)?;
    Ok(TrajectoryPrior {
        mean: normalized[..2].to_vec(),
        ..TrajectoryPrior::default()
    })
}

/// NaviBridger's settings with the straight-ahead prior of `actions`.
fn navibridger(actions: &ActionSpace) -> Result<BridgeConfig> {
    Ok(BridgeConfig {
        prior: straight_ahead_prior(actions)?,
        ..BridgeConfig::default()
    })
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
    pub const NAMES: &'static [&'static str] = &[
        "roamflow",
        "nomad",
        "flownav",
        "navidiffusor",
        "navibridger",
        "navdp",
    ];

    /// The generator family.
    pub fn kind(&self) -> GeneratorKind {
        match self {
            Self::MeanFlow => GeneratorKind::MeanFlow,
            Self::Ddpm(_) | Self::DdpmDistilled(_) | Self::NaviDiffusor(_) | Self::NavDp(_) => {
                GeneratorKind::Ddpm
            }
            Self::FlowMatching(_) | Self::FlowMatchingDistilled(_) => GeneratorKind::FlowMatching,
            Self::NaviBridger(_) => GeneratorKind::Bridge,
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
            Self::NaviBridger(_) => "navibridger",
        }
    }

    /// Whether the method's encoder has a depth backbone: all but NoMaD, its distilled
    /// student and NaviBridger, which the paper's Table I runs on RGB only.
    pub fn uses_depth(&self) -> bool {
        !matches!(
            self,
            Self::Ddpm(_) | Self::DdpmDistilled(_) | Self::NaviBridger(_)
        )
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
            Self::NaviBridger(c) => GeneratorConfig::Bridge(c.clone()),
        }
        .build()
    }
}

impl std::str::FromStr for GeneratorMethod {
    type Err = Error;

    /// `roamflow`, `nomad`, `flownav`, `navidiffusor`, `navibridger` or `navdp`, each with
    /// its paper's default settings (NaviBridger's prior for the default action space;
    /// [`PolicyConfig::with_method`] sets it for the policy's own).
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "roamflow" => Ok(Self::MeanFlow),
            "nomad" => Ok(Self::Ddpm(DdpmConfig::default())),
            "flownav" => Ok(Self::FlowMatching(FlowMatchingConfig::default())),
            "navidiffusor" => Ok(Self::NaviDiffusor(NaviDiffusorConfig::default())),
            "navdp" => Ok(Self::NavDp(NavDpConfig::default())),
            "navibridger" => Ok(Self::NaviBridger(navibridger(&ActionSpace::default())?)),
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
