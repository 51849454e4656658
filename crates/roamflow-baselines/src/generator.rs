//! The one trait every generator implements, and a configuration that builds any of them.

use burn::tensor::Tensor;
use rand::Rng;
use roamflow_meanflow::{
    MeanFlow, MeanFlowConfig, MeanFlowLoss, Objective, Sampler, VelocityModel,
};
use serde::{Deserialize, Serialize};

use crate::bridge::{Bridge, BridgeConfig};
use crate::ddpm::{Ddpm, DdpmConfig};
use crate::error::{BaselineError, Result};
use crate::flow_matching::{FlowMatching, FlowMatchingConfig};

/// A trajectory generator on a shared [`VelocityModel`]: a training [`Objective`] and a
/// sampler that turns conditions into candidate action sequences. The policy, the
/// trainer ([`roamflow_meanflow::Trainer`] takes any objective) and the evaluation harness
/// use generators only through this trait, so that a table row differs from RoamFlow's
/// only where the method does.
pub trait Generator: Objective {
    /// The family of the generator, as the policy's checkpoint header and the harness's
    /// method list name it.
    fn kind(&self) -> GeneratorKind;

    /// Network passes per sample (the cost that one-step generation saves).
    fn network_passes(&self) -> usize;

    /// `candidates` samples for each of the `B` conditions of `cond: [B, C]`, in batched
    /// passes of `B * candidates` rows: `[B, candidates, T, D]`.
    fn generate<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>>;
}

/// The generator families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GeneratorKind {
    /// RoamFlow's MeanFlow (one step).
    MeanFlow,
    /// NoMaD's DDPM with noise prediction.
    Ddpm,
    /// FlowNav's conditional flow matching.
    FlowMatching,
    /// NaviBridger's diffusion bridge from a prior trajectory.
    Bridge,
}

impl GeneratorKind {
    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::MeanFlow => "mean-flow",
            Self::Ddpm => "ddpm",
            Self::FlowMatching => "flow-matching",
            Self::Bridge => "bridge",
        }
    }

    /// Fails with [`BaselineError::WrongMethod`] unless `self == expected` (a checkpoint of
    /// one generator loaded as another).
    pub fn expect(self, expected: GeneratorKind) -> Result<()> {
        if self == expected {
            Ok(())
        } else {
            Err(BaselineError::WrongMethod {
                expected: expected.name().into(),
                found: self.name().into(),
            })
        }
    }
}

impl std::fmt::Display for GeneratorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// RoamFlow's own generator: the MeanFlow objective and its `steps`-jump sampler (1 by
/// default), behind the same trait as the baselines.
#[derive(Clone, Debug, PartialEq)]
pub struct MeanFlowGenerator {
    objective: MeanFlow,
    steps: usize,
}

impl MeanFlowGenerator {
    /// The generator, after checking the configuration.
    pub fn new(config: MeanFlowConfig, steps: usize) -> Result<Self> {
        if steps == 0 {
            return Err(BaselineError::config("steps", "must be >= 1"));
        }
        Ok(Self {
            objective: MeanFlow::new(config)?,
            steps,
        })
    }

    /// The objective's settings.
    pub fn config(&self) -> &MeanFlowConfig {
        self.objective.config()
    }

    /// The sampler.
    pub fn sampler(&self) -> Sampler {
        Sampler::MeanFlow { steps: self.steps }
    }

    /// Network passes per sample: the sampler's jumps.
    pub fn network_passes(&self) -> usize {
        self.steps
    }

    /// `candidates` samples per condition of `cond: [B, C]`: `[B, candidates, T, D]`.
    pub fn generate<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>> {
        Ok(self.sampler().generate(model, cond, candidates, rng)?)
    }
}

impl Objective for MeanFlowGenerator {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> roamflow_meanflow::Result<MeanFlowLoss> {
        self.objective.loss(model, x, cond, rng)
    }
}

/// `Generator` for a type whose inherent `network_passes` and `generate` already have
/// the trait's signatures: the trait only names its family.
macro_rules! generator_by_inherent_methods {
    ($($ty:ty => $kind:expr),* $(,)?) => {$(
        impl Generator for $ty {
            fn kind(&self) -> GeneratorKind {
                $kind
            }

            fn network_passes(&self) -> usize {
                <$ty>::network_passes(self)
            }

            fn generate<M: VelocityModel>(
                &self,
                model: &M,
                cond: Tensor<2>,
                candidates: usize,
                rng: &mut impl Rng,
            ) -> Result<Tensor<4>> {
                <$ty>::generate(self, model, cond, candidates, rng)
            }
        }
    )*};
}

generator_by_inherent_methods!(
    MeanFlowGenerator => GeneratorKind::MeanFlow,
    Ddpm => GeneratorKind::Ddpm,
    FlowMatching => GeneratorKind::FlowMatching,
    Bridge => GeneratorKind::Bridge,
);

/// Any generator's settings, as a config file holds them (`kind = "ddpm"` and the
/// generator's own fields).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum GeneratorConfig {
    /// RoamFlow's MeanFlow.
    MeanFlow {
        /// The objective.
        #[serde(default)]
        objective: MeanFlowConfig,
        /// Sampler jumps. Default 1.
        #[serde(default = "one")]
        steps: usize,
    },
    /// NoMaD's DDPM.
    Ddpm(DdpmConfig),
    /// FlowNav's flow matching.
    FlowMatching(FlowMatchingConfig),
    /// NaviBridger's bridge.
    Bridge(BridgeConfig),
}

fn one() -> usize {
    1
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        Self::MeanFlow {
            objective: MeanFlowConfig::default(),
            steps: 1,
        }
    }
}

impl GeneratorConfig {
    /// The family these settings build.
    pub fn kind(&self) -> GeneratorKind {
        match self {
            Self::MeanFlow { .. } => GeneratorKind::MeanFlow,
            Self::Ddpm(_) => GeneratorKind::Ddpm,
            Self::FlowMatching(_) => GeneratorKind::FlowMatching,
            Self::Bridge(_) => GeneratorKind::Bridge,
        }
    }

    /// The generator, after checking the settings.
    pub fn build(&self) -> Result<AnyGenerator> {
        Ok(match self {
            Self::MeanFlow { objective, steps } => {
                AnyGenerator::MeanFlow(MeanFlowGenerator::new(objective.clone(), *steps)?)
            }
            Self::Ddpm(c) => AnyGenerator::Ddpm(Ddpm::new(c.clone())?),
            Self::FlowMatching(c) => AnyGenerator::FlowMatching(FlowMatching::new(c.clone())?),
            Self::Bridge(c) => AnyGenerator::Bridge(Bridge::new(c.clone())?),
        })
    }
}

/// One of the generators, chosen at run time (from a [`GeneratorConfig`]).
#[derive(Clone, Debug, PartialEq)]
pub enum AnyGenerator {
    /// RoamFlow's MeanFlow.
    MeanFlow(MeanFlowGenerator),
    /// NoMaD's DDPM.
    Ddpm(Ddpm),
    /// FlowNav's flow matching.
    FlowMatching(FlowMatching),
    /// NaviBridger's bridge.
    Bridge(Bridge),
}

impl Objective for AnyGenerator {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> roamflow_meanflow::Result<MeanFlowLoss> {
        match self {
            Self::MeanFlow(g) => g.loss(model, x, cond, rng),
            Self::Ddpm(g) => g.loss(model, x, cond, rng),
            Self::FlowMatching(g) => g.loss(model, x, cond, rng),
            Self::Bridge(g) => g.loss(model, x, cond, rng),
        }
    }
}

impl Generator for AnyGenerator {
    fn kind(&self) -> GeneratorKind {
        match self {
            Self::MeanFlow(g) => g.kind(),
            Self::Ddpm(g) => g.kind(),
            Self::FlowMatching(g) => g.kind(),
            Self::Bridge(g) => g.kind(),
        }
    }

    fn network_passes(&self) -> usize {
        match self {
            Self::MeanFlow(g) => g.network_passes(),
            Self::Ddpm(g) => Generator::network_passes(g),
            Self::FlowMatching(g) => g.network_passes(),
            Self::Bridge(g) => Generator::network_passes(g),
        }
    }

    fn generate<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>> {
        match self {
            Self::MeanFlow(g) => g.generate(model, cond, candidates, rng),
            Self::Ddpm(g) => Generator::generate(g, model, cond, candidates, rng),
            Self::FlowMatching(g) => Generator::generate(g, model, cond, candidates, rng),
            Self::Bridge(g) => Generator::generate(g, model, cond, candidates, rng),
        }
    }
}
